"""GG-CNN's raster IoU: :func:`raster_iou`, :func:`paired_raster_iou`, :func:`raster_area`.

GG-CNN's pixel-counting IoU (``GraspRectangle.iou`` in dougsm/ggcnn),
reproduced without its canvas, with scikit-image's ``skimage.draw.polygon``
rule for the pixels.

GG-CNN keeps grasp corners as ``(row, col)`` points and its angle
``atan2(-d_row, d_col)`` of the p0 -> p1 edge, wrapped to
[-pi/2, pi/2): the same counter-clockwise-on-screen angle as ours, and its
``Grasp.as_gr`` builds the same four corners as ``to_corners`` (its
``length`` is our ``w``, its ``width`` our ``h``), so ``(row, col) = (y, x)``
is the whole mapping. ``GraspRectangle.iou`` rasterises both polygons with
``skimage.draw.polygon`` (no ``shape``), adds them on a canvas and returns
``#(both) / #(either)``, or 0 when either polygon has no pixel. It returns 0
before rasterising when the angle difference is above 30 degrees (GG-CNN:
``<= 30`` passes; here the angle test is METHOD.md's strict ``< 30``, applied
in :func:`sgcli.geometry.matching.grasp_matches`, not inside :func:`raster_iou`).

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

Degenerate input. The raster IoU draws what GG-CNN would draw: a zero-size
rectangle on a pixel centre is one pixel, a negative size is drawn as its
absolute value; a non-finite rectangle has IoU NaN and area 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.geometry._input import _as_rect, _as_rects, _status
from sgcli.structures.rectangles import to_corners

#: Elements of a (rectangles x rows) raster table processed at once.
_CHUNK_ROW_CELLS = 1 << 21

#: Rectangles rasterised at once (similar spans: little padding).
_CHUNK_RECTS = 256

#: A raster table longer than this many rows is refused without ``shape``.
_MAX_RASTER_ROWS = 100_000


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
