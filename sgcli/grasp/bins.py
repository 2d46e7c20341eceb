"""Angle and width bins of the grasp heads (METHOD.md section 2).

- Angle: 18 classes, 10-degree bins over [-90, 90) degrees. Background pixels
  take the bin holding 0 degrees (its class weight is lowered, FSG-Net's 0.2).
- Width: 16 classes over [0, 150] mm (GraspNet, pixels converted with depth
  and fx) or [0, 90] px (OCID, which has no metric scale in its
  annotations), in one of two conventions (``width_classes``):

  - ``fsg`` (the default, FSG-Net's ``heatmap_generator.py``): class
    ``floor(clip(w, 0, max) / step)``, so class 0 holds the background *and*
    widths [0, step), class k the widths [k step, (k+1) step) and class 15
    only widths >= max; FSG-Net's weight vector
    [0.1, 2, 2, 2, 2, 2, 2, 1.5, 1, 1, 1, 1, 0.8, 0.8, 0.8, 0.3] then lands on
    the widths it was written for;
  - ``sgcli`` (before issue 11): class 0 only background, class k = [(k-1)
    step, k step) (widths past the range clip to 15); the same weight vector
    is then shifted by one bin against FSG-Net's.

  FSG-Net's widths are pixels of the 1280x720 Kinect frame (about 0.8 mm a
  pixel at GraspNet's distances); sgcli keeps millimetres for GraspNet so a
  bin means the same opening at any image size.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sgcli.errors import ConfigError
from sgcli.structures.rectangles import wrap_angle

FSG_ANGLE_BACKGROUND_WEIGHT = 0.2
FSG_WIDTH_WEIGHTS = (0.1, 2, 2, 2, 2, 2, 2, 1.5, 1, 1, 1, 1, 0.8, 0.8, 0.8, 0.3)
#: how widths become classes; see the module docstring
WIDTH_CLASSES = ("fsg", "sgcli")


@dataclass(frozen=True)
class Bins:
    """How angles and widths become classes."""

    n_angle: int = 18
    n_width: int = 15
    width_max: float = 150.0  # upper edge of the last width bin
    width_unit: str = "mm"  # "mm" (GraspNet, metric) or "px" (OCID)
    #: ``fsg`` (class 0 = background and [0, step)) or ``sgcli`` (class 0 = background only);
    #: a checkpoint written before the option holds no value and reads as ``sgcli``
    width_classes: str = "fsg"

    @classmethod
    def for_widths(cls, width_range: tuple[float, str], width_classes: str = "fsg") -> Bins:
        """The bins over a dataset's ``grasp_width_range`` (upper edge, unit)."""
        width_max, unit = width_range
        if width_classes not in WIDTH_CLASSES:
            raise ConfigError(f"unknown --width-classes {width_classes!r}; choose {' or '.join(WIDTH_CLASSES)}")
        return cls(width_max=float(width_max), width_unit=unit, width_classes=width_classes)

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
        """Width in ``width_unit`` -> class (``fsg``: 0..n_width, ``sgcli``: 1..n_width)."""
        step = self.width_max / self.n_width
        k = np.floor(np.asarray(width, np.float64) / step).astype(np.int64)
        if self.width_classes == "fsg":
            return np.clip(k, 0, self.n_width)
        return np.clip(k, 0, self.n_width - 1) + 1

    def width_centre(self, k: np.ndarray) -> np.ndarray:
        """Class -> width at the bin centre, in ``width_unit`` (``fsg`` class n_width, widths
        >= max, reads as max + step / 2)."""
        step = self.width_max / self.n_width
        shift = 0 if self.width_classes == "fsg" else 1
        return (np.asarray(k) - shift + 0.5) * step

    def width_weights(self) -> np.ndarray:
        if self.n_width_classes == len(FSG_WIDTH_WEIGHTS):
            return np.asarray(FSG_WIDTH_WEIGHTS, np.float32)
        w = np.ones(self.n_width_classes, np.float32)
        w[0] = FSG_WIDTH_WEIGHTS[0]
        return w
