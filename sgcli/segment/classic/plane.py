"""The support plane of an RGB-D frame: the RANSAC fit, heights above it and its mask.

Valid depth pixels are back-projected with the intrinsics; a seeded RANSAC on
a random subsample (``default_rng(seed)``) finds the plane with the most
inliers, refined by least squares (SVD) on its inliers
(:func:`sgcli.geometry.camera.fit_plane`, shared with the robot pipeline). In
a tabletop frame that is the table: the floor beyond it is farther and covers
less of the image, objects are small. Without intrinsics the plane is fitted
in ``(z (u - cx) / f, z (v - cy) / f, z)`` with a nominal focal length ``f``
(:func:`nominal_intrinsics`): that space is a linear map of the true camera
frame, so planes stay planes and the fit finds the same table; heights are
then the depth differences along the ray, which do not depend on the guessed
``f`` (:func:`plane_heights`).

The plane proposal is the table's pixels once the objects are known: the
plane inliers not on an object, cleaned, with small invalid gaps between them
closed (:func:`plane_mask`).
"""

from __future__ import annotations

import cv2
import numpy as np

from sgcli.geometry.camera import fit_plane
from sgcli.segment.classic.config import ClassicConfig
from sgcli.segment.classic.regions import kernel, odd


def nominal_intrinsics(height: int, width: int) -> np.ndarray:
    """A pinhole of focal length = the long side, centred: stands in for unknown intrinsics."""
    f = float(max(height, width))
    return np.array([[f, 0.0, (width - 1) / 2.0], [0.0, f, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def plane_heights(
    c: ClassicConfig, depth: np.ndarray, valid: np.ndarray, intrinsics: np.ndarray | None
) -> tuple[np.ndarray, float]:
    """Fit the support plane to the valid depth and measure every pixel's height above it.

    Returns:
        ((H, W) float32 height above the plane in metres, NaN where depth is
        invalid; the plane's inlier fraction of the sampled points).
    """
    h, w = depth.shape
    known = intrinsics is not None
    k = np.asarray(intrinsics, np.float64) if known else nominal_intrinsics(h, w)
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


def plane_mask(
    table: np.ndarray, valid: np.ndarray, objects: np.ndarray, scale: float
) -> np.ndarray:
    """The table's pixels: plane inliers, cleaned, with small invalid gaps between them."""
    side = odd(3 * scale)
    plane = cv2.morphologyEx(table.astype(np.uint8), cv2.MORPH_OPEN, kernel(side))
    closed = cv2.morphologyEx(plane, cv2.MORPH_CLOSE, kernel(odd(7 * scale))).astype(bool)
    plane = plane.astype(bool) | (closed & ~valid & ~objects)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(plane.astype(np.uint8), 8)
    if n <= 1:
        return table.copy()
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.zeros(n, bool)
    keep[1:] = areas >= 0.02 * areas.max()
    return keep[labels]
