"""The two meanings of "support": a reference into a dataset, and a picture a user shows.

- :class:`SupportRef` names a labelled instance in a dataset frame
  (``frame_key#instance_id``): what episodes store and the embedding cache is keyed by.
- :class:`SupportPicture` is an RGB picture with the target's mask, as a robot
  user gives it (``sgcli support add``, :func:`sgcli.load_supports`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.errors import DataError


@dataclass(frozen=True)
class SupportRef:
    """One support in a dataset: an instance of the target class in a frame."""

    key: str
    instance_id: int

    def __str__(self) -> str:
        return f"{self.key}#{self.instance_id}"

    @classmethod
    def parse(cls, text: str) -> SupportRef:
        """``frame_key#instance_id`` -> SupportRef."""
        key, _, instance = str(text).rpartition("#")
        if not key or not instance.isdigit():
            raise DataError(f"support {text!r}: expected 'frame_key#instance_id'")
        return cls(key, int(instance))


@dataclass
class SupportPicture:
    """One support picture: (H, W, 3) uint8 RGB and its (H, W) bool mask of the target."""

    rgb: np.ndarray
    mask: np.ndarray
    name: str = "support"

    def __post_init__(self) -> None:
        if self.rgb.ndim != 3 or self.rgb.shape[2] != 3:
            raise DataError(f"{self.name}: support image of shape {self.rgb.shape}, expected HxWx3 RGB")
        if self.mask.shape != self.rgb.shape[:2]:
            raise DataError(
                f"{self.name}: mask of size {self.mask.shape[::-1]} for an image of {self.rgb.shape[1::-1]}; "
                "give the mask of that image"
            )
        if not self.mask.any():
            raise DataError(f"{self.name}: the support mask is empty; mark the target's pixels")
