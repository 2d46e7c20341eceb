"""Exact rotated-rectangle IoU, vectorised in numpy.

:func:`rect_iou` (one against many), :func:`pairwise_iou` (all pairs) and
:func:`paired_iou` (pair by pair): Sutherland-Hodgman clipping of one quad by
the other's four half-planes, all pairs at once, then the shoelace area.
Pairs whose circumscribed circles do not meet are 0 without clipping. The
values follow detectron2's and mmcv's ``box_iou_rotated`` (their published
test fixtures, converted to our angle convention) and shapely's polygon
intersection (within 1e-6), see tests/geometry/test_exact_iou.py.

:func:`rect_polygon_iou` takes annotated quadrilaterals (OCID-grasp's
ground truth, which are not exact rectangles) instead of the second set of
rectangles: each quad is clipped by the rectangle's four half-planes. Clipping
a polygon by a convex one is exact for any *simple* polygon, convex or not
(Sutherland-Hodgman may leave zero-width slivers along the clip edges, whose
signed area is zero), so a concave quad needs no special rule; a
self-intersecting ("bow-tie") quad has no well-defined area and is reported by
:func:`quads_simple` for the caller to handle.

Degenerate input. A rectangle with ``w <= 0`` or ``h <= 0`` has exact IoU 0
with everything (itself included); one with a non-finite value gives NaN,
which never matches (``NaN > 0.25`` is false).
"""

from __future__ import annotations

import numpy as np

from sgcli.geometry._input import _as_rect, _as_rects, _status

#: Pairs clipped at once (bounds the temporary arrays to a few tens of MB).
_CHUNK_PAIRS = 1 << 16


