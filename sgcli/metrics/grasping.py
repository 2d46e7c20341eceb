"""A_sem and A_semGR (METHOD.md section 3), with the tests of :mod:`sgcli.geometry.matching`.

- A_sem: the predicted grasp centre lies inside at least one ground-truth
  grasp rectangle of the target object(s).
- A_semGR: the predicted grasp matches at least one of them: rectangle IoU >
  0.25 and angle difference < 30 degrees, modulo 180 degrees. Where the
  ground truth is annotated as quadrilaterals (OCID-grasp), the IoU is taken
  against the annotated quad, the angle against its refit rectangle's.
Episodes with no prediction count as misses for both.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sgcli.geometry.matching import any_match, point_in_any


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

    def add(self, sem: bool, sem_gr: bool) -> None:
        self.sem.append(bool(sem))
        self.sem_gr.append(bool(sem_gr))

    def a_sem(self) -> float:
        return float(np.mean(self.sem)) if self.sem else float("nan")

    def a_sem_gr(self) -> float:
        return float(np.mean(self.sem_gr)) if self.sem_gr else float("nan")
