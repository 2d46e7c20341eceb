"""The paper's candidate filter (METHOD.md section 1.2), run after every segmentator.

1. The proposal with the most pixels estimates the support plane (the table)
   and is not a candidate.
2. Proposals smaller than ``min_area`` (0.3 % of the image) are dropped.
3. Proposals "outside the plane" are dropped: fewer than ``min_inside`` (half)
   of their pixels lie in the hole-filled plane region. The paper does not say
   how the holes are filled; the default fills the plane mask's convex hull
   (objects standing at the table's edge cut notches, not holes, into it),
   ``plane_fill="holes"`` fills enclosed holes only.

Deviation (issue 13), an option: **flat objects**. With depth, a proposal
under ``min_area`` but of at least ``flat_min_area`` of the image is kept
when it is a real object lying flat: at least ``flat_above`` of its valid
depth pixels stand ``flat_height_m`` or more above the table plane (fitted on
the plane proposal's valid depth, ``sgcli.geometry.camera.table_plane``) and
it is one piece (its largest 8-connected blob holds ``flat_coherent`` of its
pixels), and it is an object of its own, not a part of one kept already (at
most ``flat_overlap`` of its pixels inside the candidates the area rule kept:
on the synthetic frames the rule otherwise kept the top faces of tall objects,
and cost the demo 0.2 / 0.3 points of mIoU). The 0.3 % rule drops the plug of the real Kinect frame (2,400 px of
a 1280x720 frame's 2,765); a patch of table or a shadow stands at no height.
``flat_min_area=None`` (the default) takes the segmentator's setting
(``Segmentator.flat_min_area``: 0.001 for ``classic``, whose small
candidates come from height above the plane; 0, the paper's rule, for
``sam`` and ``coco-json``); 0 turns the rule off. Without depth and
intrinsics the rule does nothing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import cv2
import numpy as np
from scipy import ndimage

from sgcli.errors import ConfigError
from sgcli.geometry.camera import back_project, table_plane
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
    flat_min_area: float | None = None  # smaller floor for flat objects (None: the segmentator's; 0: off)
    flat_height_m: float = 0.004  # least height above the plane of a flat object's pixel
    flat_above: float = 0.5  # least fraction of its valid depth pixels that high
    flat_coherent: float = 0.95  # least fraction of its pixels in its largest blob
    flat_overlap: float = 0.5  # most fraction of its pixels inside candidates the area rule kept

    def __post_init__(self) -> None:
        if self.plane_fill not in PLANE_FILLS:
            raise ConfigError(
                f"unknown --plane-fill {self.plane_fill!r}; choose {' or '.join(PLANE_FILLS)}"
            )
        if not 0 <= self.min_area < 1 or not 0 <= self.min_inside <= 1:
            raise ConfigError("--min-area must be in [0, 1) and --min-inside in [0, 1]")
        if self.flat_min_area is not None and not 0 <= self.flat_min_area < 1:
            raise ConfigError(f"--flat-min-area must be in [0, 1), got {self.flat_min_area}")
        if self.flat_height_m <= 0 or not 0 < self.flat_above <= 1 or not 0 < self.flat_coherent <= 1:
            raise ConfigError("flat_height_m must be > 0, flat_above and flat_coherent in (0, 1]")
        if not 0 <= self.flat_overlap <= 1:
            raise ConfigError("flat_overlap must be in [0, 1]")

    def for_segmentator(self, flat_min_area: float) -> FilterConfig:
        """This config with ``flat_min_area`` set to the segmentator's where it is None."""
        if self.flat_min_area is not None:
            return self
        return replace(self, flat_min_area=float(flat_min_area))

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


def flat_objects(
    proposals: Proposals,
    candidates: np.ndarray,
    plane_region: np.ndarray,
    depth: np.ndarray,
    intrinsics: np.ndarray,
    config: FilterConfig,
) -> np.ndarray:
    """(len(candidates),) bool: which of the given proposals are objects lying flat (module docstring)."""
    out = np.zeros(len(candidates), bool)
    if len(candidates) == 0:
        return out
    plane = table_plane(depth, intrinsics, plane_region)
    if plane is None:
        return out
    masks = rle_utils.decode([proposals.rles[i] for i in candidates])
    for j, mask in enumerate(masks):
        points = back_project(depth, intrinsics, mask)
        if len(points) == 0:
            continue
        high = float(np.mean(plane.height(points) >= config.flat_height_m))
        n, _, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
        largest = stats[1:, cv2.CC_STAT_AREA].max() if n > 1 else 0
        out[j] = high >= config.flat_above and largest >= config.flat_coherent * mask.sum()
    return out


def filter_candidates(
    proposals: Proposals,
    config: FilterConfig = FilterConfig(),
    depth: np.ndarray | None = None,
    intrinsics: np.ndarray | None = None,
) -> FilterResult:
    """Apply the paper's rule to one frame's proposals (and, with depth, the flat-object option).

    Args:
        depth: (H, W) float metres, NaN or 0 invalid, or None; intrinsics: (3, 3) or None.
    """
    n = len(proposals)
    if not config.enabled or n == 0:
        return FilterResult(np.arange(n), -1, None)
    areas = proposals.areas
    plane_index = int(np.argmax(areas))  # first of equals: deterministic
    region = rle_utils.decode_one(proposals.rles[plane_index])  # the plane as SAM gave it
    plane = fill_plane(region, config.plane_fill)
    plane_rle = rle_utils.encode(plane)[0]
    inside = rle_utils.intersection_area(proposals.rles, plane_rle)
    image_area = proposals.height * proposals.width
    inside_ok = inside >= config.min_inside * np.maximum(areas, 1)
    ok = (areas >= config.min_area * image_area) & inside_ok
    ok[plane_index] = False
    flat_floor = (config.flat_min_area or 0.0) * image_area
    if flat_floor > 0 and depth is not None and intrinsics is not None and depth.shape == plane.shape:
        small = np.flatnonzero((areas >= flat_floor) & ~ok & inside_ok)
        small = small[small != plane_index]
        if len(small) and np.any(ok):
            kept = rle_utils.encode(rle_utils.decode([proposals.rles[i] for i in np.flatnonzero(ok)]).any(axis=0))[0]
            covered = rle_utils.intersection_area([proposals.rles[i] for i in small], kept)
            small = small[covered <= config.flat_overlap * areas[small]]
        ok[small[flat_objects(proposals, small, region, depth, intrinsics, config)]] = True
    return FilterResult(np.flatnonzero(ok), plane_index, plane_rle)
