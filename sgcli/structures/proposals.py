"""``Proposals``: the candidate masks of one frame, and the low-resolution heatmaps that go with them.

Every segmentator returns this record; the paper's filter, the candidate cache
and the grasp heads read it. Heatmaps are stored quantised (uint8, 255 = 1.0)
at a long side of 256 pixels (:func:`heatmap_shape`).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sgcli.structures import rle as rle_utils

#: long side of the stored low-resolution heatmaps, in pixels
HEATMAP_LONG_SIDE = 256


def heatmap_shape(height: int, width: int) -> tuple[int, int]:
    """(h, w) of a frame's heatmaps: the long side is 256, the aspect kept."""
    scale = HEATMAP_LONG_SIDE / max(height, width)
    return max(1, int(round(height * scale))), max(1, int(round(width * scale)))


@dataclass
class Proposals:
    """Candidate masks of one frame.

    Attributes:
        height, width: the frame's size in pixels.
        rles: N COCO compressed RLE masks (``sgcli.structures.rle``).
        scores: (N,) float32, the segmentator's confidence (SAM: predicted IoU).
        stability: (N,) float32, SAM's stability score (1 where a backend has none).
        points: (N, 2) float32 ``(x, y)`` prompt point in pixels (NaN where none).
        heatmaps: (N, h, w) uint8 quantised mask probabilities (255 = 1.0) at
            :func:`heatmap_shape`, or None.
    """

    height: int
    width: int
    rles: list[dict]
    scores: np.ndarray
    stability: np.ndarray
    points: np.ndarray
    heatmaps: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.rles)
        self.scores = np.asarray(self.scores, np.float32).reshape(n)
        self.stability = np.asarray(self.stability, np.float32).reshape(n)
        self.points = np.asarray(self.points, np.float32).reshape(n, 2)
        if self.heatmaps is not None:
            self.heatmaps = np.asarray(self.heatmaps, np.uint8)
            expected = (n, *heatmap_shape(self.height, self.width))
            if self.heatmaps.shape != expected:
                raise ValueError(f"heatmaps of shape {self.heatmaps.shape}, expected {expected}")

    def __len__(self) -> int:
        return len(self.rles)

    @property
    def boxes(self) -> np.ndarray:
        """(N, 4) float32 COCO boxes ``[x, y, w, h]``."""
        return rle_utils.bbox(self.rles)

    @property
    def areas(self) -> np.ndarray:
        """(N,) int64 pixel counts."""
        return rle_utils.area(self.rles)

    def select(self, keep: np.ndarray) -> Proposals:
        """The proposals at indices (or boolean mask) ``keep``, in that order."""
        idx = (
            np.arange(len(self))[keep] if np.asarray(keep).dtype == bool else np.asarray(keep, int)
        )
        return Proposals(
            self.height,
            self.width,
            [self.rles[i] for i in idx],
            self.scores[idx],
            self.stability[idx],
            self.points[idx],
            None if self.heatmaps is None else self.heatmaps[idx],
        )


def quantise_heatmap(probabilities: np.ndarray) -> np.ndarray:
    """Probabilities in [0, 1] -> uint8 (255 = 1.0)."""
    return np.clip(np.rint(np.asarray(probabilities, np.float32) * 255.0), 0, 255).astype(np.uint8)


def soft_heatmap(mask: np.ndarray, sigma: float = 1.0) -> np.ndarray:
    """A soft low-res heatmap of a binary mask, for segmentators that give no logits.

    The mask is area-averaged to :func:`heatmap_shape` (the fraction of each
    heatmap pixel it covers) and blurred by a Gaussian of ``sigma`` heatmap
    pixels, so values fall off smoothly across the mask's border.

    Args:
        mask: (H, W) bool.

    Returns:
        (h, w) uint8 quantised probabilities.
    """
    h, w = heatmap_shape(*mask.shape)
    coverage = cv2.resize(mask.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    if sigma > 0:
        coverage = cv2.GaussianBlur(coverage, (0, 0), sigma)
    return quantise_heatmap(coverage)
