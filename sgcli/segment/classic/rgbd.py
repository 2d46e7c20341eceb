"""The RGB-D path: objects as what stands above the support plane, and their proposals.

**Objects** are pixels standing more than ``min_height_m`` above the plane
(toward the camera; 8 mm is well above 1-2 mm Kinect noise). Depth
discontinuities (neighbours more than ``jump_m`` apart, also across a short
run of invalid pixels: one object occluding another, :func:`depth_jumps`) are
cut, a small opening removes noise and the connected regions are the object
seeds. Invalid depth is common exactly where it matters (mixed pixels at
object edges, the emitter's shadow beside objects, dark and shiny surfaces):
invalid pixels near an object join it when their colour is closer to their
nearest object pixel than to their nearest table pixel (Lab), and seeds grow
into the rims lower than ``min_height_m`` (hysteresis down to
``rim_height_m``) and into the above-plane pixels the cut and the opening
removed (:func:`grow_seeds`). A small object also grows into the plane-band
pixels of its own colour beside it (a flat object's thin parts,
:func:`thin_parts`) and is cut again by colour, GrabCut seeded by its region
(a flat object's depth is registered off its colour, :func:`colour_cut`). Holes of an object that look like the rim around them
rather than like the table (a cup's inside), or lie below the plane band, are
filled; a ring's hole, which shows the table, is not (:func:`fill_object_holes`).
Each region is then split where it holds several touching objects
(``sgcli.segment.classic.split``), and the parts that meet on one smooth depth
surface are joined again as extra proposals (:func:`smooth_unions`).

**Proposals** (:func:`rgbd_candidates`): the plane's inlier pixels (the
largest proposal, so the paper's filter takes it as the support plane and
removes it), one mask per object region and, like a real zero-shot
segmentator's multi-granularity output, lower-scored alternatives: the regions
before a split, the parts of a colour split that was not clear enough and
unions of touching regions (in case a cut was wrong, :func:`touching_unions`).
Scores in (0, 1] combine the region's median height above the plane with its
convexity (:func:`region_score`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sgcli.segment.classic.candidates import Candidate
from sgcli.segment.classic.config import ClassicConfig
from sgcli.segment.classic.plane import plane_heights, plane_mask
from sgcli.segment.classic.regions import (
    colour_gradient,
    convex_hull,
    crop_box,
    fill_holes,
    kernel,
    largest_blob,
    nearest_index,
    odd,
    pixel_scale,
    solidity,
    to_lab,
    touching_pairs,
)
from sgcli.segment.classic.split import boundary_kind, split_region
from sgcli.segment.grabcut import grabcut_foreground


def rgbd_candidates(
    c: ClassicConfig,
    rgb: np.ndarray,
    depth: np.ndarray,
    valid: np.ndarray,
    intrinsics: np.ndarray | None,
) -> list[Candidate]:
    """RGB-D proposals: the plane, then object regions (best first), then alternatives.

    Args:
        rgb: (H, W, 3) uint8; depth: (H, W) float32 metres; valid: (H, W) bool
            usable depth; intrinsics: (3, 3) or None (a nominal pinhole is used).
    """
    h, w = depth.shape
    scale = pixel_scale(h, w)
    min_px = max(4, int(c.min_region * h * w))
    height, plane_fraction = plane_heights(c, depth, valid, intrinsics)
    hv = np.nan_to_num(height, nan=0.0)
    in_range = hv < c.max_height_m
    table = valid & (np.abs(hv) < c.table_band_m)
    above = valid & (hv > c.min_height_m) & in_range
    rim = valid & (hv > c.rim_height_m) & in_range
    jump = depth_jumps(np.where(valid, depth, np.nan).astype(np.float32), c.jump_m, c.jump_gap_px)
    lab = to_lab(cv2.blur(rgb, (3, 3)), c.lightness_weight)

    # invalid pixels near objects that look like the object rather than the table
    reach = c.hole_reach * math.hypot(h, w)
    solid = above & ~jump
    nan_like = np.zeros((h, w), bool)
    if solid.any():
        near_obj, dist = nearest_index(solid)
        flat_lab = lab.reshape(-1, 3)
        d_obj = np.linalg.norm(lab - flat_lab[near_obj].reshape(h, w, 3), axis=-1)
        if table.any():
            near_tab, _ = nearest_index(table)
            d_tab = np.linalg.norm(lab - flat_lab[near_tab].reshape(h, w, 3), axis=-1)
        else:
            d_tab = np.full((h, w), np.inf, np.float32)
        nan_like = ~valid & ~jump & (dist <= reach) & (d_obj < c.hole_colour_margin * d_tab)

    # object seeds: connected solid pixels, bridged over object-coloured depth holes
    side = odd(c.opening_px * scale)
    core = cv2.morphologyEx(
        (solid | nan_like).astype(np.uint8), cv2.MORPH_OPEN, kernel(side)
    ).astype(bool)
    n_lab, labels = cv2.connectedComponents(core.astype(np.uint8), connectivity=8)
    n_solid = np.bincount(labels[core & solid], minlength=n_lab)
    n_all = np.bincount(labels.ravel(), minlength=n_lab)
    ok = (n_all >= max(4, min_px // 4)) & (n_solid >= max(2, min_px // 8))
    ok[0] = False
    labels = np.where(ok[labels], labels, 0).astype(np.int32)
    small = ok & (n_all < c.thin_max_region * h * w)
    if c.thin_colour_margin > 0 and small.any():
        # a small object may be a flat one whose thin parts sit in the plane band
        seeds = solid & small[labels]
        low = valid & ~jump & ~above & (hv > -c.table_band_m)
        thin = thin_parts(c, lab, low, seeds, table, reach, scale)
        table &= ~thin
        rim |= thin
    if labels.any():
        labels = grow_seeds(labels, jump, above, rim, nan_like, table, reach, scale)
    plane = plane_mask(table & (labels == 0), valid, labels > 0, scale)

    candidates: list[Candidate] = [Candidate(plane, max(0.05, min(1.0, plane_fraction)))]
    regions: list[tuple[np.ndarray, float]] = []  # (mask, score) of primary object regions
    alternatives: list[tuple[np.ndarray, float]] = []
    grad = colour_gradient(lab)
    hull = convex_hull(plane)
    for lab_id in np.unique(labels[labels > 0]):
        region = largest_blob(labels == lab_id)
        if region.sum() < min_px:
            continue
        region = fill_object_holes(region, lab, table, height, c.table_band_m)
        if c.thin_grabcut_px > 0 and region.sum() < c.thin_max_region * h * w:
            region = colour_cut(rgb, region, odd(c.thin_grabcut_px * scale))
        parts, alts = split_region(c, region, lab, grad, height, hull, min_px, c.max_split_depth, jump)
        for part in parts:
            regions.append((part, region_score(c, part, height)))
        if c.smooth_step_m > 0 and len(parts) > 2:
            for union in smooth_unions(c, parts, height, jump, scale):
                regions.append((union, region_score(c, union, height)))
        for alt in alts:
            alternatives.append((alt, c.alternative_factor * region_score(c, alt, height)))
    if c.alternatives:
        alternatives.extend(touching_unions(c, regions, height, jump, scale))
    plane_area = int(plane.sum())
    ordered = sorted(regions, key=lambda r: -r[1])
    if c.alternatives:
        ordered += sorted(alternatives, key=lambda r: -r[1])
    for mask, score in ordered:
        if mask.sum() < plane_area:  # the plane stays the largest proposal
            candidates.append(Candidate(mask, score))
    return candidates


def depth_jumps(depth: np.ndarray, threshold: float, gap: int) -> np.ndarray:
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


def grow_seeds(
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
    near, dist = nearest_index(seeds)
    side = odd(3 * scale)
    rim = cv2.morphologyEx((rim & ~jump).astype(np.uint8), cv2.MORPH_OPEN, kernel(3))
    n_rim, rim_lab = cv2.connectedComponents(rim | seeds.astype(np.uint8), connectivity=8)
    touched = np.zeros(n_rim, bool)
    touched[rim_lab[seeds]] = True
    touched[0] = False
    join = ~seeds & (dist <= reach) & (above | nan_like | touched[rim_lab])
    grown = labels.copy()
    grown[join] = labels.ravel()[near[join]]
    # close pinholes inside each object (e.g. specular spots the colour test left out)
    closed = cv2.morphologyEx(grown.astype(np.float32), cv2.MORPH_CLOSE, kernel(side))
    fill = (grown == 0) & ~table & (closed > 0)
    fill &= cv2.dilate(grown.astype(np.float32), kernel(side)) == closed
    grown[fill] = closed[fill].astype(np.int32)
    return grown


def thin_parts(
    c: ClassicConfig,
    lab: np.ndarray,
    low: np.ndarray,
    solid: np.ndarray,
    table: np.ndarray,
    reach: float,
    scale: float,
) -> np.ndarray:
    """Low pixels (inside the plane band) that belong to a flat object beside them.

    A thin object lying flat (a plug's blade, a lid, a sheet) rises less than
    ``min_height_m`` over much of its area, so its height puts it in the table.
    Such a pixel is taken as object when its colour is much closer to its
    nearest object pixel than to the table *away from the objects* around it
    (``d_obj < thin_colour_margin * d_table``; the local table colour is the
    box-filtered mean of the table pixels more than a few pixels from any
    object, so a mixed edge pixel does not stand for the table). The caller
    keeps only those connected to an object (``grow_seeds``'s rim rule), so
    a patch of other colour on the table far from objects stays table.

    Args:
        lab: (H, W, 3) weighted Lab; low: (H, W) bool candidates (valid, not
            above the plane, not below its band); solid: object pixels; table:
            plane-band pixels.

    Returns:
        (H, W) bool.
    """
    h, w = solid.shape
    near_obj, dist = nearest_index(solid)
    d_obj = np.linalg.norm(lab - lab.reshape(-1, 3)[near_obj].reshape(h, w, 3), axis=-1)
    near = cv2.dilate(solid.astype(np.uint8), kernel(odd(9 * scale))).astype(bool)
    far = (table & ~near).astype(np.float32)
    side = odd(41 * scale)
    weight = cv2.blur(far, (side, side))
    if not far.any():
        return np.zeros(low.shape, bool)
    local = np.stack([cv2.blur(lab[..., k] * far, (side, side)) for k in range(3)], axis=-1)
    overall = lab[far > 0].mean(axis=0)
    has = weight > 1e-3
    local = np.where(has[..., None], local / np.maximum(weight, 1e-3)[..., None], overall)
    d_tab = np.linalg.norm(lab - local, axis=-1)
    return low & (dist <= reach) & (d_obj < c.thin_colour_margin * d_tab)


def colour_cut(rgb: np.ndarray, region: np.ndarray, ring: int) -> np.ndarray:
    """A small object's region cut again by colour: GrabCut seeded by the region.

    A flat object's depth is only a few millimetres above the table's noise
    and, on a Kinect, registered a few pixels off its colour: the region found
    from depth holds the object's shadow on one side and misses its edge on
    the other (the plug of the real Kinect frame, whose pose centre lay
    outside it). GrabCut is seeded with the region's core (eroded) as sure
    object, the region as probable object, a ring ``ring`` px wide around it
    as probable background and the rest of a window as background. Its
    largest blob, holes filled, replaces the region unless it keeps under half
    of the region or more than doubles it (then the region stays).

    Args:
        rgb: (H, W, 3) uint8; region: (H, W) bool; ring: odd width in px.
    """
    ys, xs = crop_box(region, 3 * ring)
    sub = region[ys, xs].astype(np.uint8)
    near = cv2.dilate(sub, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * ring + 1, 2 * ring + 1)))
    core = cv2.erode(sub, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (7, 7)))
    if not core.any():
        return region
    labels = np.full(sub.shape, cv2.GC_BGD, np.uint8)
    labels[near > 0] = cv2.GC_PR_BGD
    labels[sub > 0] = cv2.GC_PR_FGD
    labels[core > 0] = cv2.GC_FGD
    cut = fill_holes(largest_blob(grabcut_foreground(rgb[ys, xs], labels)))
    area, kept = int(sub.sum()), int((cut & (sub > 0)).sum())
    if kept < 0.5 * area or cut.sum() > 2 * area:
        return region
    out = np.zeros_like(region)
    out[ys, xs] = cut
    return out


def fill_object_holes(
    region: np.ndarray,
    lab: np.ndarray,
    table: np.ndarray,
    height: np.ndarray | None = None,
    band: float = 0.0,
) -> np.ndarray:
    """Fill the holes of a region that look like the object around them rather than the table.

    A cup's inside reads as table height (or, by the Kinect's multipath,
    below it) but has the cup's colour; a ring's hole shows the table. A hole
    is compared with the region's pixels around it (its rim, so that in a
    region of several touching objects the cup's hole is compared with the
    cup) and with the table pixels around the region; it is filled when its
    colour is closer to its rim's, or when its median height lies below the
    plane band (``-band``: what is seen there is inside a container, not
    the table).

    Args:
        region: (H, W) bool; lab: (H, W, 3) weighted Lab; table: (H, W) bool
            plane pixels; height: (H, W) float32 metres (NaN unknown) or None.
    """
    ys, xs = crop_box(region, 4)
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
    ring = cv2.dilate(filled.astype(np.uint8), kernel(5)).astype(bool) & ~filled
    ring &= table[ys, xs]
    if not ring.any():
        return region
    tab_colour = crop_lab[ring].mean(axis=0)
    crop_height = height[ys, xs] if height is not None else None
    out = region.copy()
    k5 = kernel(5)
    for i in np.flatnonzero(inner):
        hole = holes == i
        colour = crop_lab[hole].mean(axis=0)
        rim = cv2.dilate(hole.astype(np.uint8), k5).astype(bool) & sub
        obj_colour = crop_lab[rim].mean(axis=0) if rim.any() else crop_lab[sub].mean(axis=0)
        below = False
        if crop_height is not None and band > 0:
            values = crop_height[hole]
            values = values[np.isfinite(values)]
            below = len(values) > 0 and float(np.median(values)) < -band / 2
        if below or np.linalg.norm(colour - obj_colour) < np.linalg.norm(colour - tab_colour):
            out[ys, xs] |= hole
    return out


def region_score(c: ClassicConfig, mask: np.ndarray, height: np.ndarray) -> float:
    """Confidence in (0, 1]: height contrast above the plane times convexity.

    Args:
        mask: (H, W) bool; height: (H, W) float32 metres, NaN unknown.
    """
    values = height[mask]
    values = values[np.isfinite(values)]
    med = float(np.median(values)) if len(values) else 0.0
    contrast = 1.0 - math.exp(-max(med, 0.0) / (2.0 * c.min_height_m))
    return float(np.clip(contrast * math.sqrt(solidity(mask)), 0.01, 1.0))


def smooth_unions(
    c: ClassicConfig, parts: list[np.ndarray], height: np.ndarray, jump: np.ndarray, scale: float
) -> list[np.ndarray]:
    """Unions of the parts of one region that meet on one smooth depth surface.

    A split is right where two objects meet at a depth edge (an occlusion
    jump, or a step of their heights); the splitter also cuts one object
    with a complex relief (a drill: handle, body, battery) into fragments
    whose shared boundary is smooth. Two parts are *joined* when they meet on
    one surface (``sgcli.segment.classic.split.boundary_kind``: the heights on
    either side of their boundary, medians over a thin band each side, differ
    by less than ``smooth_step_m`` and under ``edge_jump_fraction`` of the band
    is a depth jump); every connected group of two or more joined parts is one
    more proposal, ranked with the primaries (the fragments stay too).

    Args:
        parts: (H, W) bool masks of one region; height: (H, W) float32 metres,
            NaN unknown; jump: (H, W) bool depth discontinuities.
    """
    n = len(parts)
    band = kernel(odd(5 * scale))
    grown = [cv2.dilate(p.astype(np.uint8), band).astype(bool) for p in parts]
    parent = list(range(n))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            if boundary_kind(c, parts[i], parts[j], grown[i], grown[j], height, jump) == "smooth":
                parent[find(i)] = find(j)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(find(i), []).append(i)
    out = []
    for members in groups.values():
        if 1 < len(members) < n or (len(members) == n and n > 1):
            union = np.zeros_like(parts[0])
            for i in members:
                union |= parts[i]
            out.append(union)
    return out


def touching_unions(
    c: ClassicConfig,
    regions: list[tuple[np.ndarray, float]],
    height: np.ndarray,
    jump: np.ndarray,
    scale: float,
) -> list[tuple[np.ndarray, float]]:
    """Unions of touching region pairs, as alternative proposals (in case a cut was wrong).

    With ``cut_at_edges``, not across a depth edge (a jump or a height step,
    ``sgcli.segment.classic.split.boundary_kind``): there one object occludes
    or stands before the other and the cut is right.
    """
    if len(regions) < 2:
        return []
    side = odd(3 * scale)
    grown = [cv2.dilate(m.astype(np.uint8), kernel(side)).astype(bool) for m, _ in regions]
    boxes = [cv2.boundingRect(g.astype(np.uint8)) for g in grown]
    out = []
    for i, j in touching_pairs(boxes):
        if not (grown[i] & regions[j][0]).any():
            continue
        if c.cut_at_edges:
            kind = boundary_kind(c, regions[i][0], regions[j][0], grown[i], grown[j], height, jump)
            if kind == "edge":
                continue
        union = regions[i][0] | regions[j][0]
        out.append((union, c.alternative_factor * region_score(c, union, height)))
    return out