def _clip_halfplane(
    pts: np.ndarray, count: np.ndarray, normal: np.ndarray, offset: np.ndarray, eps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """One Sutherland-Hodgman step for P polygons at once.

    Keeps the part of each polygon where ``offset - <p, normal> >= -eps``.

    Args:
        pts: (P, K, 2) vertices; slots ``count[p]`` and beyond are padding.
        count: (P,) number of vertices of each polygon.
        normal: (P, 2) outward unit normal of the clipping line.
        offset: (P,) the line is ``<p, normal> = offset``.
        eps: (P,) inside tolerance (pixels).

    Returns:
        The clipped polygons (P, K', 2) and their vertex counts (P,).
    """
    n_poly, k = pts.shape[:2]
    slots = np.arange(k)
    valid = slots[None, :] < count[:, None]
    nxt_idx = np.where(slots[None, :] + 1 < count[:, None], slots[None, :] + 1, 0)
    nxt = np.take_along_axis(pts, nxt_idx[:, :, None], axis=1)
    side = offset[:, None] - (pts[:, :, 0] * normal[:, None, 0] + pts[:, :, 1] * normal[:, None, 1])
    side_nxt = np.take_along_axis(side, nxt_idx, axis=1)
    inside = side >= -eps[:, None]
    inside_nxt = side_nxt >= -eps[:, None]
    crossing = valid & (inside != inside_nxt)
    # Where the edge crosses the line, side and side_nxt lie on either side of -eps:
    # the denominator is not zero.
    denom = np.where(crossing, side - side_nxt, 1.0)
    t = np.clip(np.where(crossing, side / denom, 0.0), 0.0, 1.0)
    cut = pts + t[:, :, None] * (nxt - pts)

    # Each input vertex gives up to two outputs: itself (if inside), then the crossing point.
    out = np.stack([pts, cut], axis=2).reshape(n_poly, 2 * k, 2)
    keep = np.stack([valid & inside, crossing], axis=2).reshape(n_poly, 2 * k)
    new_count = keep.sum(axis=1)
    width = max(int(new_count.max(initial=0)), 1)
    rows, cols = np.nonzero(keep)
    dest = (np.cumsum(keep, axis=1) - 1)[rows, cols]
    compact = np.zeros((n_poly, width, 2))
    compact[rows, dest] = out[rows, cols]
    return compact, new_count


def _polygon_area(pts: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Shoelace area (P,) of (P, K, 2) polygons with ``count`` vertices each (>= 0)."""
    k = pts.shape[1]
    slots = np.arange(k)
    valid = slots[None, :] < count[:, None]
    nxt_idx = np.where(slots[None, :] + 1 < count[:, None], slots[None, :] + 1, 0)
    nxt = np.take_along_axis(pts, nxt_idx[:, :, None], axis=1)
    cross = pts[:, :, 0] * nxt[:, :, 1] - pts[:, :, 1] * nxt[:, :, 0]
    return 0.5 * np.abs(np.where(valid, cross, 0.0).sum(axis=1))


def _intersection_area(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact intersection area (P,) of proper rectangle pairs a[p], b[p] (P, 5)."""
    # Work relative to a's centre: large image coordinates cancel out exactly.
    cb = b[:, :2] - a[:, :2]
    ua = np.stack([np.cos(a[:, 2]), -np.sin(a[:, 2])], axis=1)
    va = np.stack([np.sin(a[:, 2]), np.cos(a[:, 2])], axis=1)
    hu, hv = (a[:, 3] / 2)[:, None], (a[:, 4] / 2)[:, None]
    pts = np.stack(
        [-hu * ua - hv * va, hu * ua - hv * va, hu * ua + hv * va, -hu * ua + hv * va], 1
    )
    count = np.full(len(a), 4)

    ub = np.stack([np.cos(b[:, 2]), -np.sin(b[:, 2])], axis=1)
    vb = np.stack([np.sin(b[:, 2]), np.cos(b[:, 2])], axis=1)
    scale = np.maximum.reduce([a[:, 3], a[:, 4], b[:, 3], b[:, 4]]) + np.hypot(cb[:, 0], cb[:, 1])
    eps = 1e-12 * scale
    along_u = (cb * ub).sum(axis=1)
    along_v = (cb * vb).sum(axis=1)
    for normal, offset in (
        (ub, along_u + b[:, 3] / 2),
        (-ub, -along_u + b[:, 3] / 2),
        (vb, along_v + b[:, 4] / 2),
        (-vb, -along_v + b[:, 4] / 2),
    ):
        pts, count = _clip_halfplane(pts, count, normal, offset, eps)
    return _polygon_area(pts, count)


def _iou_from_areas(inter: np.ndarray, area_a: np.ndarray, area_b: np.ndarray) -> np.ndarray:
    inter = np.minimum(inter, np.minimum(area_a, area_b))
    union = area_a + area_b - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        iou = np.where(union > 0, inter / np.where(union > 0, union, 1.0), 0.0)
    return np.clip(iou, 0.0, 1.0)


def _paired_iou_checked(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU (P,) of pairs (P, 5), (P, 5) already as float64."""
    out = np.zeros(len(a))
    fin_a, prop_a = _status(a)
    fin_b, prop_b = _status(b)
    out[~(fin_a & fin_b)] = np.nan
    both = prop_a & prop_b
    radius_a = 0.5 * np.hypot(a[:, 3], a[:, 4])
    radius_b = 0.5 * np.hypot(b[:, 3], b[:, 4])
    with np.errstate(invalid="ignore", over="ignore"):
        dist = np.hypot(a[:, 0] - b[:, 0], a[:, 1] - b[:, 1])
        near = both & (dist <= (radius_a + radius_b) * (1 + 1e-9))
    idx = np.flatnonzero(near)
    for start in range(0, len(idx), _CHUNK_PAIRS):
        sel = idx[start : start + _CHUNK_PAIRS]
        aa, bb = a[sel], b[sel]
        inter = _intersection_area(aa, bb)
        out[sel] = _iou_from_areas(inter, aa[:, 3] * aa[:, 4], bb[:, 3] * bb[:, 4])
    return out


def paired_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact IoU of rectangle pairs ``a[i]``, ``b[i]``.

    Args:
        a: (N, 5) rectangles (or (5,), broadcast against b).
        b: (N, 5) rectangles (or (5,)).

    Returns:
        (N,) float64 IoU in [0, 1]; 0 for a rectangle with no area, NaN for a
        non-finite one.
    """
    a, b = _as_rects(a, "a"), _as_rects(b, "b")
    a, b = np.broadcast_arrays(a, b)
    return _paired_iou_checked(np.ascontiguousarray(a), np.ascontiguousarray(b))


def pairwise_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact IoU of every rectangle of ``a`` with every rectangle of ``b``.

    Args:
        a: (M, 5) rectangles.
        b: (N, 5) rectangles.

    Returns:
        (M, N) float64 IoU in [0, 1] (0 for no area, NaN for non-finite input).
    """
    a, b = _as_rects(a, "a"), _as_rects(b, "b")
    m, n = len(a), len(b)
    out = np.zeros((m, n))
    if m == 0 or n == 0:
        return out
    fin_a, prop_a = _status(a)
    fin_b, prop_b = _status(b)
    out[~fin_a, :] = np.nan
    out[:, ~fin_b] = np.nan
    radius_a = 0.5 * np.hypot(a[:, 3], a[:, 4])
    radius_b = 0.5 * np.hypot(b[:, 3], b[:, 4])
    rows_per_chunk = max(1, (1 << 20) // n)
    for r0 in range(0, m, rows_per_chunk):
        r1 = min(m, r0 + rows_per_chunk)
        with np.errstate(invalid="ignore", over="ignore"):
            dist = np.hypot(a[r0:r1, None, 0] - b[None, :, 0], a[r0:r1, None, 1] - b[None, :, 1])
            near = (
                prop_a[r0:r1, None]
                & prop_b[None, :]
                & (dist <= (radius_a[r0:r1, None] + radius_b[None, :]) * (1 + 1e-9))
            )
        ii, jj = np.nonzero(near)
        ii += r0
        for start in range(0, len(ii), _CHUNK_PAIRS):
            si, sj = ii[start : start + _CHUNK_PAIRS], jj[start : start + _CHUNK_PAIRS]
            aa, bb = a[si], b[sj]
            inter = _intersection_area(aa, bb)
            out[si, sj] = _iou_from_areas(inter, aa[:, 3] * aa[:, 4], bb[:, 3] * bb[:, 4])
    return out


def rect_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact IoU of one rectangle against many.

    Args:
        a: (5,) rectangle.
        b: (N, 5) rectangles.

    Returns:
        (N,) float64 IoU in [0, 1] (0 for no area, NaN for non-finite input).
    """
    return pairwise_iou(_as_rect(a, "a")[None], b)[0]


def _segments_cross(p: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Whether segments p-q and r-s (each (N, 2)) cross at a point inside both (strictly)."""

    def orient(a, b, c):
        return np.sign((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    return (orient(p, q, r) * orient(p, q, s) < 0) & (orient(r, s, p) * orient(r, s, q) < 0)


def quads_simple(polygons: np.ndarray) -> np.ndarray:
    """Which quads (N, 4, 2) are simple (no two opposite edges cross): convex or concave.

    A self-intersecting ("bow-tie") quad, whose edges p0-p1 and p2-p3 or p1-p2
    and p3-p0 cross, is False; so is a non-finite one.
    """
    q = np.asarray(polygons, dtype=np.float64).reshape(-1, 4, 2)
    finite = np.isfinite(q).all(axis=(1, 2))
    with np.errstate(invalid="ignore"):
        bow = _segments_cross(q[:, 0], q[:, 1], q[:, 2], q[:, 3]) | _segments_cross(
            q[:, 1], q[:, 2], q[:, 3], q[:, 0]
        )
    return finite & ~bow


def rect_polygon_iou(a: np.ndarray, polygons: np.ndarray) -> np.ndarray:
    """Exact IoU of one rectangle against many simple quadrilaterals.

    Args:
        a: (5,) rectangle.
        polygons: (N, 4, 2) ``(x, y)`` corners, in either winding; each must
            be simple (:func:`quads_simple`), else its value is meaningless.

    Returns:
        (N,) float64 IoU in [0, 1]: 0 for a rectangle or quad with no area,
        NaN for non-finite input.
    """
    a = _as_rect(a, "a")
    q = np.asarray(polygons, dtype=np.float64).reshape(-1, 4, 2)
    n = len(q)
    out = np.zeros(n)
    if n == 0:
        return out
    fin_a, prop_a = _status(a[None])
    finite_q = np.isfinite(q).all(axis=(1, 2))
    out[~finite_q] = np.nan
    if not fin_a[0]:
        out[:] = np.nan
        return out
    if not prop_a[0]:
        return out
    idx = np.flatnonzero(finite_q)
    for start in range(0, len(idx), _CHUNK_PAIRS):
        sel = idx[start : start + _CHUNK_PAIRS]
        pts = q[sel] - a[None, None, :2]  # relative to the rectangle's centre
        count = np.full(len(sel), 4)
        area_q = _polygon_area(pts, count)
        u = np.array([np.cos(a[2]), -np.sin(a[2])])
        v = np.array([np.sin(a[2]), np.cos(a[2])])
        scale = max(a[3], a[4]) + np.abs(pts).max(axis=(1, 2))
        eps = 1e-12 * scale
        clipped, clipped_count = pts, count
        for normal, half in ((u, a[3] / 2), (-u, a[3] / 2), (v, a[4] / 2), (-v, a[4] / 2)):
            normals = np.broadcast_to(normal, (len(sel), 2))
            offsets = np.full(len(sel), half)
            clipped, clipped_count = _clip_halfplane(clipped, clipped_count, normals, offsets, eps)
        inter = _polygon_area(clipped, clipped_count)
        out[sel] = _iou_from_areas(inter, np.full(len(sel), a[3] * a[4]), area_q)
    return out
