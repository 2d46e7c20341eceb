"""``classic``: the embedded default segmentator, geometry and colour without learned weights.

Every later stage needs candidate masks; SAM needs a checkpoint and, to be
practical, a GPU. This backend proposes masks from the RGB-D frame alone, so
the whole pipeline runs on the synthetic dataset (and on real tabletop frames)
on a CPU, with the same :class:`~sgcli.segment.base.Proposals` record and the
same paper filter (``sgcli.segment.candidate_filter``) after it.

RGB-D path (a frame with enough valid depth):

1. **Support plane.** Valid depth pixels are back-projected with the
   intrinsics; a seeded RANSAC on a random subsample (``default_rng(seed)``)
   finds the plane with the most inliers, refined by least squares (SVD) on its
   inliers. In a tabletop frame that is the table: the floor beyond it is
   farther and covers less of the image, objects are small. Without intrinsics
   the plane is fitted in ``(z (u - cx) / f, z (v - cy) / f, z)`` with a nominal
   focal length ``f``: that space is a linear map of the true camera frame, so
   planes stay planes and the fit finds the same table; heights are then the
   depth differences along the ray, which do not depend on the guessed ``f``.
2. **Objects** are pixels standing more than ``min_height_m`` above the plane
   (toward the camera; 8 mm is well above 1-2 mm Kinect noise). Depth
   discontinuities (neighbours more than ``jump_m`` apart, also across a short
   run of invalid pixels: one object occluding another) are cut, a small opening
   removes noise and the connected regions are the object seeds. Invalid depth
   is common exactly where it matters (mixed pixels at object edges, the
   emitter's shadow beside objects, dark and shiny surfaces): invalid pixels
   near an object join it when their colour is closer to their nearest object
   pixel than to their nearest table pixel (Lab), and seeds grow into the rims
   lower than ``min_height_m`` (hysteresis down to ``rim_height_m``) and into
   the above-plane pixels the cut and the opening removed. Holes of an object
   that look like it rather than like the table around it (a cup's inside) are
   filled; a ring's hole, which shows the table, is not.
3. **Splitting touching objects**, recursively, height first. A region is cut
   at rising height levels: two objects show as a *valley* (at some level the
   region falls apart into separate peaks) or a *step* (a thick plateau, the top
   of a lower object, vanishes between close levels while a taller part beside
   it rises well above). The parts are then flooded from those seeds down the
   height field (a watershed, made reluctant to cross colour edges), so an
   object's sides stay with its top. One object's surface stays connected at
   every level. Where the height shows nothing, a 2-means clustering of the
   region's colour splits it only on clear evidence: far-apart colours, each
   cluster one coherent blob (stripes, checkers and dots of one textured object
   give fragments), neither part enclosed by the other (labels, rings), a sharp
   colour edge between them (shading and colour gradients give soft ones) and a
   waist where they meet. When unsure the region stays whole.
4. **Proposals.** The plane's inlier pixels (the largest proposal, so the
   paper's filter takes it as the support plane and removes it), one mask per
   object region and, like a real zero-shot segmentator's multi-granularity
   output, lower-scored alternatives: the regions before a split, the parts of
   a colour split that was not clear enough and unions of touching regions (in
   case a cut was wrong). Scores in (0, 1] combine the region's median height
   above the plane with its convexity; stability is 1; the point is the mask
   pixel nearest the mask's centroid; heatmaps are soft masks (``soft_heatmap``).
   Regions mostly off the table's convex hull (a robot, a shelf) are not split
   and go last when the proposal budget is tight: the filter drops them anyway.

Colour-only path (no depth, e.g. OCID, or depth mostly invalid), at a working
resolution of ``work_side`` px: watershed superpixels (a seed grid flooded over
colour edges); the table is the largest set of superpixels linked by similar
mean colour and a weak boundary (single linkage, so the colour may drift slowly
with the light across the table) and is the plane proposal. The superpixels
off it are merged bottom-up (average linkage on mean Lab colour, the closest
adjacent pair first) at two superpixel sizes; every region of these hierarchies
of a plausible size is a candidate, ranked by its persistence (the colour
distance between the merge that formed it and the one that absorbed it), plus
the blobs the table region encloses (object clusters standing on it).

Everything is vectorised numpy/OpenCV/scipy (the merge loop runs once per
superpixel over small arrays) and deterministic for a seed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from sgcli.errors import ConfigError
from sgcli.segment.base import Segmentator
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals, heatmap_shape, soft_heatmap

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
    # --- proposals ---
    alternatives: bool = True  # also emit lower-scored alternative masks (multi-granularity)
    alternative_factor: float = 0.5  # score of an alternative relative to its primary
    dedupe_iou: float = 0.95  # masks overlapping an earlier (better) one this much are dropped
    max_proposals: int = 100  # most proposals per frame (plane included)
    # --- colour-only path (no depth) ---
    work_side: int = 320  # long side (px) the colour path works at
    superpixel_px: int = 8  # superpixel seed spacing at the working size, for finding the table
    superpixel_scales: tuple[int, ...] = (8, 16)  # superpixel spacings of the object hierarchies
    edge_weight: float = 0.0  # weight of the boundary colour gradient in the merge distance
    persistence_cap: float = 60.0  # merge distance a region that is never merged counts up to
    plane_link_delta: float = 7.0  # most distance of two neighbouring superpixels of the table
    plane_edge_weight: float = 0.5  # weight of their boundary's colour gradient in that distance
    max_region: float = 0.3  # largest colour-path candidate, fraction of the image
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


@dataclass
class _Candidate:
    """One proposal before encoding: a full-resolution mask and its score."""

    mask: np.ndarray  # (H, W) bool
    score: float


# ---- small helpers ----------------------------------------------------------------------------


def _scale(height: int, width: int) -> float:
    return max(height, width) / REFERENCE_SIDE


def _odd(n: float) -> int:
    k = max(1, int(round(n)))
    return k if k % 2 else k + 1


def _kernel(side: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_RECT, (side, side))


def _lab(rgb: np.ndarray, lightness_weight: float) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W, 3) float32 Lab (L in 0..100) with L weighted."""
    lab = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB)
    lab[..., 0] *= lightness_weight
    return lab


