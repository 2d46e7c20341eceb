"""Grasp-rectangle geometry: IoU, angle difference, matching, containment, reprojection.

Every rectangle is ``(x, y, theta, w, h)`` as defined in
:mod:`sgcli.structures.rectangles` (centre in pixels, x = column, y = row with
image y down; ``theta`` counter-clockwise on screen; ``w`` the opening,
``h`` the jaw); corners always come from :func:`rectangles.to_corners`.
IoUs, angles and camera-frame values come back as float64, pixel counts as
int64.

What is here and who uses it:

- :func:`rect_iou`, :func:`pairwise_iou`, :func:`paired_iou`: exact
  rotated-rectangle IoU, vectorised in numpy (Sutherland-Hodgman clipping of
  one quad by the other's four half-planes, all pairs at once, then the
  shoelace area). Pairs whose circumscribed circles do not meet are 0
  without clipping.
- :func:`raster_iou`, :func:`paired_raster_iou`, :func:`raster_area`: GG-CNN's pixel-counting IoU
  (``GraspRectangle.iou`` in dougsm/ggcnn), reproduced without its canvas
  (see "GG-CNN's raster IoU" below).
- :func:`angle_difference`, :func:`grasp_matches`, :func:`any_match`:
  A_semGR (METHOD.md section 3): IoU > 0.25 and angle difference < 30 degrees
  modulo 180 degrees.
- :func:`points_in_rects`, :func:`point_in_any`: A_sem (the predicted centre
  inside a ground-truth rectangle, boundary included).
- :func:`reproject`, :func:`pixels_to_mm`, :func:`mm_to_pixels`: pixel grasp
  -> camera frame, and the GraspNet width bins in millimetres.

Degenerate input. A rectangle with ``w <= 0`` or ``h <= 0`` has exact IoU 0
with everything (itself included); one with a non-finite value gives NaN,
which never matches (``NaN > 0.25`` is false). The raster IoU draws what
GG-CNN would draw: a zero-size rectangle on a pixel centre is one pixel, a
negative size is drawn as its absolute value. Decisions are strict comparisons
with a margin of :data:`DECISION_EPS` against rounding: an IoU of exactly
0.25 or an angle difference of exactly 30 degrees, computed as 0.25 plus or
30 degrees minus a last-bit error, is not a match.

GG-CNN's raster IoU. GG-CNN keeps grasp corners as ``(row, col)`` points and
its angle ``atan2(-d_row, d_col)`` of the p0 -> p1 edge, wrapped to
[-pi/2, pi/2): the same counter-clockwise-on-screen angle as ours, and its
``Grasp.as_gr`` builds the same four corners as ``to_corners`` (its
``length`` is our ``w``, its ``width`` our ``h``), so ``(row, col) = (y, x)``
is the whole mapping. ``GraspRectangle.iou`` rasterises both polygons with
``skimage.draw.polygon`` (no ``shape``), adds them on a canvas and returns
``#(both) / #(either)``, or 0 when either polygon has no pixel. It returns 0
before rasterising when the angle difference is above 30 degrees (GG-CNN:
``<= 30`` passes; here the angle test is METHOD.md's strict ``< 30``, applied
in :func:`grasp_matches`, not inside :func:`raster_iou`).
``skimage.draw.polygon`` keeps the integer pixel centres ``(r, c)`` with
``r, c >= 0`` (and below ``shape`` when given) that its O'Rourke crossing test
calls inside, on an edge, or within 1e-12 of a vertex: the closed polygon,
boundary included, with on-edge pixels falling as rounding makes them fall
(an axis-aligned edge built with ``theta = -pi/2`` is tilted by 1e-16).
Older scikit-image releases called a half-open PNPOLY test instead, so
boundary pixels of GG-CNN runs made with them can differ. For a convex
polygon the kept pixels are, row by row, the integer columns between the
row's two edge crossings; :func:`raster_area` and :func:`raster_iou` count
them per row from the crossings, and send the few pixels within 1e-6 px of
a crossing (and the rows along nearly horizontal edges) through the same
crossing test in the same floating-point operations. The pixel counts equal
scikit-image 0.26's on integer, half-integer, 45-degree and random
rectangles alike, thousands of pairs at once instead of one canvas a pair.
``cv2.fillPoly`` is not the same rule (fixed-point vertices, pixels touched
by its edge walk: a 3 x 3 square with half-integer corners fills 16 pixels,
skimage 9), so it is not used.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sgcli.structures.rectangles import to_corners

#: Margin of the strict decisions (IoU > threshold, angle < threshold) and of
#: the boundary-inclusive containment tests, against floating-point rounding.
DECISION_EPS = 1e-9

#: Pairs clipped at once (bounds the temporary arrays to a few tens of MB).
_CHUNK_PAIRS = 1 << 16

#: Elements of a (rectangles x rows) raster table processed at once.
_CHUNK_ROW_CELLS = 1 << 21

#: Rectangles rasterised at once (similar spans: little padding).
_CHUNK_RECTS = 256

#: A raster table longer than this many rows is refused without ``shape``.
_MAX_RASTER_ROWS = 100_000


# --------------------------------------------------------------------------------------
# input handling


def _as_rects(rects: np.ndarray, name: str) -> np.ndarray:
    """Any array of rectangles -> (N, 5) float64."""
    arr = np.asarray(rects, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 5:
        raise ValueError(f"{name}: expected rectangles of shape (5,) or (N, 5), got {arr.shape}")
    return arr.reshape(-1, 5)


def _as_rect(rect: np.ndarray, name: str) -> np.ndarray:
    """One rectangle -> (5,) float64."""
    arr = np.asarray(rect, dtype=np.float64)
    if arr.size != 5:
        raise ValueError(f"{name}: expected one rectangle of shape (5,), got {arr.shape}")
    return arr.reshape(5)


def _status(rects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(finite, proper) masks of (N, 5) rectangles: proper = finite with w > 0 and h > 0."""
    finite = np.isfinite(rects).all(axis=1)
    with np.errstate(invalid="ignore"):
        proper = finite & (rects[:, 3] > 0) & (rects[:, 4] > 0)
    return finite, proper


