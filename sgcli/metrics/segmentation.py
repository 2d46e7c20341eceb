"""Few-shot segmentation metrics with PFENet's / HSNet's per-class accumulation.

For each class c, intersection and union of the predicted mask and the
ground truth (the class's semantic mask: all its instances) are summed over
all of its episodes; IoU_c = sum(I) / sum(U); mIoU is the mean over the
classes. This is not the mean of per-episode IoUs, which weighs small objects
and empty predictions differently. FB-IoU is the mean of the accumulated
foreground and background IoUs (over all episodes, not per class).

Which classes the mean runs over: PFENet's test loop divides the summed
per-class IoUs by every class of the fold, so a fold class that no episode
sampled scores 0. ``miou(classes)`` does the same (the classes given plus any
seen); ``miou()`` without classes averages over the classes seen (sgcli's
earlier rule, ``evaluate --miou-classes seen``). :meth:`IoUAccumulator.absent`
names the classes such a mean scores 0.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np


def mask_iou(pred: np.ndarray, gt: np.ndarray) -> float:
    """IoU of two (H, W) bool masks (1.0 when both are empty)."""
    union = np.logical_or(pred, gt).sum()
    return float(np.logical_and(pred, gt).sum() / union) if union else 1.0


@dataclass
class IoUAccumulator:
    """Accumulates intersection and union per class over episodes."""

    intersection: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    union: dict[int, int] = field(default_factory=lambda: defaultdict(int))
    background_intersection: int = 0
    background_union: int = 0
    foreground_intersection: int = 0
    foreground_union: int = 0

    def add(self, class_id: int, pred: np.ndarray, gt: np.ndarray) -> dict[str, int]:
        """Add one episode; returns its pixel counts (for the per-episode file)."""
        pred, gt = np.asarray(pred, bool), np.asarray(gt, bool)
        counts = {
            "intersection": int(np.logical_and(pred, gt).sum()),
            "union": int(np.logical_or(pred, gt).sum()),
            "bg_intersection": int(np.logical_and(~pred, ~gt).sum()),
            "bg_union": int(np.logical_or(~pred, ~gt).sum()),
        }
        self.add_counts(class_id, counts)
        return counts

    def add_counts(self, class_id: int, counts: dict[str, int]) -> None:
        """Add one episode's pixel counts (as :meth:`add` returns them)."""
        self.intersection[class_id] += counts["intersection"]
        self.union[class_id] += counts["union"]
        self.foreground_intersection += counts["intersection"]
        self.foreground_union += counts["union"]
        self.background_intersection += counts["bg_intersection"]
        self.background_union += counts["bg_union"]

    def class_iou(self) -> dict[int, float]:
        return {c: self.intersection[c] / self.union[c] if self.union[c] else 1.0 for c in sorted(self.union)}

    def absent(self, classes: Iterable[int]) -> list[int]:
        """The classes of ``classes`` that no episode added (sorted)."""
        return sorted({int(c) for c in classes} - set(self.union))

    def miou(self, classes: Iterable[int] | None = None) -> float:
        """Mean class IoU: over the classes seen (None), or over ``classes`` plus
        the classes seen, an absent class scoring 0 (PFENet's rule)."""
        ious = list(self.class_iou().values())
        if classes is not None:
            ious += [0.0] * len(self.absent(classes))
        return float(np.mean(ious)) if ious else float("nan")

    def fb_iou(self) -> float:
        fg = self.foreground_intersection / self.foreground_union if self.foreground_union else 1.0
        bg = self.background_intersection / self.background_union if self.background_union else 1.0
        return (fg + bg) / 2