def _convex_hull(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the filled convex hull of a mask (empty for an empty mask)."""
    contours, _ = cv2.findContours(
        mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    hull = np.zeros(mask.shape, np.uint8)
    if contours:
        cv2.fillConvexPoly(hull, cv2.convexHull(np.concatenate(contours)), 1)
    return hull.astype(bool) | mask


def _nominal_intrinsics(height: int, width: int) -> np.ndarray:
    """A pinhole of focal length = the long side, centred: stands in for unknown intrinsics."""
    f = float(max(height, width))
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def _solidity(mask: np.ndarray) -> float:
    """Area over convex-hull area of a (H, W) bool mask (1 for convex shapes)."""
    contours, _ = cv2.findContours(
        mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    if not contours:
        return 0.0
    hull = cv2.convexHull(np.concatenate(contours))
    hull_area = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0
    return float(min(1.0, mask.sum() / hull_area))


def _thickness(mask: np.ndarray) -> float:
    """Radius (px) of the largest disc inside a (H, W) bool mask."""
    padded = np.pad(mask.astype(np.uint8), 1)
    return float(cv2.distanceTransform(padded, cv2.DIST_L2, 5).max())


def _largest_blob(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a (H, W) bool mask."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask.copy()
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def _fill_holes(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool mask with every enclosed hole filled."""
    contours, _ = cv2.findContours(
        mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    out = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(out, contours, -1, 1, thickness=cv2.FILLED)
    return out.astype(bool) | mask


def _inner_point(mask: np.ndarray) -> tuple[int, int]:
    """``(x, y)`` of the pixel of a non-empty (H, W) bool mask nearest to its centroid."""
    rows, cols = mask.sum(axis=1), mask.sum(axis=0)
    total = max(1, int(rows.sum()))
    cy = int(round(float(rows @ np.arange(len(rows))) / total))
    cx = int(round(float(cols @ np.arange(len(cols))) / total))
    if mask[cy, cx]:
        return cx, cy
    ys, xs = np.nonzero(mask)
    j = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))
    return int(xs[j]), int(ys[j])


def _cover(region: np.ndarray, parts: list[np.ndarray]) -> list[np.ndarray]:
    """Parts of a region grown so that they cover it: each left-out pixel joins the nearest part."""
    owner = np.zeros(region.shape, np.int32)
    for i, part in enumerate(parts, 1):
        owner[part] = i
    left = region & (owner == 0)
    if left.any():
        near, _ = _nearest_index(owner > 0)
        owner[left] = owner.ravel()[near[left]]
    return [owner == i for i in range(1, len(parts) + 1)]