# --------------------------------------------------------------------------------------
# exact IoU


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


# --------------------------------------------------------------------------------------
# GG-CNN's raster IoU
#
# skimage.draw.polygon tests every pixel centre of the polygon's bounding box
# with O'Rourke's crossing test (inside, on an edge or within 1e-12 of a
# vertex: kept). For a convex quad the kept pixels of a row are, up to
# rounding, the integers of one interval [xl, xr] between the row's two edge
# crossings. Here a row's pixels farther than _DELTA_C from both crossings
# are decided by the interval; the few others (and every pixel of a row
# within _DELTA_H of a nearly horizontal edge) go through the same crossing
# test, in the same floating-point operations, so that pixels lying on an
# edge fall as skimage's rounding makes them fall.

#: Columns closer than this to a row's crossing are decided by skimage's own test.
_DELTA_C = 1e-6

#: Rows within this of an edge flatter than this are decided pixel by pixel.
_DELTA_H = 1e-3

#: skimage's vertex tolerance in point_in_polygon.
_SKIMAGE_VERTEX_EPS = 1e-12


def _skimage_inside(corners: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """skimage's point_in_polygon != OUTSIDE, for Q points each with its own quad.

    Args:
        corners: (Q, 4, 2) quad corners ``(x, y)`` = skimage's ``(c, r)``.
        x, y: (Q,) pixel centres (column, row).

    Returns:
        (Q,) bool: inside, on an edge or on a vertex.
    """
    xp, yp = corners[:, :, 0], corners[:, :, 1]
    eps = _SKIMAGE_VERTEX_EPS
    x1 = xp[:, 3] - x
    y1 = yp[:, 3] - y
    r_cross = np.zeros(len(x), dtype=np.int64)
    l_cross = np.zeros(len(x), dtype=np.int64)
    vertex = np.zeros(len(x), dtype=bool)
    for i in range(4):
        x0 = xp[:, i] - x
        y0 = yp[:, i] - y
        vertex |= (-eps < x0) & (x0 < eps) & (-eps < y0) & (y0 < eps)
        straddle_r = (y0 > 0) != (y1 > 0)
        straddle_l = (y0 < 0) != (y1 < 0)
        with np.errstate(invalid="ignore", divide="ignore"):
            cross = (x0 * y1 - x1 * y0) / (y1 - y0)
        r_cross += straddle_r & (cross > 0)
        l_cross += straddle_l & (cross < 0)
        x1, y1 = x0, y0
    r_odd, l_odd = (r_cross & 1) == 1, (l_cross & 1) == 1
    return vertex | (r_odd != l_odd) | r_odd


def _rasterise(
    rects: np.ndarray, corners: np.ndarray, rows: np.ndarray, shape: tuple[int, int] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """skimage.draw.polygon's pixels of P rectangles on given rows.

    Args:
        rects: (P, 5) finite rectangles.
        corners: (P, 4, 2) their corners ``to_corners(rects)``, skimage's polygon.
        rows: (P, R) integer-valued rows (float64); NaN marks padding.
        shape: ``(H, W)`` to clip to, or None (only negative pixels are dropped).

    Returns:
        ``lo, hi`` (P, R) int64: columns lo..hi of each row are in (none where
        hi < lo); and ``ex_p, ex_r, ex_c`` (K,) int64: further pixels in, as
        (rectangle, row slot, column), none of them inside lo..hi.
    """
    ys = corners[:, :, 1]
    ymin, ymax = ys.min(axis=1)[:, None], ys.max(axis=1)[:, None]
    with np.errstate(invalid="ignore"):
        band = (rows >= ymin - _DELTA_C) & (rows <= ymax + _DELTA_C) & (rows >= 0)
        if shape is not None:
            band &= rows <= shape[0] - 1

    # The row's crossings from the rectangle's two slabs, |<p - c, u>| <= w/2 and
    # |<p - c, v>| <= h/2, in x relative to the centre: within 1e-9 px of the
    # polygon's crossings wherever these are not within _DELTA_C of a pixel.
    cx, cy = rects[:, 0, None], rects[:, 1, None]
    cos, sin = np.cos(rects[:, 2])[:, None], np.sin(rects[:, 2])[:, None]
    half_w, half_h = rects[:, 3, None] / 2, rects[:, 4, None] / 2
    dy = np.where(band, rows, cy) - cy
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # |dx cos - dy sin| <= w/2; cos is never exactly 0 for a float angle.
        a1 = (dy * sin - half_w) / cos
        b1 = (dy * sin + half_w) / cos
        # |dx sin + dy cos| <= h/2; sin is exactly 0 at theta = 0.
        zero_sin = sin == 0
        safe_sin = np.where(zero_sin, 1.0, sin)
        a2 = (-dy * cos - half_h) / safe_sin
        b2 = (-dy * cos + half_h) / safe_sin
    lo1, hi1 = np.minimum(a1, b1), np.maximum(a1, b1)
    lo2, hi2 = np.minimum(a2, b2), np.maximum(a2, b2)
    if zero_sin.any():
        inside_v = np.abs(dy * cos) <= half_h + _DELTA_C
        lo2 = np.where(zero_sin, np.where(inside_v, -np.inf, np.inf), lo2)
        hi2 = np.where(zero_sin, np.where(inside_v, np.inf, -np.inf), hi2)
    xl = cx + np.maximum(lo1, lo2)
    xr = cx + np.minimum(hi1, hi2)
    crossed = band & np.isfinite(xl) & np.isfinite(xr) & (xl <= xr + 2 * _DELTA_C)

    # Rows along a nearly horizontal edge: every pixel of the edge's span is tested.
    full = np.zeros(rows.shape, dtype=bool)
    ext_lo = np.full(rows.shape, np.inf)
    ext_hi = np.full(rows.shape, -np.inf)
    for i in range(4):
        j = (i + 1) % 4
        flat = np.flatnonzero(np.abs(corners[:, j, 1] - corners[:, i, 1]) < _DELTA_H)
        if len(flat) == 0:
            continue
        xi, xj = corners[flat, i, 0, None], corners[flat, j, 0, None]
        with np.errstate(invalid="ignore"):
            near = (np.abs(rows[flat] - corners[flat, i, 1, None]) < 2 * _DELTA_H) & band[flat]
        full[flat] |= near
        ext_lo[flat] = np.where(near, np.minimum(ext_lo[flat], np.minimum(xi, xj)), ext_lo[flat])
        ext_hi[flat] = np.where(near, np.maximum(ext_hi[flat], np.maximum(xi, xj)), ext_hi[flat])
    col_max = np.inf if shape is None else shape[1] - 1

    # Certain pixels: farther than _DELTA_C inside both crossings.
    plain = crossed & ~full
    lo = np.maximum(np.floor(np.where(plain, xl, 0.0) + _DELTA_C) + 1, 0.0)
    hi = np.minimum(np.ceil(np.where(plain, xr, 0.0) - _DELTA_C) - 1, col_max)
    hi = np.where(plain, hi, lo - 1)

    # Pixels left to skimage's test: one per crossing that lies within _DELTA_C
    # of an integer column, and whole rows along nearly horizontal edges.
    cand_p, cand_r, cand_c = [], [], []
    near_l = np.rint(np.where(plain, xl, 0.5))
    near_r = np.rint(np.where(plain, xr, 0.5))
    take_l = plain & (np.abs(near_l - xl) <= _DELTA_C) & (near_l >= 0) & (near_l <= col_max)
    take_r = plain & (np.abs(near_r - xr) <= _DELTA_C) & (near_r >= 0) & (near_r <= col_max)
    take_r &= ~(take_l & (near_r == near_l))
    for take, near in ((take_l, near_l), (take_r, near_r)):
        p, r = np.nonzero(take)
        cand_p.append(p)
        cand_r.append(r)
        cand_c.append(near[p, r].astype(np.int64))
    if full.any():
        p, r = np.nonzero(full)
        ok = crossed[p, r]
        left = np.minimum(np.where(ok, xl[p, r], np.inf), ext_lo[p, r])
        right = np.maximum(np.where(ok, xr[p, r], -np.inf), ext_hi[p, r])
        start = np.maximum(np.ceil(left - _DELTA_C), 0.0)
        stop = np.minimum(np.floor(right + _DELTA_C), col_max)
        n = np.maximum(stop - start + 1, 0).astype(np.int64)
        cand_p.append(np.repeat(p, n))
        cand_r.append(np.repeat(r, n))
        offsets = np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
        cand_c.append(np.repeat(start.astype(np.int64), n) + offsets)
    ex_p = np.concatenate(cand_p)
    ex_r = np.concatenate(cand_r)
    ex_c = np.concatenate(cand_c)
    if len(ex_p):
        keep = _skimage_inside(corners[ex_p], ex_c.astype(np.float64), rows[ex_p, ex_r])
        ex_p, ex_r, ex_c = ex_p[keep], ex_r[keep], ex_c[keep]
    return lo.astype(np.int64), hi.astype(np.int64), ex_p, ex_r, ex_c


def _row_range(corners: np.ndarray, shape: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    """First and last rows (P,) int64 that can hold pixels of quads (P, 4, 2)."""
    ys = corners[:, :, 1]
    first = np.maximum(np.ceil(ys.min(axis=1) - _DELTA_C), 0.0)
    last = np.floor(ys.max(axis=1) + _DELTA_C)
    if shape is not None:
        last = np.minimum(last, shape[0] - 1)
    return first.astype(np.int64), last.astype(np.int64)


def _check_rows(first: np.ndarray, last: np.ndarray) -> None:
    span = int((last - first + 1).max(initial=0))
    if span > _MAX_RASTER_ROWS:
        raise ValueError(
            f"raster IoU: a rectangle spans {span} pixel rows; pass shape=(H, W) to clip "
            "it to the image"
        )


@dataclass
class _Raster:
    """skimage's pixels of P rectangles: spans row by row, plus single pixels.

    Row ``first[p] + k`` holds columns ``lo[p, k]..hi[p, k]`` (none where
    ``hi < lo``) and the pixels ``(ex_row, ex_col)`` of ``ex_p == p``, which
    lie outside the spans.
    """

    first: np.ndarray
    last: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    ex_p: np.ndarray
    ex_row: np.ndarray
    ex_col: np.ndarray

    @property
    def area(self) -> np.ndarray:
        spans = np.maximum(self.hi - self.lo + 1, 0).sum(axis=1)
        return spans + np.bincount(self.ex_p, minlength=len(self.first))


def _raster(rects: np.ndarray, shape: tuple[int, int] | None) -> _Raster:
    """Rasterise P finite rectangles (P, 5) on their own rows."""
    corners = to_corners(rects)
    first, last = _row_range(corners, shape)
    _check_rows(first, last)
    n_rows = max(int((last - first + 1).max(initial=0)), 1)
    rows = (first[:, None] + np.arange(n_rows)[None, :]).astype(np.float64)
    rows[rows > last[:, None]] = np.nan
    lo, hi, ex_p, ex_r, ex_c = _rasterise(rects, corners, rows, shape)
    return _Raster(first, last, lo, hi, ex_p, first[ex_p] + ex_r, ex_c)


def _spans_at(
    raster: _Raster, which: np.ndarray, rows: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Spans lo, hi (shape of rows) of rectangles ``which`` (broadcast) at absolute rows."""
    which = np.broadcast_to(which, rows.shape)
    slot = rows - raster.first[which]
    inside = (slot >= 0) & (rows <= raster.last[which])
    slot = np.clip(slot, 0, raster.lo.shape[1] - 1)
    lo = raster.lo[which, slot]
    hi = np.where(inside, raster.hi[which, slot], lo - 1)
    return lo, hi


def _shared_pixels(ra: _Raster, rb: _Raster) -> np.ndarray:
    """Pixels (P,) int64 in both rasters of each pair: ``ra`` has P rows or one for all."""
    n = len(rb.first)
    ia = np.zeros(n, dtype=np.int64) if len(ra.first) == 1 else np.arange(n)
    first = np.maximum(ra.first[ia], rb.first)
    last = np.minimum(ra.last[ia], rb.last)
    n_rows = max(int((last - first + 1).max(initial=0)), 1)
    rows = first[:, None] + np.arange(n_rows)[None, :]
    shared = rows <= last[:, None]
    lo_a, hi_a = _spans_at(ra, ia[:, None], rows)
    lo_b, hi_b = _spans_at(rb, np.arange(n)[:, None], rows)
    both = np.maximum(np.minimum(hi_a, hi_b) - np.maximum(lo_a, lo_b) + 1, 0)
    count = np.where(shared, both, 0).sum(axis=1)

    # a's single pixels that b has, in its spans or among its single pixels ...
    if len(ra.first) == 1:
        pa = np.repeat(np.arange(n), len(ra.ex_p))
        row_a, col_a = np.tile(ra.ex_row, n), np.tile(ra.ex_col, n)
    else:
        pa, row_a, col_a = ra.ex_p, ra.ex_row, ra.ex_col
    lo, hi = _spans_at(rb, pa, row_a)
    in_b = (lo <= col_a) & (col_a <= hi)
    if len(pa) and len(rb.ex_p):
        n_row = int(max(row_a.max(), rb.ex_row.max())) + 1
        n_col = int(max(col_a.max(), rb.ex_col.max())) + 1
        key_a = (pa * n_row + row_a) * n_col + col_a
        key_b = (rb.ex_p * n_row + rb.ex_row) * n_col + rb.ex_col
        in_b |= np.isin(key_a, key_b)
    count += np.bincount(pa[in_b], minlength=n)
    # ... and b's single pixels in a's spans (a's single pixels lie outside them).
    lo, hi = _spans_at(ra, ia[rb.ex_p], rb.ex_row)
    in_a = (lo <= rb.ex_col) & (rb.ex_col <= hi)
    count += np.bincount(rb.ex_p[in_a], minlength=n)
    return count


def _chunks(first: np.ndarray, last: np.ndarray, extra: int = 0):
    """Index chunks of similar row spans whose (count x (span + extra)) tables stay small.

    Sorting by span and cutting every _CHUNK_RECTS keeps the padding of the
    (rectangle x row) tables low.
    """
    spans = np.maximum(last - first + 1, 1) + extra
    order = np.argsort(spans, kind="stable")
    start = 0
    while start < len(order):
        stop = start + 1
        # Spans ascend along order: the chunk's longest is its last.
        while (
            stop < len(order)
            and stop - start < _CHUNK_RECTS
            and (stop - start + 1) * int(spans[order[stop]]) <= _CHUNK_ROW_CELLS
        ):
            stop += 1
        yield order[start:stop]
        start = stop


def _rects_row_range(rects: np.ndarray, shape: tuple[int, int] | None):
    return _row_range(to_corners(rects), shape)


def raster_area(rects: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Pixels each rectangle covers under ``skimage.draw.polygon(y, x, shape)``.

    Args:
        rects: (N, 5) rectangles.
        shape: ``(H, W)`` of the image to clip to; None keeps every pixel with
            row, column >= 0 (GG-CNN's ``polygon_coords()``).

    Returns:
        (N,) int64 pixel counts (0 for non-finite rectangles).
    """
    rects = _as_rects(rects, "rects")
    out = np.zeros(len(rects), dtype=np.int64)
    idx = np.flatnonzero(_status(rects)[0])
    if len(idx) == 0:
        return out
    first, last = _rects_row_range(rects[idx], shape)
    _check_rows(first, last)
    for sel in _chunks(first, last):
        out[idx[sel]] = _raster(rects[idx[sel]], shape).area
    return out


def _bbox_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(P,) whether the corner bounding boxes of a[p] and b[p] meet (1 px margin)."""
    ca, cb = to_corners(a), to_corners(b)
    return (cb.min(axis=1) <= ca.max(axis=1) + 1).all(axis=1) & (
        cb.max(axis=1) >= ca.min(axis=1) - 1
    ).all(axis=1)


def _iou_counts(inter: np.ndarray, area_a: np.ndarray, area_b: np.ndarray) -> np.ndarray:
    union = area_a + area_b - inter
    ok = (inter > 0) & (union > 0)
    return np.where(ok, inter / np.where(ok, union, 1), 0.0)


def raster_iou(a: np.ndarray, b: np.ndarray, shape: tuple[int, int] | None = None) -> np.ndarray:
    """GG-CNN's pixel-counting IoU of one rectangle against many.

    Both polygons are rasterised as ``skimage.draw.polygon`` does (pixel
    centres in the closed polygon, rows and columns >= 0, clipped to
    ``shape`` when given) and ``#(both) / #(either)`` is returned, 0 when
    either has no pixel, as in GG-CNN's ``GraspRectangle.iou`` minus its
    angle gate (see the module docstring).

    Args:
        a: (5,) rectangle.
        b: (N, 5) rectangles.
        shape: ``(H, W)`` to clip to; None as in GG-CNN (no upper bound).

    Returns:
        (N,) float64 IoU in [0, 1]; NaN for non-finite input.
    """
    a = _as_rect(a, "a")
    b = _as_rects(b, "b")
    out = np.zeros(len(b))
    if not np.isfinite(a).all():
        out[:] = np.nan
        return out
    finite_b = _status(b)[0]
    out[~finite_b] = np.nan
    idx = np.flatnonzero(finite_b)
    idx = idx[_bbox_overlap(np.broadcast_to(a, (len(idx), 5)), b[idx])]
    if len(idx) == 0:
        return out
    ra = _raster(a[None], shape)
    area_a = ra.area[0]
    first, last = _rects_row_range(b[idx], shape)
    _check_rows(first, last)
    for sel in _chunks(first, last, extra=len(ra.ex_p)):
        rb = _raster(b[idx[sel]], shape)
        out[idx[sel]] = _iou_counts(_shared_pixels(ra, rb), area_a, rb.area)
    return out


def paired_raster_iou(
    a: np.ndarray, b: np.ndarray, shape: tuple[int, int] | None = None
) -> np.ndarray:
    """GG-CNN's pixel-counting IoU of rectangle pairs ``a[i]``, ``b[i]`` (see :func:`raster_iou`).

    Args:
        a: (N, 5) rectangles (or (5,), broadcast against b).
        b: (N, 5) rectangles (or (5,)).
        shape: ``(H, W)`` to clip to; None as in GG-CNN.

    Returns:
        (N,) float64 IoU in [0, 1]; NaN for non-finite input.
    """
    a, b = np.broadcast_arrays(_as_rects(a, "a"), _as_rects(b, "b"))
    out = np.zeros(len(a))
    both = _status(a)[0] & _status(b)[0]
    out[~both] = np.nan
    idx = np.flatnonzero(both)
    idx = idx[_bbox_overlap(a[idx], b[idx])]
    if len(idx) == 0:
        return out
    fa, la = _rects_row_range(a[idx], shape)
    fb, lb = _rects_row_range(b[idx], shape)
    _check_rows(fa, la)
    _check_rows(fb, lb)
    spans = np.maximum(la - fa, lb - fb)
    for sel in _chunks(np.zeros_like(spans), spans):
        ra = _raster(a[idx[sel]], shape)
        rb = _raster(b[idx[sel]], shape)
        out[idx[sel]] = _iou_counts(_shared_pixels(ra, rb), ra.area, rb.area)
    return out


# --------------------------------------------------------------------------------------
# angles and matching


def angle_difference(a: np.ndarray | float, b: np.ndarray | float) -> np.ndarray:
    """Angle between two grasp orientations, modulo pi (a grasp turned by pi is the same).

    Args:
        a, b: angles in radians, any broadcastable shapes.

    Returns:
        float64 array in [0, pi/2] (89 vs -89 degrees -> 2 degrees, 0 vs 180 -> 0).
    """
    diff = np.mod(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)), math.pi)
    return np.minimum(diff, math.pi - diff)


def grasp_matches(
    pred: np.ndarray,
    gt: np.ndarray,
    iou_threshold: float = 0.25,
    angle_threshold: float = math.radians(30),
    mode: str = "exact",
    shape: tuple[int, int] | None = None,
) -> np.ndarray:
    """Which ground-truth grasps a predicted grasp matches (A_semGR's rule).

    A match is ``IoU > iou_threshold`` and ``angle_difference < angle_threshold``
    (both strict, with a :data:`DECISION_EPS` margin against rounding).

    Args:
        pred: (5,) predicted rectangle.
        gt: (N, 5) ground-truth rectangles.
        iou_threshold: IoU to exceed.
        angle_threshold: angle difference in radians to stay below.
        mode: ``"exact"`` (polygon IoU, the default) or ``"raster"`` (GG-CNN's
            pixel counting, :func:`raster_iou`).
        shape: ``(H, W)`` for the raster mode (None: GG-CNN's unclipped canvas).

    Returns:
        (N,) bool.
    """
    pred = _as_rect(pred, "pred")
    gt = _as_rects(gt, "gt")
    if mode not in ("exact", "raster"):
        raise ValueError(f"grasp_matches: mode must be 'exact' or 'raster', got {mode!r}")
    with np.errstate(invalid="ignore"):
        close = angle_difference(pred[2], gt[:, 2]) < angle_threshold - DECISION_EPS
    out = np.zeros(len(gt), dtype=bool)
    idx = np.flatnonzero(close)
    if len(idx) == 0:
        return out
    if mode == "exact":
        iou = rect_iou(pred, gt[idx])
    else:
        iou = raster_iou(pred, gt[idx], shape)
    with np.errstate(invalid="ignore"):
        out[idx] = iou > iou_threshold + DECISION_EPS
    return out


def any_match(
    pred: np.ndarray,
    gt: np.ndarray,
    iou_threshold: float = 0.25,
    angle_threshold: float = math.radians(30),
    mode: str = "exact",
    shape: tuple[int, int] | None = None,
) -> bool:
    """Whether a predicted grasp matches at least one ground-truth grasp (A_semGR)."""
    return bool(grasp_matches(pred, gt, iou_threshold, angle_threshold, mode, shape).any())


# --------------------------------------------------------------------------------------
# containment


def points_in_rects(points: np.ndarray, rects: np.ndarray) -> np.ndarray:
    """Which rectangles contain which points, boundary included.

    Args:
        points: (P, 2) pixel points ``(x, y)`` (or (2,)).
        rects: (N, 5) rectangles.

    Returns:
        (P, N) bool; False for non-finite points or rectangles.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    rects = _as_rects(rects, "rects")
    x, y, theta, w, h = rects.T
    dx = pts[:, None, 0] - x[None, :]
    dy = pts[:, None, 1] - y[None, :]
    along_u = dx * np.cos(theta)[None, :] - dy * np.sin(theta)[None, :]
    along_v = dx * np.sin(theta)[None, :] + dy * np.cos(theta)[None, :]
    tol = DECISION_EPS * (1.0 + np.abs(x) + np.abs(y) + np.abs(w) + np.abs(h))[None, :]
    with np.errstate(invalid="ignore"):
        return (np.abs(along_u) <= w[None, :] / 2 + tol) & (np.abs(along_v) <= h[None, :] / 2 + tol)


def point_in_any(point: np.ndarray, rects: np.ndarray) -> bool:
    """Whether a point ``(x, y)`` lies in at least one rectangle (A_sem), boundary included."""
    pt = np.asarray(point, dtype=np.float64)
    if pt.size != 2:
        raise ValueError(f"point_in_any: expected one point (x, y), got shape {pt.shape}")
    return bool(points_in_rects(pt.reshape(1, 2), rects).any())


# --------------------------------------------------------------------------------------
# camera frame


@dataclass(frozen=True)
class CameraGrasps:
    """Planar grasps in the camera frame (OpenCV: X right, Y down, Z along the optical axis).

    A top-down planar grasp approaches along the optical axis, so
    ``approach`` is (0, 0, 1) for every grasp; the jaws close along
    ``closing``, the opening direction ``u = (cos theta, -sin theta)`` of the
    image carried onto the plane ``Z = depth`` (perpendicular to the axis).

    Attributes:
        position: (N, 3) grasp centre in metres; NaN where ``valid`` is False.
        width: (N,) opening in metres; NaN where ``valid`` is False.
        depth: (N,) Z in metres used for the grasp (median of the valid depth
            around the centre); NaN where no valid depth was found.
        closing: (N, 3) unit jaw-closing direction.
        approach: (N, 3) unit approach direction, (0, 0, 1).
        valid: (N,) bool, whether a depth was found.
    """

    position: np.ndarray
    width: np.ndarray
    depth: np.ndarray
    closing: np.ndarray
    approach: np.ndarray
    valid: np.ndarray

    @property
    def rotation(self) -> np.ndarray:
        """(N, 3, 3) gripper frames: columns closing, approach x closing, approach."""
        binormal = np.cross(self.approach, self.closing)
        return np.stack([self.closing, binormal, self.approach], axis=2)

    def __len__(self) -> int:
        return len(self.width)


def _check_intrinsics(K: np.ndarray) -> np.ndarray:
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3) or not np.isfinite(K).all():
        raise ValueError(f"intrinsics: expected a finite (3, 3) pinhole matrix, got {K.shape}")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], [0.0, 0.0, 1.0]):
        raise ValueError(
            "intrinsics: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0, "
            f"got {K.tolist()}"
        )
    return K


def sample_depth(depth: np.ndarray, points: np.ndarray, window: int = 2) -> np.ndarray:
    """Median of the valid depth in a window around each pixel point.

    Args:
        depth: (H, W) metres; NaN, inf and values <= 0 are invalid.
        points: (N, 2) pixel points ``(x, y)``; each is rounded to its pixel.
        window: half-size of the square window (2 -> 5 x 5), clipped to the image.

    Returns:
        (N,) metres, NaN where the window holds no valid depth (or the point
        is not finite).
    """
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an (H, W) image, got shape {depth.shape}")
    if window < 0:
        raise ValueError(f"window must be >= 0, got {window}")
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    height, width = depth.shape
    finite = np.isfinite(pts).all(axis=1)
    col = np.rint(np.where(finite, pts[:, 0], -1e9)).astype(np.int64)
    row = np.rint(np.where(finite, pts[:, 1], -1e9)).astype(np.int64)
    offsets = np.arange(-window, window + 1)
    rr = (row[:, None, None] + offsets[None, :, None]).repeat(len(offsets), axis=2)
    cc = (col[:, None, None] + offsets[None, None, :]).repeat(len(offsets), axis=1)
    rr, cc = rr.reshape(len(pts), -1), cc.reshape(len(pts), -1)
    inside = (rr >= 0) & (rr < height) & (cc >= 0) & (cc < width)
    values = np.full(rr.shape, np.nan)
    values[inside] = depth[rr[inside], cc[inside]]
    values[~(np.isfinite(values) & (values > 0))] = np.nan
    out = np.full(len(pts), np.nan)
    has = ~np.isnan(values).all(axis=1)
    if has.any():
        out[has] = np.nanmedian(values[has], axis=1)
    return out


def reproject(
    rects: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    window: int = 2,
    strict: bool = False,
) -> CameraGrasps:
    """Pixel grasps -> camera-frame grasps (pinhole model, top-down approach).

    The centre's depth Z is the median of the valid depth (finite, > 0) in a
    ``(2 window + 1)`` square around the centre pixel: depth images have NaN
    holes, often right on thin objects' edges. Then, with ``K^-1`` (which
    reduces to the usual formulas without skew):

    - position = ``Z K^-1 (x, y, 1)``: ``X = Z (x - cx) / fx``, ``Y = Z (y - cy) / fy``;
    - width = ``Z |K^-1 (w cos theta, -w sin theta, 0)|``
      = ``Z sqrt((w cos theta / fx)^2 + (w sin theta / fy)^2)`` metres, the
      opening measured on the plane ``Z`` parallel to the image;
    - closing = the unit vector along ``K^-1 (cos theta, -sin theta, 0)``;
    - approach = (0, 0, 1), the optical axis.

    Args:
        rects: (5,) or (N, 5) rectangles (a single rectangle gives N = 1).
        depth: (H, W) depth in metres, NaN where invalid.
        K: (3, 3) intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
        window: half-size of the depth window (0: the centre pixel alone).
        strict: raise ``ValueError`` instead of returning NaN when a grasp has
            no valid depth around its centre.

    Returns:
        :class:`CameraGrasps` with N grasps.
    """
    rects = _as_rects(rects, "rects")
    K = _check_intrinsics(K)
    z = sample_depth(depth, rects[:, :2], window)
    valid = np.isfinite(z)
    if strict and not valid.all():
        bad = np.flatnonzero(~valid)
        raise ValueError(
            f"reproject: no valid depth within {window} px of the centre of grasp(s) "
            f"{bad[:10].tolist()} (e.g. at pixel {rects[bad[0], :2].tolist()}); "
            "increase window or drop these grasps"
        )
    k_inv = np.linalg.inv(K)
    homog = np.stack([rects[:, 0], rects[:, 1], np.ones(len(rects))], axis=1)
    position = z[:, None] * (homog @ k_inv.T)
    theta, w = rects[:, 2], rects[:, 3]
    direction = np.stack([np.cos(theta), -np.sin(theta), np.zeros(len(rects))], axis=1) @ k_inv.T
    norm = np.linalg.norm(direction, axis=1)
    width = z * w * norm
    closing = direction / norm[:, None]
    approach = np.tile([0.0, 0.0, 1.0], (len(rects), 1))
    return CameraGrasps(position, width, z, closing, approach, valid)


def pixels_to_mm(
    width_px: np.ndarray | float, depth_m: np.ndarray | float, fx: float
) -> np.ndarray:
    """Opening in pixels -> millimetres at depth ``depth_m`` (``w Z / fx``; NaN if Z <= 0)."""
    z = np.asarray(depth_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        z = np.where(z > 0, z, np.nan)
    return np.asarray(width_px, dtype=np.float64) * z * 1000.0 / float(fx)


def mm_to_pixels(
    width_mm: np.ndarray | float, depth_m: np.ndarray | float, fx: float
) -> np.ndarray:
    """Opening in millimetres -> pixels at depth ``depth_m`` (``w fx / Z``; NaN if Z <= 0)."""
    z = np.asarray(depth_m, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        z = np.where(z > 0, z, np.nan)
    return np.asarray(width_mm, dtype=np.float64) / 1000.0 * float(fx) / z
