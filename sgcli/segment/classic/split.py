"""Splitting a region of touching objects, recursively: height first, then cautious colour.

A region is cut at rising height levels (:func:`height_split`): two objects
show as a *valley* (at some level the region falls apart into separate peaks)
or a *step* (a thick plateau, the top of a lower object, vanishes between
close levels while a taller part beside it rises well above). The parts are
then flooded from those seeds down the height field (a watershed, made
reluctant to cross colour edges, :func:`flood_parts`), so an object's sides
stay with its top. One object's surface stays connected at every level.

Where the height shows nothing, a 2-means clustering of the region's colour
splits it only on clear evidence (:func:`two_colours`): far-apart colours,
each cluster one coherent blob (stripes, checkers and dots of one textured
object give fragments), neither part enclosed by the other (labels, rings,
:func:`shared_outline`), a sharp colour edge between them (shading and colour
gradients give soft ones) and a waist where they meet. When unsure the region
stays whole.

Regions mostly off the table's convex hull (a robot, a shelf) are not split
(:func:`split_region`).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy import ndimage

from sgcli.segment.classic.config import ClassicConfig
from sgcli.segment.classic.regions import (
    cover,
    crop_box,
    kernel,
    largest_blob,
    nearest_index,
    solidity,
    thickness,
)


def split_region(
    c: ClassicConfig,
    region: np.ndarray,
    lab: np.ndarray,
    grad: np.ndarray,
    height: np.ndarray,
    hull: np.ndarray,
    min_px: int,
    depth: int,
    jump: np.ndarray | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Split one region where it clearly holds several objects: by height, then colour.

    The region before a split stays as an alternative proposal (in case the
    cut was wrong) unless the parts meet at a depth edge: where at least
    boundary between touching parts is a depth edge (a jump or a height step,
    :func:`boundary_kind`), one object occludes or stands before the other and the
    cut is right (:func:`cut_at_depth_edges`, ``cut_at_edges``). On the real
    Kinect frame the region of the cup with the glue bottle otherwise won the
    glue's selection.

    Args:
        region: (H, W) bool; lab: (H, W, 3) weighted Lab; grad: (H, W) colour
            gradient; height: (H, W) float32 metres (NaN unknown); hull: (H, W)
            bool, the table's convex hull.
        min_px: smallest part (px); depth: split levels left; jump: (H, W) bool
            depth discontinuities, or None (the region before a split always stays).

    Returns:
        (primary masks, alternative masks), full-size (H, W) bool.
    """
    area = int(region.sum())
    if depth <= 0 or area < 2 * min_px:
        return [region], []
    if (region & hull).sum() < c.split_on_table * area:
        return [region], []  # off the table (a robot, a shelf): not worth splitting
    ys, xs = crop_box(region, 2)
    sub = region[ys, xs]
    factor = min(1.0, math.sqrt(c.split_pixels / area))
    if factor < 1.0:  # a large region: find the split at a lower resolution, then upsample
        h, w = sub.shape
        size = (max(1, round(w * factor)), max(1, round(h * factor)))
        small = cv2.resize(sub.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST)
        parts = height_split(
            c,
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
            parts = cover(sub, [largest_blob(u.astype(bool) & sub) for u in up])
            if min(int(q.sum()) for q in parts) == 0:
                parts = None
    else:
        parts = height_split(c, sub, height[ys, xs], grad[ys, xs], min_px)
    verdict = "yes" if parts else "no"
    if not parts and c.colour_split:
        verdict, parts = two_colours(c, sub, lab[ys, xs], grad[ys, xs], min_px)
    if verdict == "no":
        return [region], []
    full = []
    for part in parts:
        m = np.zeros_like(region)
        m[ys, xs] = part
        full.append(m)
    if verdict == "maybe":
        return [region], full
    certain = c.cut_at_edges and jump is not None and cut_at_depth_edges(c, full, height, jump, 5)
    primaries, alternatives = [], [] if certain else [region]
    for m in full:
        p, a = split_region(c, m, lab, grad, height, hull, min_px, depth - 1, jump)
        primaries.extend(p)
        alternatives.extend(a)
    return primaries, alternatives


def boundary_kind(
    c: ClassicConfig,
    a: np.ndarray,
    b: np.ndarray,
    grown_a: np.ndarray,
    grown_b: np.ndarray,
    height: np.ndarray,
    jump: np.ndarray,
) -> str | None:
    """How two touching parts meet: ``"edge"`` (a depth edge), ``"smooth"`` (one surface) or None.

    The band is each part's pixels within the other's dilation (``grown_*``).
    A depth edge: ``edge_jump_fraction`` or more of the band is a depth jump
    (an occlusion), or the median heights of the two sides differ by
    ``smooth_step_m`` or more (a step, e.g. a cup before a taller bottle).
    None: not touching, or fewer than 4 known heights on a side.

    Args:
        a, b: (H, W) bool parts; height: (H, W) float32 metres, NaN unknown;
            jump: (H, W) bool depth discontinuities.
    """
    side_b, side_a = grown_a & b, grown_b & a
    if side_b.sum() < 4:
        return None
    ha, hb = height[side_a], height[side_b]
    ha, hb = ha[np.isfinite(ha)], hb[np.isfinite(hb)]
    if len(ha) < 4 or len(hb) < 4:
        return None
    if jump[side_a | side_b].mean() >= c.edge_jump_fraction:
        return "edge"
    return "smooth" if abs(float(np.median(ha)) - float(np.median(hb))) < c.smooth_step_m else "edge"


def cut_at_depth_edges(
    c: ClassicConfig, parts: list[np.ndarray], height: np.ndarray, jump: np.ndarray, band_px: int
) -> bool:
    """Whether the parts touch and every boundary between touching parts is a depth edge."""
    k = kernel(band_px)
    grown = [cv2.dilate(p.astype(np.uint8), k).astype(bool) for p in parts]
    kinds = [
        boundary_kind(c, parts[i], parts[j], grown[i], grown[j], height, jump)
        for i in range(len(parts))
        for j in range(i + 1, len(parts))
    ]
    kinds = [kd for kd in kinds if kd is not None]
    return bool(kinds) and all(kd == "edge" for kd in kinds)


def height_split(
    c: ClassicConfig, region: np.ndarray, height: np.ndarray, grad: np.ndarray, min_px: int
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
    values = height[region]
    values = values[np.isfinite(values)]
    if len(values) < min_px // 4:
        return None
    top = float(np.percentile(values, 99))
    need = max(min_px, c.split_min_part * region.sum())
    # unknown heights take their nearest known one: a valley needs measured low pixels
    known = region & np.isfinite(height)
    near, _ = nearest_index(known)
    hz = np.where(region, np.nan_to_num(height, nan=0.0).ravel()[near].reshape(height.shape), -1)
    k3 = kernel(3)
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
            parts = flood_parts(region, lab, peak, need, cost)
            if parts:
                return parts
        if len(history) >= 2 and cut.any():  # step
            gone = cv2.morphologyEx(history[-2] & ~cut, cv2.MORPH_OPEN, k3)
            plateau = largest_blob(gone.astype(bool))
            rest = cut.astype(bool) & (hz > level + c.valley_m)
            if (
                plateau.sum() >= 0.5 * need
                and rest.sum() >= max(4, min_px // 8)
                and thickness(plateau) >= c.plateau_thickness * math.sqrt(plateau.sum())
            ):
                seeds = np.where(plateau, 1, np.where(cut > 0, 2, 0))
                parts = flood_parts(region, seeds, np.array([False, True, True]), need, cost)
                if parts and shared_outline(parts[0], parts[1]) <= c.split_enclosure:
                    return parts
        history.append(cut)
        level += max(c.level_step_m, c.level_growth * level)
    return None


def flood_parts(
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
            return cover(region, [largest_blob(owner == i) for i in np.flatnonzero(big)])
        use = big
    return None


def shared_outline(a: np.ndarray, b: np.ndarray) -> float:
    """The larger of the fractions of ``a``'s and ``b``'s outlines that touch the other."""
    k3 = kernel(3)
    ring_a = cv2.dilate(a.astype(np.uint8), k3).astype(bool) & ~a
    ring_b = cv2.dilate(b.astype(np.uint8), k3).astype(bool) & ~b
    return max((ring_a & b).sum() / max(1, ring_a.sum()), (ring_b & a).sum() / max(1, ring_b.sum()))


def two_colours(
    c: ClassicConfig, region: np.ndarray, lab: np.ndarray, grad: np.ndarray, min_px: int
) -> tuple[str, list[np.ndarray]]:
    """2-means on a region's colours and the tests of a real split.

    Args:
        region: (h, w) bool crop; lab: (h, w, 3); grad: (h, w).

    Returns:
        ("yes" | "maybe" | "no", the two part masks (h, w) bool when not "no").
    """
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
        opened = cv2.morphologyEx(member.astype(np.uint8), cv2.MORPH_OPEN, kernel(3))
        blob = largest_blob(opened.astype(bool))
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
    near, _ = nearest_index(seeds > 0)
    owner = np.where(region, seeds.ravel()[near], 0)
    parts = [owner == 1, owner == 2]
    # one part enclosed by the other: a label, a ring or a dot pattern, not two objects
    if shared_outline(parts[0], parts[1]) > c.split_enclosure:
        return "no", []
    # a sharp colour edge between the parts, and a waist where they meet
    boundary = cv2.dilate(parts[0].astype(np.uint8), kernel(3)).astype(bool) & parts[1]
    interior = region & ~cv2.dilate(boundary.astype(np.uint8), kernel(5)).astype(bool)
    edge = float(np.mean(grad[boundary])) if boundary.any() else 0.0
    inner = float(np.median(grad[interior])) if interior.any() else edge
    waist = min(solidity(p) for p in parts) - solidity(region)
    if edge >= c.split_edge_ratio * max(inner, 1e-3) and waist >= c.split_waist:
        return "yes", parts
    return "maybe", parts
