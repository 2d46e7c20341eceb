"""Angle and width bins of the grasp heads (METHOD.md section 2).

- Angle: 18 classes, 10-degree bins over [-90, 90) degrees. Background pixels
  take the bin holding 0 degrees (its class weight is lowered, FSG-Net's 0.2).
- Width: class 0 is background, classes 1..15 are 15 equal bins over
  [0, 150] mm (GraspNet, pixels converted with depth and fx) or [0, 90] px
  (OCID, which has no metric scale in its annotations). FSG-Net's weights
  for these 16 classes: [0.1, 2, 2, 2, 2, 2, 2, 1.5, 1, 1, 1, 1, 0.8, 0.8, 0.8, 0.3]
  (METHOD.md lists 16 values: background plus 15 bins).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sgcli.structures.rectangles import wrap_angle

FSG_ANGLE_BACKGROUND_WEIGHT = 0.2
FSG_WIDTH_WEIGHTS = (0.1, 2, 2, 2, 2, 2, 2, 1.5, 1, 1, 1, 1, 0.8, 0.8, 0.8, 0.3)


@dataclass(frozen=True)
class Bins:
    """How angles and widths become classes."""

    n_angle: int = 18
    n_width: int = 15
    width_max: float = 150.0  # upper edge of the last width bin
    width_unit: str = "mm"  # "mm" (GraspNet, metric) or "px" (OCID)

    @classmethod
    def for_widths(cls, width_range: tuple[float, str]) -> Bins:
        """The default bins over a dataset's ``grasp_width_range`` (upper edge, unit)."""
        width_max, unit = width_range
        return cls(width_max=float(width_max), width_unit=unit)

    def to_json(self) -> dict:
        return asdict(self)

    # ---- angle --------------------------------------------------------------------
    def angle_class(self, theta: np.ndarray) -> np.ndarray:
        """Radians -> class 0..n_angle-1."""
        step = math.pi / self.n_angle
        k = np.floor((wrap_angle(theta) + math.pi / 2) / step).astype(np.int64)
        return np.clip(k, 0, self.n_angle - 1)

    def angle_centre(self, k: np.ndarray) -> np.ndarray:
        """Class -> radians at the bin centre."""
        step = math.pi / self.n_angle
        return -math.pi / 2 + (np.asarray(k) + 0.5) * step

    @property
    def angle_background(self) -> int:
        return int(self.angle_class(np.array(0.0)))

    def angle_weights(self) -> np.ndarray:
        w = np.ones(self.n_angle, np.float32)
        w[self.angle_background] = FSG_ANGLE_BACKGROUND_WEIGHT
        return w

    # ---- width (class 0 = background) ------------------------------------------
    @property
    def n_width_classes(self) -> int:
        return self.n_width + 1

    def width_class(self, width: np.ndarray) -> np.ndarray:
        """Width in ``width_unit`` -> class 1..n_width (values past the range clip)."""
        step = self.width_max / self.n_width
        k = np.floor(np.asarray(width, np.float64) / step).astype(np.int64)
        return np.clip(k, 0, self.n_width - 1) + 1

    def width_centre(self, k: np.ndarray) -> np.ndarray:
        """Class 1..n_width -> width at the bin centre, in ``width_unit``."""
        step = self.width_max / self.n_width
        return (np.asarray(k) - 1 + 0.5) * step

    def width_weights(self) -> np.ndarray:
        if self.n_width_classes == len(FSG_WIDTH_WEIGHTS):
            return np.asarray(FSG_WIDTH_WEIGHTS, np.float32)
        w = np.ones(self.n_width_classes, np.float32)
        w[0] = FSG_WIDTH_WEIGHTS[0]
        return w
