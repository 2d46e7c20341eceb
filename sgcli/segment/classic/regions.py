"""Mask and colour helpers shared by the RGB-D and the colour-only paths.

Small vectorised OpenCV/numpy operations on (H, W) bool masks (convex hull,
solidity, largest blob, hole filling, nearest-pixel lookup, crops), the
weighted-Lab colour space every colour distance is measured in and its
gradient, and the scale of pixel-sized settings with the image size.
"""

from __future__ import annotations

import cv2
import numpy as np

from sgcli.segment.classic.config import REFERENCE_SIDE


def pixel_scale(height: int, width: int) -> float:
    """How much larger than the reference size an image is: pixel sizes are multiplied by it."""
    return max(height, width) / REFERENCE_SIDE


def odd(n: float) -> int:
    """``n`` rounded to an odd integer >= 1 (a kernel side)."""
    k = max(1, int(round(n)))
    return k if k % 2 else k + 1


def kernel(side: int) -> np.ndarray:
    """A ``side`` x ``side`` square structuring element."""
    return cv2.getStructuringElement(cv2.MORPH_RECT, (side, side))


def touching_pairs(boxes: list[tuple[int, int, int, int]]):
    """(i, j), i < j, of the ``cv2.boundingRect`` boxes (x, y, w, h) that touch or overlap: the
    candidate pairs of a merge, before any per-pixel test."""
    for i, (xi, yi, wi, hi) in enumerate(boxes):
        for j in range(i + 1, len(boxes)):
            xj, yj, wj, hj = boxes[j]
            if not (xi > xj + wj or xj > xi + wi or yi > yj + hj or yj > yi + hi):
                yield i, j


def to_lab(rgb: np.ndarray, lightness_weight: float) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W, 3) float32 Lab (L in 0..100) with L weighted."""
    lab = cv2.cvtColor(rgb.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB)
    lab[..., 0] *= lightness_weight
    return lab


def convex_hull(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool: the filled convex hull of a mask (empty for an empty mask)."""
    contours, _ = cv2.findContours(
        mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    hull = np.zeros(mask.shape, np.uint8)
    if contours:
        cv2.fillConvexPoly(hull, cv2.convexHull(np.concatenate(contours)), 1)
    return hull.astype(bool) | mask


def solidity(mask: np.ndarray) -> float:
    """Area over convex-hull area of a (H, W) bool mask (1 for convex shapes)."""
    contours, _ = cv2.findContours(
        mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    if not contours:
        return 0.0
    hull = cv2.convexHull(np.concatenate(contours))
    hull_area = cv2.contourArea(hull) + 0.5 * cv2.arcLength(hull, True) + 1.0
    return float(min(1.0, mask.sum() / hull_area))


def thickness(mask: np.ndarray) -> float:
    """Radius (px) of the largest disc inside a (H, W) bool mask."""
    padded = np.pad(mask.astype(np.uint8), 1)
    return float(cv2.distanceTransform(padded, cv2.DIST_L2, 5).max())


def largest_blob(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a (H, W) bool mask."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    if n <= 2:
        return mask.copy()
    return labels == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))


def fill_holes(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool mask with every enclosed hole filled."""
    contours, _ = cv2.findContours(
        mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
    )
    out = np.zeros(mask.shape, np.uint8)
    cv2.drawContours(out, contours, -1, 1, thickness=cv2.FILLED)
    return out.astype(bool) | mask


def inner_point(mask: np.ndarray) -> tuple[int, int]:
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


def cover(region: np.ndarray, parts: list[np.ndarray]) -> list[np.ndarray]:
    """Parts of a region grown so that they cover it: each left-out pixel joins the nearest part."""
    owner = np.zeros(region.shape, np.int32)
    for i, part in enumerate(parts, 1):
        owner[part] = i
    left = region & (owner == 0)
    if left.any():
        near, _ = nearest_index(owner > 0)
        owner[left] = owner.ravel()[near[left]]
    return [owner == i for i in range(1, len(parts) + 1)]


def nearest_index(source: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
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


def crop_box(mask: np.ndarray, pad: int) -> tuple[slice, slice]:
    """Row and column slices of a non-empty mask's bounding box grown by ``pad`` px (clipped)."""
    ys, xs = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    h, w = mask.shape
    return (
        slice(max(0, ys[0] - pad), min(h, ys[-1] + pad + 1)),
        slice(max(0, xs[0] - pad), min(w, xs[-1] + pad + 1)),
    )


def colour_gradient(lab: np.ndarray) -> np.ndarray:
    """(H, W) float32 magnitude of the weighted-Lab gradient (Sobel, 3x3)."""
    gx = cv2.Sobel(lab, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(lab, cv2.CV_32F, 0, 1, ksize=3)
    return np.sqrt((gx * gx + gy * gy).sum(axis=-1)) / 8.0
