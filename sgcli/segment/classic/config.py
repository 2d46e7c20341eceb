"""The classic segmentator's settings: :class:`ClassicConfig` and the reference image size.

Lengths are in metres; pixel sizes are given for an image whose long side is
``REFERENCE_SIDE`` px and scale with the image (``regions.pixel_scale``).
"""

from __future__ import annotations

from dataclasses import dataclass

from sgcli.errors import ConfigError

#: image long side (px) at which the pixel-sized settings apply; they scale with the image
REFERENCE_SIDE = 640


@dataclass(frozen=True)
class ClassicConfig:
    """Settings of the classic segmentator. Lengths in metres, pixel sizes at a 640 px long side."""

    # --- support plane (RGB-D) ---
    min_valid_fraction: float = 0.2  # least fraction of valid depth pixels for the RGB-D path
    plane_inlier_m: float = 0.006  # RANSAC and refit inlier distance to the plane
    table_band_m: float = 0.008  # |height| below which a valid pixel is table (the plane mask)
    ransac_iterations: int = 300  # plane hypotheses (3 random points each)
    ransac_sample: int = 20000  # valid pixels subsampled for the fit (the first 4000 score)
    refine_iterations: int = 3  # least-squares refits on the inliers
    # --- objects (RGB-D) ---
    min_height_m: float = 0.008  # least height above the plane of an object pixel
    max_height_m: float = 0.5  # greatest height above the plane of an object pixel
    rim_height_m: float = 0.004  # lower height of object pixels joined when connected to one
    jump_m: float = 0.02  # neighbour depth difference cut as an occlusion boundary
    jump_gap_px: int = 2  # invalid pixels a depth jump is still detected across
    opening_px: int = 3  # side of the square opening that cleans the object mask
    hole_reach: float = 0.03  # farthest invalid pixel joined to an object, fraction of the diagonal
    hole_colour_margin: float = 1.0  # joined if colour distance to object < margin * to table
    thin_colour_margin: float = 0.5  # plane-band pixel joins an object if colour dist < this * to table (0: off)
    thin_max_region: float = 0.004  # objects smaller than this fraction of the image take thin parts
    thin_grabcut_px: int = 5  # such an object is cut again by GrabCut in a ring this wide (0: off)
    lightness_weight: float = 0.5  # weight of Lab L against a, b in every colour distance
    min_region: float = 0.001  # smallest proposal, fraction of the image
    # --- splitting touching objects (RGB-D) ---
    colour_split: bool = True  # split regions of touching objects by colour
    valley_m: float = 0.008  # least rise of each peak above the valley between two objects
    level_step_m: float = 0.003  # least spacing of the height levels a region is cut at
    level_growth: float = 0.1  # and the spacing as a fraction of the level, if larger
    edge_cost_m: float = 0.001  # flooding cost of a unit of colour gradient, in metres of height
    plateau_thickness: float = 0.2  # least inscribed radius / sqrt(area) of a step's plateau
    split_delta: float = 22.0  # least weighted-Lab distance between the two clusters' centres
    split_coherence: float = 0.85  # least fraction of a cluster in its largest blob
    split_min_part: float = 0.15  # least fraction of the region in each part
    split_enclosure: float = 0.55  # most fraction of a part's outline shared with the other part
    split_edge_ratio: float = 2.0  # least boundary / interior colour-gradient ratio
    split_waist: float = 0.03  # least gain of the parts' convexity over the union's
    max_split_depth: int = 6  # recursive split levels
    split_pixels: int = 40000  # larger regions are height-split at a resolution of this many pixels
    split_on_table: float = 0.05  # least fraction of a region in the table's hull to split it
    smooth_step_m: float = 0.01  # parts meeting with a smaller height step also form a union (0: off)
    edge_jump_fraction: float = 0.2  # a boundary this much depth jump is an occlusion edge
    cut_at_edges: bool = True  # a split whose parts meet at depth edges keeps no pre-split region, no unions across
    # --- proposals ---
    alternatives: bool = True  # also emit lower-scored alternative masks (multi-granularity)
    alternative_factor: float = 0.5  # score of an alternative relative to its primary
    dedupe_iou: float = 0.95  # masks overlapping an earlier (better) one this much are dropped
    max_proposals: int = 100  # most proposals per frame (plane included)
    # --- colour-only path (no depth) ---
    work_side: int = 320  # long side (px) the colour path works at
    superpixel_px: int = 8  # superpixel seed spacing at the working size, for finding the table
    superpixel_scales: tuple[int, ...] = (8, 16, 24)  # superpixel spacings of the object hierarchies
    edge_weight: float = 0.0  # weight of the boundary colour gradient in the merge distance
    persistence_cap: float = 60.0  # merge distance a region that is never merged counts up to
    plane_link_delta: float = 7.0  # most distance of two neighbouring superpixels of the table
    plane_edge_weight: float = 0.5  # weight of their boundary's colour gradient in that distance
    max_region: float = 0.3  # largest colour-path candidate, fraction of the image
    group_faces: bool = True  # colour path: also propose unions of two regions that form one compact shape
    group_solidity: float = 0.85  # least solidity of such a union
    group_shared: float = 0.15  # least shared boundary, fraction of the smaller region's outline
    budget_region: float = 0.003  # colour path: smaller candidates go after the others (the filter's min area)
    seed: int = 0  # RANSAC sampling seed

    def __post_init__(self) -> None:
        if not 0.0 < self.min_valid_fraction <= 1.0:
            raise ConfigError("min_valid_fraction must be in (0, 1]")
        if self.plane_inlier_m <= 0 or self.table_band_m <= 0 or self.min_height_m <= 0:
            raise ConfigError("plane_inlier_m, table_band_m and min_height_m must be > 0")
        if self.max_height_m <= self.min_height_m:
            raise ConfigError("max_height_m must exceed min_height_m")
        if self.ransac_iterations < 1 or self.ransac_sample < 3:
            raise ConfigError("ransac_iterations must be >= 1 and ransac_sample >= 3")
        if not 0.0 <= self.min_region < 1.0 or not 0.0 < self.max_region <= 1.0:
            raise ConfigError("min_region must be in [0, 1) and max_region in (0, 1]")
        if self.work_side < 32 or self.superpixel_px < 2:
            raise ConfigError("work_side must be >= 32 and superpixel_px >= 2")
        if self.max_proposals < 1 or self.max_split_depth < 0 or self.split_pixels < 100:
            raise ConfigError("need max_proposals >= 1, max_split_depth >= 0, split_pixels >= 100")
        if not self.superpixel_scales or min(self.superpixel_scales) < 2:
            raise ConfigError("superpixel_scales must be one or more spacings >= 2")