def _nearest_index(source: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For every pixel, the flat index of the nearest True pixel of ``source`` and its distance.

    Args:
        source: (H, W) bool with at least one True pixel.

    Returns:
        ((H, W) int64 flat indices, (H, W) float32 distances in pixels).
    """
    dist, lab = cv2.distanceTransformWithLabels(
        (~source).astype(np.uint8), cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    # DIST_LABEL_PIXEL numbers the zero pixels of the input in raster order, from 1
    flat = np.flatnonzero(source.ravel())
    return flat[lab.astype(np.int64) - 1], dist


def _crop_box(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    ys, xs = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    h, w = mask.shape
    return (
        slice(max(0, ys[0] - pad), min(h, ys[-1] + pad + 1)),
        slice(max(0, xs[0] - pad), min(w, xs[-1] + pad + 1)),
    )


def _jumps(depth: np.ndarray, threshold: float, gap: int) -> np.ndarray:
    """Occlusion boundaries: pixels whose row or column neighbour differs by more than ``threshold``.

    Neighbours across a run of up to ``gap`` invalid pixels count too (a Kinect
    often drops the mixed pixels at a depth edge), and the run is marked.

    Args:
        depth: (H, W) float32 metres, NaN invalid.

    Returns:
        (H, W) bool.
    """
    out = np.zeros(depth.shape, bool)
    invalid = np.isnan(depth)
    for axis in (0, 1):
        d = np.moveaxis(depth, axis, 0)
        bad = np.moveaxis(invalid, axis, 0)
        o = np.moveaxis(out, axis, 0)
        n = d.shape[0]
        for step in range(1, gap + 2):
            if step >= n:
                break
            with np.errstate(invalid="ignore"):
                hit = np.abs(d[step:] - d[:-step]) > threshold
            for k in range(1, step):  # the pixels between must all be invalid
                hit &= bad[k : n - step + k]
            for k in range(step + 1):
                o[k : n - step + k] |= hit
    return out


# ---- support plane ----------------------------------------------------------------------------


def fit_plane(
    points: np.ndarray,
    rng: np.random.Generator,
    iterations: int,
    inlier_m: float,
    refine_iterations: int = 3,
    score_points: int = 4000,
) -> tuple[np.ndarray, float, float]:
    """Robust plane ``n . X + d = 0`` through 3-D points, oriented toward the origin.

    RANSAC: ``iterations`` planes through 3 random points, each scored by its
    inliers (distance < ``inlier_m``) among the first ``score_points`` points
    (pass a shuffled sample), the best refitted by least squares on its inliers.

    Args:
        points: (N, 3) float64 metres (camera frame), N >= 3.

    Returns:
        (unit normal (3,), offset d (m), inlier fraction of ``points``), with
        ``d >= 0``: the signed distance ``n . X + d`` is positive on the camera's side.
    """
    points = np.asarray(points, np.float64)
    n_points = len(points)
    if n_points < 3:
        raise ValueError("fit_plane needs at least 3 points")
    idx = rng.integers(0, n_points, size=(iterations, 3))
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals = normals / np.maximum(norms, 1e-12)[:, None]
    offsets = -np.einsum("ij,ij->i", normals, p0)
    scoring = points[: min(score_points, n_points)]
    counts = (np.abs(scoring @ normals.T + offsets[None]) < inlier_m).sum(axis=0)
    counts[~ok] = -1
    best = int(np.argmax(counts))
    normal, offset = normals[best], float(offsets[best])
    for _ in range(refine_iterations):
        inliers = points[np.abs(points @ normal + offset) < inlier_m]
        if len(inliers) < 3:
            break
        centroid = inliers.mean(axis=0)
        normal = np.linalg.svd(inliers - centroid, full_matrices=False)[2][-1]
        offset = -float(normal @ centroid)
    if offset < 0:
        normal, offset = -normal, -offset
    fraction = float(np.mean(np.abs(points @ normal + offset) < inlier_m))
    return normal, offset, fraction


# ---- the segmentator --------------------------------------------------------------------------


class ClassicSegmentator(Segmentator):
    """Support plane + height above it + cautious colour split (RGB-D); colour hierarchy (RGB)."""

    name = "classic"

    def __init__(self, config: ClassicConfig = ClassicConfig()) -> None:
        self._config = config

    def config(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self._config).items()}

    def propose(self, frame: Frame) -> Proposals:
        """Candidate masks of ``frame``: the plane first, then objects (best first)."""
        c = self._config
        depth = frame.depth
        usable = depth is not None and depth.shape == frame.rgb.shape[:2]
        if usable:
            valid = np.isfinite(depth) & (depth > 0)
            usable = float(valid.mean()) >= c.min_valid_fraction
        if usable:
            candidates = self._rgbd(frame.rgb, depth, valid, frame.intrinsics)
        else:
            candidates = self._colour(frame.rgb)
        return self._pack(frame.height, frame.width, candidates)

    # ---- RGB-D ----

    def _heights(
        self, depth: np.ndarray, valid: np.ndarray, intrinsics: np.ndarray | None
    ) -> tuple[np.ndarray, float]:
        """Height above the support plane, (H, W) float32 metres (NaN where depth is invalid)."""
        c = self._config
        h, w = depth.shape
        known = intrinsics is not None
        k = np.asarray(intrinsics, np.float64) if known else _nominal_intrinsics(h, w)
        rx = ((np.arange(w) - k[0, 2]) / k[0, 0]).astype(np.float32)
        ry = ((np.arange(h) - k[1, 2]) / k[1, 1]).astype(np.float32)
        rng = np.random.default_rng(c.seed)
        flat = np.flatnonzero(valid.ravel())
        take = rng.choice(len(flat), size=min(c.ransac_sample, len(flat)), replace=False)
        ys, xs = np.divmod(flat[take], w)
        z = depth[ys, xs].astype(np.float64)
        points = np.stack([z * rx[xs], z * ry[ys], z], axis=1)
        normal, offset, fraction = fit_plane(
            points, rng, c.ransac_iterations, c.plane_inlier_m, c.refine_iterations
        )
        n = normal.astype(np.float32)
        dot = n[0] * rx[None, :] + n[1] * ry[:, None] + n[2]  # n . ray, (H, W)
        if known:  # perpendicular distance to the plane
            height = depth * dot + np.float32(offset)
        else:  # depth difference along the ray, independent of the nominal focal length
            with np.errstate(divide="ignore", invalid="ignore"):
                plane_depth = -np.float32(offset) / dot
            height = np.where(dot < 0, plane_depth - depth, np.nan)
        height = np.where(valid, height, np.nan).astype(np.float32)
        return height, fraction

    def _rgbd(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        valid: np.ndarray,
        intrinsics: np.ndarray | None,
    ) -> list[_Candidate]:
        c = self._config
        h, w = depth.shape
        scale = _scale(h, w)
        min_px = max(4, int(c.min_region * h * w))
        height, plane_fraction = self._heights(depth, valid, intrinsics)
        hv = np.nan_to_num(height, nan=0.0)
        in_range = hv < c.max_height_m
        table = valid & (np.abs(hv) < c.table_band_m)
        above = valid & (hv > c.min_height_m) & in_range
        rim = valid & (hv > c.rim_height_m) & in_range
        jump = _jumps(np.where(valid, depth, np.nan).astype(np.float32), c.jump_m, c.jump_gap_px)
        lab = _lab(cv2.blur(rgb, (3, 3)), c.lightness_weight)

        # invalid pixels near objects that look like the object rather than the table
        reach = c.hole_reach * math.hypot(h, w)
        solid = above & ~jump
        nan_like = np.zeros((h, w), bool)
        if solid.any():
            near_obj, dist = _nearest_index(solid)
            flat_lab = lab.reshape(-1, 3)
            d_obj = np.linalg.norm(lab - flat_lab[near_obj].reshape(h, w, 3), axis=-1)
            if table.any():
                near_tab, _ = _nearest_index(table)
                d_tab = np.linalg.norm(lab - flat_lab[near_tab].reshape(h, w, 3), axis=-1)
            else:
                d_tab = np.full((h, w), np.inf, np.float32)
            nan_like = ~valid & ~jump & (dist <= reach) & (d_obj < c.hole_colour_margin * d_tab)

        # object seeds: connected solid pixels, bridged over object-coloured depth holes
        side = _odd(c.opening_px * scale)
        core = cv2.morphologyEx(
            (solid | nan_like).astype(np.uint8), cv2.MORPH_OPEN, _kernel(side)
        ).astype(bool)
        n_lab, labels = cv2.connectedComponents(core.astype(np.uint8), connectivity=8)
        n_solid = np.bincount(labels[core & solid], minlength=n_lab)
        n_all = np.bincount(labels.ravel(), minlength=n_lab)
        ok = (n_all >= max(4, min_px // 4)) & (n_solid >= max(2, min_px // 8))
        ok[0] = False
        labels = np.where(ok[labels], labels, 0).astype(np.int32)
        if labels.any():
            labels = self._grow(labels, jump, above, rim, nan_like, table, reach, scale)
        plane = self._plane_mask(table & (labels == 0), valid, labels > 0, scale)

        candidates: list[_Candidate] = [_Candidate(plane, max(0.05, min(1.0, plane_fraction)))]
        regions: list[tuple[np.ndarray, float]] = []  # (mask, score) of primary object regions
        alternatives: list[tuple[np.ndarray, float]] = []
        grad = self._colour_gradient(lab)
        hull = _convex_hull(plane)
        for lab_id in np.unique(labels[labels > 0]):
            region = _largest_blob(labels == lab_id)
            if region.sum() < min_px:
                continue
            region = self._fill_object_holes(region, lab, table)
            parts, alts = self._split(region, lab, grad, height, hull, min_px, c.max_split_depth)
            for part in parts:
                regions.append((part, self._score(part, height)))
            for alt in alts:
                alternatives.append((alt, c.alternative_factor * self._score(alt, height)))
        if c.alternatives:
            alternatives.extend(self._unions(regions, height, scale))
        plane_area = int(plane.sum())
        ordered = sorted(regions, key=lambda r: -r[1])
        if c.alternatives:
            ordered += sorted(alternatives, key=lambda r: -r[1])
        for mask, score in ordered:
            if mask.sum() < plane_area:  # the plane stays the largest proposal
                candidates.append(_Candidate(mask, score))
        return candidates

    def _grow(
        self,
        labels: np.ndarray,
        jump: np.ndarray,
        above: np.ndarray,
        rim: np.ndarray,
        nan_like: np.ndarray,
        table: np.ndarray,
        reach: float,
        scale: float,
    ) -> np.ndarray:
        """Grow object seeds into the pixels the seeds left out that belong to objects.

        Joined to the nearest seed within ``reach`` pixels: above-plane pixels cut
        away as boundaries or noise, object-coloured invalid pixels, and rim pixels
        (lower than ``min_height_m`` but above ``rim_height_m``) connected to a seed.

        Args:
            labels: (H, W) int32 seed ids, 0 = none; the masks are (H, W) bool.

        Returns:
            (H, W) int32 grown ids.
        """
        seeds = labels > 0
        near, dist = _nearest_index(seeds)
        side = _odd(3 * scale)
        rim = cv2.morphologyEx((rim & ~jump).astype(np.uint8), cv2.MORPH_OPEN, _kernel(3))
        n_rim, rim_lab = cv2.connectedComponents(rim | seeds.astype(np.uint8), connectivity=8)
        touched = np.zeros(n_rim, bool)
        touched[rim_lab[seeds]] = True
        touched[0] = False
        join = ~seeds & (dist <= reach) & (above | nan_like | touched[rim_lab])
        grown = labels.copy()
        grown[join] = labels.ravel()[near[join]]
        # close pinholes inside each object (e.g. specular spots the colour test left out)
        closed = cv2.morphologyEx(grown.astype(np.float32), cv2.MORPH_CLOSE, _kernel(side))
        fill = (grown == 0) & ~table & (closed > 0)
        fill &= cv2.dilate(grown.astype(np.float32), _kernel(side)) == closed
        grown[fill] = closed[fill].astype(np.int32)
        return grown

    @staticmethod
    def _fill_object_holes(region: np.ndarray, lab: np.ndarray, table: np.ndarray) -> np.ndarray:
        """Fill the holes of a region that look like the region rather than the table around it.

        A cup's inside or a box's shadowed hollow reads as table height but has
        the object's colour; a ring's hole shows the table.

        Args:
            region: (H, W) bool; lab: (H, W, 3) weighted Lab; table: (H, W) bool plane pixels.
        """
        ys, xs = _crop_box(region, 4)
        sub = region[ys, xs]
        inv = (~sub).astype(np.uint8)
        n, holes = cv2.connectedComponents(inv, connectivity=4)
        outside = np.unique(np.concatenate([holes[0], holes[-1], holes[:, 0], holes[:, -1]]))
        inner = np.ones(n, bool)
        inner[outside] = False
        inner[0] = False
        if not inner.any():
            return region
        filled = sub | inner[holes]
        crop_lab = lab[ys, xs]
        ring = cv2.dilate(filled.astype(np.uint8), _kernel(5)).astype(bool) & ~filled
        ring &= table[ys, xs]
        if not ring.any():
            return region
        obj_colour = crop_lab[sub].mean(axis=0)
        tab_colour = crop_lab[ring].mean(axis=0)
        out = region.copy()
        for i in np.flatnonzero(inner):
            hole = holes == i
            colour = crop_lab[hole].mean(axis=0)
            if np.linalg.norm(colour - obj_colour) < np.linalg.norm(colour - tab_colour):
                out[ys, xs] |= hole
        return out

    def _plane_mask(
        self, table: np.ndarray, valid: np.ndarray, objects: np.ndarray, scale: float
    ) -> np.ndarray:
        """The table's pixels: plane inliers, cleaned, with small invalid gaps between them."""
        side = _odd(3 * scale)
        plane = cv2.morphologyEx(table.astype(np.uint8), cv2.MORPH_OPEN, _kernel(side))
        closed = cv2.morphologyEx(plane, cv2.MORPH_CLOSE, _kernel(_odd(7 * scale))).astype(bool)
        plane = plane.astype(bool) | (closed & ~valid & ~objects)
        n, labels, stats, _ = cv2.connectedComponentsWithStats(plane.astype(np.uint8), 8)
        if n <= 1:
            return table.copy()
        areas = stats[1:, cv2.CC_STAT_AREA]
        keep = np.zeros(n, bool)
        keep[1:] = areas >= 0.02 * areas.max()
        return keep[labels]

    @staticmethod
    def _colour_gradient(lab: np.ndarray) -> np.ndarray:
        """(H, W) float32 magnitude of the weighted-Lab gradient (Sobel, 3x3)."""
        gx = cv2.Sobel(lab, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(lab, cv2.CV_32F, 0, 1, ksize=3)
        return np.sqrt((gx * gx + gy * gy).sum(axis=-1)) / 8.0

    def _score(self, mask: np.ndarray, height: np.ndarray) -> float:
        """Confidence in (0, 1]: height contrast above the plane times convexity.

        Args:
            mask: (H, W) bool; height: (H, W) float32 metres, NaN unknown.
        """
        values = height[mask]
        values = values[np.isfinite(values)]
        med = float(np.median(values)) if len(values) else 0.0
        contrast = 1.0 - math.exp(-max(med, 0.0) / (2.0 * self._config.min_height_m))
        return float(np.clip(contrast * math.sqrt(_solidity(mask)), 0.01, 1.0))

    def _split(
        self,
        region: np.ndarray,
        lab: np.ndarray,
        grad: np.ndarray,
        height: np.ndarray,
        hull: np.ndarray,
        min_px: int,
        depth: int,
    ) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Split one region where it clearly holds several objects: by height, then colour.

        Args:
            region: (H, W) bool; lab: (H, W, 3) weighted Lab; grad: (H, W) colour
                gradient; height: (H, W) float32 metres (NaN unknown); hull: (H, W)
                bool, the table's convex hull.
            min_px: smallest part (px); depth: split levels left.

        Returns:
            (primary masks, alternative masks), full-size (H, W) bool.
        """
        c = self._config
        area = int(region.sum())
        if depth <= 0 or area < 2 * min_px:
            return [region], []
        if (region & hull).sum() < c.split_on_table * area:
            return [region], []  # off the table (a robot, a shelf): not worth splitting
        ys, xs = _crop_box(region, 2)
        sub = region[ys, xs]
        factor = min(1.0, math.sqrt(c.split_pixels / area))
        if factor < 1.0:  # a large region: find the split at a lower resolution, then upsample
            h, w = sub.shape
            size = (max(1, round(w * factor)), max(1, round(h * factor)))
            small = cv2.resize(sub.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
            parts = self._height_split(
                small.astype(bool),
                cv2.resize(height[ys, xs], size, interpolation=cv2.INTER_NEAREST),
                cv2.resize(grad[ys, xs], size, interpolation=cv2.INTER_AREA),
                max(4, int(min_px * factor * factor)),
            )
            if parts:
                up = [
                    cv2.resize(q.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
                    for q in parts
                ]
                parts = _cover(sub, [_largest_blob(u.astype(bool) & sub) for u in up])
                if min(int(q.sum()) for q in parts) == 0:
                    parts = None
        else:
            parts = self._height_split(sub, height[ys, xs], grad[ys, xs], min_px)
        verdict = "yes" if parts else "no"
        if not parts and c.colour_split:
            verdict, parts = self._two_colours(sub, lab[ys, xs], grad[ys, xs], min_px)
        if verdict == "no":
            return [region], []
        full = []
        for part in parts:
            m = np.zeros_like(region)
            m[ys, xs] = part
            full.append(m)
        if verdict == "maybe":
            return [region], full
        primaries, alternatives = [], [region]
        for m in full:
            p, a = self._split(m, lab, grad, height, hull, min_px, depth - 1)
            primaries.extend(p)
            alternatives.extend(a)
        return primaries, alternatives

    def _height_split(
        self, region: np.ndarray, height: np.ndarray, grad: np.ndarray, min_px: int
    ) -> list | None:
        """Split a region where its height field shows two objects.

        The region is cut at rising height levels. Two touching objects show
        either as a *valley*: at some level the region falls apart into separate
        peaks (rounded or lower rims meet between them), or as a *step*: a
        plateau (the top of a lower object) vanishes between two close levels
        while a taller part beside it rises well above. One object's surface stays
        connected at every level and vanishes at once at its top.

        Args:
            region: (h, w) bool crop; height: (h, w) float32 metres, NaN unknown;
                grad: (h, w) colour gradient (parts are flooded from their peaks
                down the height, and across colour edges reluctantly).

        Returns:
            the part masks (h, w) bool (2 or more), or None.
        """
        c = self._config
        values = height[region]
        values = values[np.isfinite(values)]
        if len(values) < min_px // 4:
            return None
        top = float(np.percentile(values, 99))
        need = max(min_px, c.split_min_part * region.sum())
        # unknown heights take their nearest known one: a valley needs measured low pixels
        known = region & np.isfinite(height)
        near, _ = _nearest_index(known)
        hz = np.where(
            region, np.nan_to_num(height, nan=0.0).ravel()[near].reshape(height.shape), -1
        )
        k3 = _kernel(3)
        cost = (top - hz) + c.edge_cost_m * grad  # metres: flooding from the peaks down
        history: list[np.ndarray] = []
        level = 1.5 * c.min_height_m
        while level < top - c.valley_m:
            cut = cv2.morphologyEx((region & (hz > level)).astype(np.uint8), cv2.MORPH_OPEN, k3)
            n, lab, stats, _ = cv2.connectedComponentsWithStats(cut, connectivity=8)
            if n > 2:  # valley
                peak = np.zeros(n, bool)
                for i in range(1, n):
                    if stats[i, cv2.CC_STAT_AREA] >= max(4, min_px // 8):
                        peak[i] = np.percentile(hz[lab == i], 95) >= level + c.valley_m
                parts = self._assign(region, lab, peak, need, cost)
                if parts:
                    return parts
            if len(history) >= 2 and cut.any():  # step
                gone = cv2.morphologyEx(history[-2] & ~cut, cv2.MORPH_OPEN, k3)
                plateau = _largest_blob(gone.astype(bool))
                rest = cut.astype(bool) & (hz > level + c.valley_m)
                if (
                    plateau.sum() >= 0.5 * need
                    and rest.sum() >= max(4, min_px // 8)
                    and _thickness(plateau) >= c.plateau_thickness * math.sqrt(plateau.sum())
                ):
                    seeds = np.where(plateau, 1, np.where(cut > 0, 2, 0))
                    parts = self._assign(region, seeds, np.array([False, True, True]), need, cost)
                    if parts and self._shared(parts[0], parts[1]) <= c.split_enclosure:
                        return parts
            history.append(cut)
            level += max(c.level_step_m, c.level_growth * level)
        return None

    @staticmethod
    def _assign(
        region: np.ndarray, seeds: np.ndarray, use: np.ndarray, need: float, cost: np.ndarray
    ) -> list | None:
        """Flood a region from seeds; the parts if at least 2 of them reach ``need`` pixels.

        A watershed (image foresting transform): each pixel goes to the seed it
        reaches by the path of the lowest highest cost, so with the depth below
        the region's top as cost an object's lower sides stay with its top
        however close another object's seed is.

        Args:
            region: (h, w) bool; seeds: (h, w) int seed ids (0 none); use: (n,) bool,
                the seed ids that may own a part; cost: (h, w) float metres.
        """
        cost = np.clip(cost * 1e4, 0, 65000).astype(np.uint16)  # 0.1 mm steps
        cost[~region] = np.iinfo(np.uint16).max
        outside = len(use)
        for _ in range(2):  # flood, then again without the seeds too small to own a part
            if use.sum() < 2:
                return None
            markers = np.where(use[seeds] & (seeds > 0), seeds, 0).astype(np.int32)
            markers[~region] = outside
            owner = ndimage.watershed_ift(cost, markers, structure=np.ones((3, 3), bool))
            owner[~region] = 0
            sizes = np.bincount(owner.ravel(), minlength=outside + 1)[:outside]
            big = use & (sizes >= need)
            if big.sum() >= 2 and big.sum() == use.sum():
                return _cover(region, [_largest_blob(owner == i) for i in np.flatnonzero(big)])
            use = big
        return None

    @staticmethod
    def _shared(a: np.ndarray, b: np.ndarray) -> float:
        """The larger of the fractions of ``a``'s and ``b``'s outlines that touch the other."""
        k3 = _kernel(3)
        ring_a = cv2.dilate(a.astype(np.uint8), k3).astype(bool) & ~a
        ring_b = cv2.dilate(b.astype(np.uint8), k3).astype(bool) & ~b
        return max(
            (ring_a & b).sum() / max(1, ring_a.sum()), (ring_b & a).sum() / max(1, ring_b.sum())
        )

    def _two_colours(
        self, region: np.ndarray, lab: np.ndarray, grad: np.ndarray, min_px: int
    ) -> tuple[str, list[np.ndarray]]:
        """2-means on a region's colours and the tests of a real split.

        Args:
            region: (h, w) bool crop; lab: (h, w, 3); grad: (h, w).

        Returns:
            ("yes" | "maybe" | "no", the two part masks (h, w) bool when not "no").
        """
        c = self._config
        feats = lab[region].astype(np.float64)
        sample = feats[:: max(1, len(feats) // 4000)]
        mean = sample.mean(axis=0)
        axis = np.linalg.svd(sample - mean, full_matrices=False)[2][0]
        proj = (sample - mean) @ axis
        centres = mean + np.outer(np.percentile(proj, [10, 90]), axis)
        for _ in range(10):
            assign = np.argmin(((sample[:, None] - centres[None]) ** 2).sum(-1), axis=1)
            if assign.min() == assign.max():
                return "no", []
            centres = np.stack([sample[assign == k].mean(axis=0) for k in (0, 1)])
        if np.linalg.norm(centres[0] - centres[1]) < c.split_delta:
            return "no", []
        assign = np.argmin(((feats[:, None] - centres[None]) ** 2).sum(-1), axis=1)
        cluster = np.zeros(region.shape, np.int8)
        cluster[region] = assign + 1
        area = int(region.sum())
        blobs = []
        for k in (1, 2):
            member = cluster == k
            opened = cv2.morphologyEx(member.astype(np.uint8), cv2.MORPH_OPEN, _kernel(3))
            blob = _largest_blob(opened.astype(bool))
            size = int(blob.sum())
            if size < max(min_px, c.split_min_part * area):
                return "no", []
            if size < c.split_coherence * member.sum():
                return "no", []  # fragmented: a texture, not two objects
            blobs.append(blob)
        # give every region pixel to the nearer blob
        seeds = np.zeros(region.shape, np.int32)
        seeds[blobs[0]] = 1
        seeds[blobs[1]] = 2
        near, _ = _nearest_index(seeds > 0)
        owner = np.where(region, seeds.ravel()[near], 0)
        parts = [owner == 1, owner == 2]
        # one part enclosed by the other: a label, a ring or a dot pattern, not two objects
        if self._shared(parts[0], parts[1]) > c.split_enclosure:
            return "no", []
        # a sharp colour edge between the parts, and a waist where they meet
        boundary = cv2.dilate(parts[0].astype(np.uint8), _kernel(3)).astype(bool) & parts[1]
        interior = region & ~cv2.dilate(boundary.astype(np.uint8), _kernel(5)).astype(bool)
        edge = float(np.mean(grad[boundary])) if boundary.any() else 0.0
        inner = float(np.median(grad[interior])) if interior.any() else edge
        waist = min(_solidity(p) for p in parts) - _solidity(region)
        if edge >= c.split_edge_ratio * max(inner, 1e-3) and waist >= c.split_waist:
            return "yes", parts
        return "maybe", parts

    def _unions(
        self, regions: list[tuple[np.ndarray, float]], height: np.ndarray, scale: float
    ) -> list[tuple[np.ndarray, float]]:
        """Unions of touching region pairs, as alternative proposals."""
        c = self._config
        if len(regions) < 2:
            return []
        side = _odd(3 * scale)
        grown = [cv2.dilate(m.astype(np.uint8), _kernel(side)).astype(bool) for m, _ in regions]
        boxes = [cv2.boundingRect(g.astype(np.uint8)) for g in grown]
        out = []
        for i in range(len(regions)):
            for j in range(i + 1, len(regions)):
                (xi, yi, wi, hi), (xj, yj, wj, hj) = boxes[i], boxes[j]
                if xi > xj + wj or xj > xi + wi or yi > yj + hj or yj > yi + hi:
                    continue
                if not (grown[i] & regions[j][0]).any():
                    continue
                union = regions[i][0] | regions[j][0]
                out.append((union, c.alternative_factor * self._score(union, height)))
        return out

    # ---- colour only ----

    def _colour(self, rgb: np.ndarray) -> list[_Candidate]:
        """Colour-only proposals: the table region, then hierarchy regions off it (best first)."""
        c = self._config
        h, w = rgb.shape[:2]
        s = min(1.0, c.work_side / max(h, w))
        ws, hs = max(8, int(round(w * s))), max(8, int(round(h * s)))
        small = cv2.resize(rgb, (ws, hs), interpolation=cv2.INTER_AREA) if s < 1 else rgb
        small = cv2.bilateralFilter(small, 5, 20, 5)
        lab = _lab(small, c.lightness_weight)
        grad = self._colour_gradient(lab)
        total = float(hs * ws)
        min_px = c.min_region * total

        # the plane: the largest region of superpixels linked by similar colour and weak edges
        # (single linkage: the table's colour may drift slowly with the light across it)
        sp = self._superpixels(small, c.superpixel_px)
        means, sizes, pairs, lengths, gsum = self._graph(sp, lab, grad)
        n_sp = len(means)
        dist = np.linalg.norm(means[pairs[:, 0]] - means[pairs[:, 1]], axis=1)
        dist += c.plane_edge_weight * gsum / np.maximum(lengths, 1.0)
        link = pairs[dist <= c.plane_link_delta]
        graph = coo_matrix((np.ones(len(link)), (link[:, 0], link[:, 1])), shape=(n_sp, n_sp))
        _, comp = connected_components(graph, directed=False)
        comp_size = np.bincount(comp, sizes)
        plane_small = (comp == int(np.argmax(comp_size)))[sp]
        plane_small = cv2.morphologyEx(plane_small.astype(np.uint8), cv2.MORPH_OPEN, _kernel(3))
        plane_small = _largest_blob(plane_small.astype(bool))
        plane = cv2.resize(plane_small.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        plane = plane.astype(bool)
        plane_area = int(plane.sum())

        # objects: regions of a hierarchy over the superpixels off the plane, at several scales
        # scored: (score, superpixel map, member ids) or (score, mask, None)
        scored: list[tuple[float, np.ndarray, np.ndarray | None]] = []
        for step in c.superpixel_scales:
            sp = self._superpixels(small, step)
            means, sizes, pairs, lengths, gsum = self._graph(sp, lab, grad)
            on_plane = np.bincount(sp.ravel(), plane_small.ravel(), len(means)) > 0.5 * sizes
            off = ~on_plane[pairs].any(axis=1)
            nodes = self._hierarchy(
                means, sizes, pairs[off], lengths[off], gsum[off], c.edge_weight
            )
            for nd in nodes:
                members = nd["members"]
                if not min_px <= nd["size"] <= c.max_region * total or on_plane[members].any():
                    continue
                life = min(nd["death"], c.persistence_cap) - nd["birth"]
                scored.append((1.0 - math.exp(-max(life, 0.0) / 10.0), sp, members))
        # object clusters: blobs the plane region encloses
        blobs = _convex_hull(plane_small) & ~plane_small
        blobs = cv2.morphologyEx(blobs.astype(np.uint8), cv2.MORPH_OPEN, _kernel(3))
        n, labels, stats, _ = cv2.connectedComponentsWithStats(blobs, connectivity=8)
        for i in range(1, n):
            if stats[i, cv2.CC_STAT_AREA] >= min_px:
                mask = labels == i
                scored.append((0.5 * math.sqrt(_solidity(mask)), mask, None))
        candidates = [_Candidate(plane, 1.0)]
        for score, mask, members in sorted(scored, key=lambda t: -t[0])[: c.max_proposals + 20]:
            if members is not None:
                lut = np.zeros(int(mask.max()) + 1, bool)
                lut[members] = True
                mask = lut[mask]
            mask = _fill_holes(_largest_blob(mask))
            full = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
            if 0 < full.sum() < plane_area:
                candidates.append(_Candidate(full.astype(bool), max(0.01, score)))
        return candidates

    @staticmethod
    def _graph(
        sp: np.ndarray, lab: np.ndarray, grad: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The region adjacency graph of superpixels.

        Args:
            sp: (h, w) int32 superpixel ids 0..n-1; lab: (h, w, 3); grad: (h, w).

        Returns:
            means (n, 3) Lab, sizes (n,) px, pairs (E, 2) adjacent ids (a < b),
            boundary lengths (E,) px and boundary gradient sums (E,).
        """
        n = int(sp.max()) + 1
        flat = sp.ravel()
        sizes = np.bincount(flat, minlength=n).astype(np.float64)
        means = (
            np.stack([np.bincount(flat, lab[..., k].ravel(), n) for k in range(3)], axis=1)
            / np.maximum(sizes, 1)[:, None]
        )
        a = np.concatenate([sp[:, :-1].ravel(), sp[:-1].ravel()]).astype(np.int64)
        b = np.concatenate([sp[:, 1:].ravel(), sp[1:].ravel()]).astype(np.int64)
        g = np.concatenate(
            [
                np.maximum(grad[:, :-1], grad[:, 1:]).ravel(),
                np.maximum(grad[:-1], grad[1:]).ravel(),
            ]
        )
        cross = a != b
        lo, hi = np.minimum(a[cross], b[cross]), np.maximum(a[cross], b[cross])
        keys, inverse = np.unique(lo * n + hi, return_inverse=True)
        lengths = np.bincount(inverse).astype(np.float64)
        gsum = np.bincount(inverse, g[cross]).astype(np.float64)
        pairs = np.stack([keys // n, keys % n], axis=1)
        return means, sizes, pairs, lengths, gsum

    @staticmethod
    def _superpixels(image: np.ndarray, step: int) -> np.ndarray:
        """Watershed superpixels: a grid of seeds ``step`` px apart flooded over colour edges.

        Args:
            image: (h, w, 3) uint8 (smoothed) colour image; step: seed spacing (px).

        Returns:
            (h, w) int32 superpixel ids 0..n-1 (compact: every id used).
        """
        h, w = image.shape[:2]
        gy, gx = max(1, round(h / step)), max(1, round(w / step))
        markers = np.zeros((h, w), np.int32)
        yc = ((np.arange(gy) + 0.5) * h / gy).astype(int)
        xc = ((np.arange(gx) + 0.5) * w / gx).astype(int)
        markers[np.ix_(yc, xc)] = np.arange(1, gy * gx + 1).reshape(gy, gx)
        cv2.watershed(np.ascontiguousarray(image), markers)
        labels = markers.astype(np.float32)
        for _ in range(3):  # the -1 watershed lines join a neighbouring superpixel
            line = labels <= 0
            if not line.any():
                break
            grown = cv2.dilate(np.where(line, 0, labels).astype(np.float32), _kernel(3))
            labels = np.where(line, grown, labels)
        labels = np.maximum(labels, 1).astype(np.int32)
        _, compact = np.unique(labels, return_inverse=True)
        return compact.reshape(h, w).astype(np.int32)

    @staticmethod
    def _hierarchy(
        means: np.ndarray,
        sizes: np.ndarray,
        pairs: np.ndarray,
        lengths: np.ndarray,
        gsum: np.ndarray,
        edge_weight: float,
    ) -> list[dict]:
        """Average-linkage merging of adjacent regions, the most similar pair first.

        The distance of two regions is the distance of their mean colours plus
        ``edge_weight`` times the mean colour gradient along their shared boundary.

        Args:
            means: (n, 3) mean weighted Lab of each superpixel; sizes: (n,) pixels;
            pairs: (E, 2) adjacent superpixel ids; lengths, gsum: (E,) boundary
            length and gradient sum of each pair.

        Returns:
            every node of the merge tree (leaves first): dict with ``members``
            (superpixel ids), ``size``, ``birth`` (distance of the merge that
            formed it, 0 for leaves) and ``death`` (of the merge that absorbed it,
            inf for the roots).
        """
        n = len(means)
        cap = 2 * n
        mean = np.zeros((cap, 3))
        mean[:n] = means
        size = np.zeros(cap)
        size[:n] = sizes
        nodes = [
            {"members": np.array([i]), "size": float(sizes[i]), "birth": 0.0, "death": math.inf}
            for i in range(n)
        ]
        edges = pairs.astype(np.int64).reshape(-1, 2).copy()
        length = np.asarray(lengths, np.float64).copy()
        grad_sum = np.asarray(gsum, np.float64).copy()

        def distance(e: np.ndarray, ln: np.ndarray, gs: np.ndarray) -> np.ndarray:
            colour = np.linalg.norm(mean[e[:, 0]] - mean[e[:, 1]], axis=1)
            return colour + edge_weight * gs / np.maximum(ln, 1.0)

        weights = distance(edges, length, grad_sum)
        while len(edges):
            k = int(np.argmin(weights))
            a, b, wgt = int(edges[k, 0]), int(edges[k, 1]), float(weights[k])
            new = len(nodes)
            size[new] = size[a] + size[b]
            mean[new] = (mean[a] * size[a] + mean[b] * size[b]) / size[new]
            nodes[a]["death"] = nodes[b]["death"] = wgt
            nodes.append(
                {
                    "members": np.concatenate([nodes[a]["members"], nodes[b]["members"]]),
                    "size": float(size[new]),
                    "birth": wgt,
                    "death": math.inf,
                }
            )
            hit = (edges == a) | (edges == b)
            touch = hit.any(axis=1)
            edges[hit] = new
            keep = edges[:, 0] != edges[:, 1]
            edges, touch = edges[keep], touch[keep]
            length, grad_sum, weights = length[keep], grad_sum[keep], weights[keep]
            if not touch.any():
                continue
            # the merged node's edges to one neighbour are summed into one
            t_edges = np.sort(edges[touch], axis=1)
            keys, inverse = np.unique(t_edges[:, 0] * cap + t_edges[:, 1], return_inverse=True)
            merged = np.stack([keys // cap, keys % cap], axis=1)
            m_len = np.bincount(inverse, length[touch])
            m_grad = np.bincount(inverse, grad_sum[touch])
            edges = np.concatenate([edges[~touch], merged])
            length = np.concatenate([length[~touch], m_len])
            grad_sum = np.concatenate([grad_sum[~touch], m_grad])
            weights = np.concatenate([weights[~touch], distance(merged, m_len, m_grad)])
        return nodes

    # ---- packing ----

    def _pack(self, height: int, width: int, candidates: list[_Candidate]) -> Proposals:
        """Dedupe, cap and encode candidates (plane first) into a :class:`Proposals`."""
        c = self._config
        if len(candidates) > c.max_proposals:
            # over budget: candidates mostly off the table's hull go last (the filter drops them)
            hull = _convex_hull(candidates[0].mask)
            rest = candidates[1:]
            on = [2 * (cd.mask & hull).sum() >= cd.mask.sum() for cd in rest]
            candidates = [candidates[0]] + [cd for cd, o in zip(rest, on) if o]
            candidates += [cd for cd, o in zip(rest, on) if not o]
        kept: list[_Candidate] = []
        kept_rles: list[dict] = []
        for cand in candidates:
            if len(kept) >= c.max_proposals:
                break
            if not cand.mask.any():
                continue
            rle = rle_utils.encode(cand.mask)[0]
            if kept_rles and rle_utils.iou_matrix([rle], kept_rles).max() > c.dedupe_iou:
                continue
            kept.append(cand)
            kept_rles.append(rle)
        points = np.full((len(kept), 2), np.nan, np.float32)
        hs, ws = heatmap_shape(height, width)
        heatmaps = np.zeros((len(kept), hs, ws), np.uint8)
        for i, cand in enumerate(kept):
            points[i] = _inner_point(cand.mask)
            heatmaps[i] = soft_heatmap(cand.mask)
        return Proposals(
            height,
            width,
            kept_rles,
            np.array([cd.score for cd in kept], np.float32),
            np.ones(len(kept), np.float32),
            points,
            heatmaps,
        )
