"""A_sem and A_semGR (METHOD.md section 3), with the tests of :mod:`sgcli.geometry.matching`.

- A_sem: the predicted grasp centre lies inside at least one ground-truth
  grasp rectangle of the target object(s).
- A_semGR: the predicted grasp matches at least one of them: rectangle IoU >
  0.25 and angle difference < 30 degrees, modulo 180 degrees. Where the
  ground truth is annotated as quadrilaterals (OCID-grasp), the IoU is taken
  against the annotated quad, the angle against its refit rectangle's.
Episodes with no prediction count as misses for both.

A_sem has two rules (issue 12 item 5; both are always reported):

- ``rectangle`` (A_sem proper, the paper's text, METHOD.md): the centre in any
  ground-truth rectangle of the target;
- ``fsgnet-patch``: the centre in the target's compact quality patch, as the
  authors' FSG-Net validation counts a semantic hit (the peak of the position
  map on a pixel labelled "target"): each ground-truth grasp's patch is the
  rectangle about its centre with a sixth of its opening and half its jaw
  size (FSG-Net ``GraspRectangle.compact_polygon_coords``: ``length/6``,
  ``width/2``). Here the test is exact containment in those rectangles, not
  their rasterised pixels (they differ only on the patch border).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import binom

from sgcli.geometry.matching import any_match, point_in_any

#: FSG-Net's compact patch: (opening, jaw size) scaled by these (``length/6``, ``width/2``)
FSGNET_PATCH_SCALE = (1.0 / 6.0, 0.5)


def fsgnet_patches(rects: np.ndarray) -> np.ndarray:
    """(N, 5) ground-truth rectangles -> their FSG-Net compact quality patches (same centre and angle)."""
    patches = np.array(rects, dtype=np.float64, copy=True).reshape(-1, 5)
    patches[:, 3] *= FSGNET_PATCH_SCALE[0]  # w: the opening (FSG-Net length)
    patches[:, 4] *= FSGNET_PATCH_SCALE[1]  # h: the jaw size (FSG-Net width)
    return patches


def patch_hit(pred: np.ndarray | None, gt: np.ndarray) -> bool:
    """A_sem under FSG-Net's rule: the predicted centre in a compact patch of the target's grasps."""
    if pred is None or len(gt) == 0:
        return False
    return point_in_any(pred[:2], fsgnet_patches(gt))


def grasp_hits(
    pred: np.ndarray | None,
    gt: np.ndarray,
    mode: str = "exact",
    shape: tuple[int, int] | None = None,
    polygons: np.ndarray | None = None,
) -> tuple[bool, bool]:
    """(A_sem hit, A_semGR hit) of one predicted (5,) grasp against (N, 5) ground truth.

    Args:
        polygons: (N, 4, 2) annotated quads of ``gt`` (``Grasps.polygons``), or
            None where the rectangles are the annotation; A_semGR's exact IoU
            uses them, A_sem's containment test the rectangles.
    """
    if pred is None or len(gt) == 0:
        return False, False
    return point_in_any(pred[:2], gt), any_match(
        pred, gt, mode=mode, shape=shape, polygons=polygons
    )


@dataclass
class GraspAccumulator:
    """Hit rates over episodes."""

    sem: list[bool] = field(default_factory=list)
    sem_gr: list[bool] = field(default_factory=list)
    sem_patch: list[bool] = field(default_factory=list)

    def add(self, sem: bool, sem_gr: bool, sem_patch: bool = False) -> None:
        self.sem.append(bool(sem))
        self.sem_gr.append(bool(sem_gr))
        self.sem_patch.append(bool(sem_patch))

    def a_sem(self) -> float:
        return float(np.mean(self.sem)) if self.sem else float("nan")

    def a_sem_gr(self) -> float:
        return float(np.mean(self.sem_gr)) if self.sem_gr else float("nan")

    def a_sem_patch(self) -> float:
        """A_sem under FSG-Net's compact-patch rule."""
        return float(np.mean(self.sem_patch)) if self.sem_patch else float("nan")


def paired_comparison(first: Sequence[bool], second: Sequence[bool]) -> dict:
    """Two graspers' hits on the same episodes, compared pair by pair: how many episodes only
    the first gets right, only the second, both and neither, and the exact two-sided McNemar
    p-value (a binomial test, p = 1/2, on the episodes where they disagree): how likely a gap
    at least this large is when neither is better. Rates on 100 episodes differ by a few points
    by chance alone; the paired counts say whether a gap is more than that."""
    if len(first) != len(second):
        raise ValueError(f"{len(first)} against {len(second)} episodes: the comparison is per episode")
    a, b = np.asarray(first, bool), np.asarray(second, bool)
    first_only, second_only, both = int((a & ~b).sum()), int((b & ~a).sum()), int((a & b).sum())
    n = first_only + second_only
    # the smaller count's tail, doubled (the binomial at p = 1/2 is symmetric); scipy's cdf,
    # not a sum of exact binomial coefficients, which grows quadratically with n (100k episodes)
    tail = float(binom.cdf(min(first_only, second_only), n, 0.5))
    return {
        "first_only": first_only,
        "second_only": second_only,
        "both": both,
        "neither": len(first) - n - both,
        "p_value": min(1.0, 2.0 * tail),
    }
