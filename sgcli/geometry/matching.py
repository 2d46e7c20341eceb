"""Grasp matching: A_semGR's and A_sem's rules (METHOD.md section 3).

- :func:`angle_difference`, :func:`grasp_matches`, :func:`any_match`:
  A_semGR: IoU > 0.25 (exact, :mod:`sgcli.geometry.exact_iou`, or GG-CNN's
  raster, :mod:`sgcli.geometry.raster`) and angle difference < 30 degrees
  modulo 180 degrees.

The raster modes (:data:`IOU_MODES`): ``"raster"`` is GG-CNN's
``GraspRectangle.iou``, which rasterises both polygons without a ``shape``:
pixels beyond the frame's far edges count (only negative rows and columns
are dropped, by ``skimage.draw.polygon`` itself), so the ``shape`` a caller
passes is not used. ``"raster-clip"`` clips both polygons to ``shape`` (the
frame), which changes the decision on some pairs crossing the frame border.
- :func:`points_in_rects`, :func:`point_in_any`: A_sem (the predicted centre
  inside a ground-truth rectangle, boundary included).

Annotated quadrilaterals. Where the ground truth comes as quads that are not
exact rectangles (OCID-grasp), ``polygons`` (N, 4, 2) gives them and the exact
IoU is taken against each quad itself, as grasp_det_seg_cnn (the OCID
reference) does with shapely; the angle test stays on the refit rectangle's
angle (``gt[:, 2]``), as the reference's ``prepare_frcnn_format`` angle.
A self-intersecting quad (whose shapely polygon is invalid, and which the
reference's ``try/except`` skips) falls back to its refit rectangle. The raster
mode (GG-CNN's rule, for comparisons) and A_sem's containment test keep the
rectangles.

Decisions are strict comparisons with a margin of :data:`DECISION_EPS`
against rounding: an IoU of exactly 0.25 or an angle difference of exactly
30 degrees, computed as 0.25 plus or 30 degrees minus a last-bit error, is
not a match. A non-finite rectangle has a NaN IoU, which never matches
(``NaN > 0.25`` is false), and contains no point.
"""

from __future__ import annotations

import math

import numpy as np

from sgcli.geometry._input import _as_rect, _as_rects
from sgcli.geometry.exact_iou import quads_simple, rect_iou, rect_polygon_iou
from sgcli.geometry.raster import raster_iou

#: Margin of the strict decisions (IoU > threshold, angle < threshold) and of
#: the boundary-inclusive containment tests, against floating-point rounding.
DECISION_EPS = 1e-9

#: The IoU modes of :func:`grasp_matches` (``evaluate --iou-mode``).
IOU_MODES = ("exact", "raster", "raster-clip")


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
    polygons: np.ndarray | None = None,
) -> np.ndarray:
    """Which ground-truth grasps a predicted grasp matches (A_semGR's rule).

    A match is ``IoU > iou_threshold`` and ``angle_difference < angle_threshold``
    (both strict, with a :data:`DECISION_EPS` margin against rounding).

    Args:
        pred: (5,) predicted rectangle.
        gt: (N, 5) ground-truth rectangles.
        iou_threshold: IoU to exceed.
        angle_threshold: angle difference in radians to stay below.
        mode: ``"exact"`` (polygon IoU, the default), ``"raster"`` (GG-CNN's
            pixel counting, :func:`raster_iou`, unclipped as GG-CNN's) or
            ``"raster-clip"`` (the same, clipped to ``shape``).
        shape: ``(H, W)`` of the frame: used by ``"raster-clip"`` only.
        polygons: (N, 4, 2) annotated quads of ``gt`` (None: the rectangles
            are the annotation); the exact mode's IoU is taken against them.

    Returns:
        (N,) bool.
    """
    pred = _as_rect(pred, "pred")
    gt = _as_rects(gt, "gt")
    if mode not in IOU_MODES:
        raise ValueError(f"grasp_matches: mode must be one of {IOU_MODES}, got {mode!r}")
    with np.errstate(invalid="ignore"):
        close = angle_difference(pred[2], gt[:, 2]) < angle_threshold - DECISION_EPS
    out = np.zeros(len(gt), dtype=bool)
    idx = np.flatnonzero(close)
    if len(idx) == 0:
        return out
    if polygons is not None:
        polygons = np.asarray(polygons, dtype=np.float64).reshape(-1, 4, 2)
        if len(polygons) != len(gt):
            raise ValueError(f"grasp_matches: {len(gt)} rectangles but {len(polygons)} polygons")
    if mode == "exact":
        iou = rect_iou(pred, gt[idx])
        if polygons is not None:
            quads = polygons[idx]
            simple = quads_simple(quads)
            iou[simple] = rect_polygon_iou(pred, quads[simple])
    else:
        iou = raster_iou(pred, gt[idx], shape if mode == "raster-clip" else None)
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
    polygons: np.ndarray | None = None,
) -> bool:
    """Whether a predicted grasp matches at least one ground-truth grasp (A_semGR).

    ``polygons``: the annotated quads of ``gt``, if any (see :func:`grasp_matches`).
    """
    return bool(
        grasp_matches(pred, gt, iou_threshold, angle_threshold, mode, shape, polygons).any()
    )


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
