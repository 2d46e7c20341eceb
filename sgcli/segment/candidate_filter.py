"""The paper's candidate filter (METHOD.md section 1.2), run after every segmentator.

1. The proposal with the most pixels estimates the support plane (the table)
   and is not a candidate.
2. Proposals smaller than ``min_area`` (0.3 % of the image) are dropped.
3. Proposals "outside the plane" are dropped: fewer than ``min_inside`` (half)
   of their pixels lie in the hole-filled plane region. The paper does not say
   how the holes are filled; the default fills the plane mask's convex hull
   (objects standing at the table's edge cut notches, not holes, into it),
   ``plane_fill="holes"`` fills enclosed holes only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
from scipy import ndimage

from sgcli.errors import ConfigError
from sgcli.structures import rle as rle_utils
from sgcli.structures.proposals import Proposals

PLANE_FILLS = ("convex-hull", "holes")


@dataclass(frozen=True)
class FilterConfig:
    """Settings of the candidate filter."""

    min_area: float = 0.003  # fraction of the image a candidate must cover
    min_inside: float = 0.5  # fraction of a candidate's pixels inside the filled plane
    plane_fill: str = "convex-hull"  # how the plane mask's holes are filled: convex-hull or holes
    enabled: bool = True  # False keeps every proposal (no plane removed)

    def __post_init__(self) -> None:
        if self.plane_fill not in PLANE_FILLS:
            raise ConfigError(
                f"unknown --plane-fill {self.plane_fill!r}; choose {' or '.join(PLANE_FILLS)}"
            )
        if not 0 <= self.min_area < 1 or not 0 <= self.min_inside <= 1:
            raise ConfigError("--min-area must be in [0, 1) and --min-inside in [0, 1]")

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class FilterResult:
    """What the filter kept.

    Attributes:
        keep: (K,) int indices into the input proposals, in input order.
        plane_index: index of the proposal taken as the plane, or -1.
        plane_rle: the hole-filled plane region as an RLE, or None.
    """

    keep: np.ndarray
    plane_index: int
    plane_rle: dict | None


def fill_plane(plane: np.ndarray, mode: str) -> np.ndarray:
    """(H, W) bool plane mask -> the region with its holes filled."""
    if mode == "holes":
        return ndimage.binary_fill_holes(plane)
    points = cv2.findNonZero(plane.astype(np.uint8))
    filled = np.zeros(plane.shape, np.uint8)
    if points is not None:
        cv2.fillConvexPoly(filled, cv2.convexHull(points), 1)
    return filled.astype(bool) | plane


def filter_candidates(proposals: Proposals, config: FilterConfig = FilterConfig()) -> FilterResult:
    """Apply the paper's rule to one frame's proposals."""
    n = len(proposals)
    if not config.enabled or n == 0:
        return FilterResult(np.arange(n), -1, None)
    areas = proposals.areas
    plane_index = int(np.argmax(areas))  # first of equals: deterministic
    plane = fill_plane(rle_utils.decode_one(proposals.rles[plane_index]), config.plane_fill)
    plane_rle = rle_utils.encode(plane)[0]
    inside = rle_utils.intersection_area(proposals.rles, plane_rle)
    image_area = proposals.height * proposals.width
    ok = (areas >= config.min_area * image_area) & (
        inside >= config.min_inside * np.maximum(areas, 1)
    )
    ok[plane_index] = False
    return FilterResult(np.flatnonzero(ok), plane_index, plane_rle)
