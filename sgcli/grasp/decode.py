"""Decoding a grasp from the heads' maps (METHOD.md section 2).

Q_f is the quality head's softmax foreground. The pixels at or above 95 % of
its maximum are split into 8-connected regions; the region with the most
pixels wins (ties: a seeded random choice); its pixel nearest the region's
centroid is the grasp centre; the angle and width are the bin centres of the
angle and width heads' classes there (the width head's background class is
never chosen); the jaw is half the opening (h = w / 2).

For a robot whose gripper cannot open as wide as that grasp,
:func:`decode_grasps` ranks alternatives: the decoded grasp first, then the
grid's pixels by decreasing Q_f, each farther than ``spacing`` grid pixels
from every grasp already listed (greedy non-maximum suppression), with the
angle and width heads' classes there. :func:`mask_axis_grasps` ranks the
closing directions of the mask-axis rule the same way (minor axis first).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sgcli.geometry.camera import mm_to_pixels
from sgcli.grasp.bins import Bins
from sgcli.grasp.targets import WorkGrid, centre_depth
from sgcli.structures.rectangles import wrap_angle

PEAK_FRACTION = 0.95
#: the mask-axis rule's clearance: the opening is the mask's extent plus this fraction
MASK_MARGIN = 0.15


@dataclass
class DecodedGrasp:
    """A grasp in frame pixels: ``rect`` (5,) ``[x, y, theta, w, h]`` and its quality Q_f."""

    rect: np.ndarray
    quality: float


def softmax(logits: np.ndarray, axis: int = 0) -> np.ndarray:
    z = logits - logits.max(axis=axis, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=axis, keepdims=True)


def decode_grasp(
    quality_logits: np.ndarray,
    angle_logits: np.ndarray,
    width_logits: np.ndarray,
    grid: WorkGrid,
    bins: Bins,
    depth: np.ndarray | None,
    fx: float | None,
    rng: np.random.Generator,
) -> DecodedGrasp:
    """The grasp of one frame from the heads' logits (each (C, Hp, Wp) on the padded grid)."""
    gh, gw = grid.grid_height, grid.grid_width
    q = softmax(quality_logits[:, :gh, :gw].astype(np.float64))[1]
    peak = q >= PEAK_FRACTION * q.max()
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(peak.astype(np.uint8), connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    best = np.flatnonzero(areas == areas.max()) + 1
    region = int(best[0] if len(best) == 1 else rng.choice(best))
    ys, xs = np.nonzero(labels == region)
    cx, cy = centroids[region]
    nearest = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))
    gx, gy = int(xs[nearest]), int(ys[nearest])
    return grasp_at(gx, gy, q, angle_logits, width_logits, grid, bins, depth, fx)


def grasp_at(
    gx: int, gy: int, q: np.ndarray, angle_logits: np.ndarray, width_logits: np.ndarray,
    grid: WorkGrid, bins: Bins, depth: np.ndarray | None, fx: float | None,
) -> DecodedGrasp:
    """The grasp the heads give at one grid pixel (angle and width classes there; ``q`` the
    quality head's Q_f on the grid)."""
    theta = float(bins.angle_centre(int(np.argmax(angle_logits[:, gy, gx]))))
    width = float(bins.width_centre(int(np.argmax(width_logits[1:, gy, gx])) + 1))
    x, y = gx / grid.scale, gy / grid.scale
    if bins.width_unit == "mm":
        z = centre_depth(depth, x, y) if depth is not None else float("nan")
        if not np.isfinite(z) and depth is not None and np.isfinite(depth).any():
            z = float(np.nanmedian(depth))
        width_px = float(mm_to_pixels(width, z, fx))
    else:
        width_px = width
    return DecodedGrasp(np.array([x, y, theta, width_px, width_px / 2], np.float64), float(q[gy, gx]))


def decode_grasps(
    quality_logits: np.ndarray,
    angle_logits: np.ndarray,
    width_logits: np.ndarray,
    grid: WorkGrid,
    bins: Bins,
    depth: np.ndarray | None,
    fx: float | None,
    rng: np.random.Generator,
    k: int = 16,
    spacing: float = 4.0,
) -> list[DecodedGrasp]:
    """Up to ``k`` ranked grasps: :func:`decode_grasp`'s first, then by Q_f with suppression.

    The alternatives are the grid pixels in decreasing Q_f (ties: row-major
    order), each kept when farther than ``spacing`` grid pixels from every
    grasp already listed. Deterministic for a given ``rng`` state (only the
    first grasp's tie-break draws from it).
    """
    first = decode_grasp(quality_logits, angle_logits, width_logits, grid, bins, depth, fx, rng)
    gh, gw = grid.grid_height, grid.grid_width
    q = softmax(quality_logits[:, :gh, :gw].astype(np.float64))[1]
    taken = [(first.rect[0] * grid.scale, first.rect[1] * grid.scale)]
    ranked = [first]
    order = np.argsort(-q.ravel(), kind="stable")
    for flat in order:
        if len(ranked) >= k:
            break
        gy, gx = divmod(int(flat), gw)
        if all((gx - tx) ** 2 + (gy - ty) ** 2 > spacing**2 for tx, ty in taken):
            taken.append((gx, gy))
            ranked.append(grasp_at(gx, gy, q, angle_logits, width_logits, grid, bins, depth, fx))
    return ranked


def peak_baseline(heatmap: np.ndarray, height: int, width: int, theta: float, width_px: float) -> np.ndarray:
    """A fixed baseline grasp: at the heatmap's peak, with a given angle and opening.

    Args:
        heatmap: (h, w) heatmap of the chosen candidate (any resolution of the frame's aspect).
        height, width: the frame's size.
        theta, width_px: the angle (radians) and opening (pixels) to use, e.g. the
            median of the training grasps.

    Returns:
        (5,) rectangle in frame pixels (the peak pixel nearest the centroid of the peak values).
    """
    h, w = heatmap.shape
    ys, xs = np.nonzero(heatmap == heatmap.max())
    cy, cx = ys.mean(), xs.mean()
    i = int(np.argmin((ys - cy) ** 2 + (xs - cx) ** 2))
    x, y = (xs[i] + 0.5) * width / w - 0.5, (ys[i] + 0.5) * height / h - 0.5
    return np.array([x, y, theta, width_px, width_px / 2], np.float64)


def _extent(xs: np.ndarray, ys: np.ndarray, x0: float, y0: float, d: np.ndarray) -> float | None:
    """The mask's extent (pixels) along unit direction ``d`` within a 1.5 px band through (x0, y0)."""
    along = (xs - x0) * d[0] + (ys - y0) * d[1]
    across = -(xs - x0) * d[1] + (ys - y0) * d[0]
    band = np.abs(across) <= 1.5
    return float(along[band].max() - along[band].min() + 1) if band.any() else None


def mask_axis_grasps(mask: np.ndarray, margin: float = MASK_MARGIN, step_deg: float = 15.0) -> np.ndarray:
    """Ranked mask-axis grasps: the minor axis first, then other closing directions, narrowest first.

    Every grasp is centred on the mask pixel nearest its centroid (as
    :func:`mask_axis_grasp`); the first is :func:`mask_axis_grasp`'s, across the
    minor axis; the others close along the minor axis turned by every
    ``step_deg`` (15 degrees: 11 more directions), ordered by their opening
    (the mask's extent along the direction through the centre, plus
    ``margin``), ties by turning angle. A robot whose gripper cannot open as
    wide as the first takes the first that fits.

    Returns:
        (M, 5) rectangles in pixels, best first.
    """
    first = mask_axis_grasp(mask, margin)
    ys, xs = np.nonzero(mask)
    x0, y0, theta0 = first[0], first[1], first[2]
    others = []
    steps = int(round(180.0 / step_deg))
    for i in range(1, steps):
        theta = float(wrap_angle(theta0 + np.radians(i * step_deg)))
        d = np.array([np.cos(theta), -np.sin(theta)])  # image (dx, dy) of the opening
        extent = _extent(xs, ys, x0, y0, d)
        if extent is not None:
            width = extent * (1 + margin)
            others.append((width, i, np.array([x0, y0, theta, width, width / 2], np.float64)))
    others.sort(key=lambda t: (t[0], t[1]))
    return np.stack([first, *(r for _, _, r in others)])


def mask_axis_grasp(mask: np.ndarray, margin: float = MASK_MARGIN) -> np.ndarray:
    """A geometric grasp from a mask alone, for use without trained heads.

    The centre is the mask pixel nearest its centroid; the jaws close along
    the mask's minor principal axis (across its short side); the opening is the
    mask's extent along that axis through the centre plus ``margin``; h = w / 2.

    Args:
        mask: (H, W) bool, not empty.

    Returns:
        (5,) rectangle in pixels.
    """
    ys, xs = np.nonzero(mask)
    cx, cy = xs.mean(), ys.mean()
    i = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))
    x0, y0 = float(xs[i]), float(ys[i])
    coords = np.stack([xs - cx, ys - cy])
    eigvals, eigvecs = np.linalg.eigh(np.cov(coords) if len(xs) > 1 else np.eye(2))
    minor = eigvecs[:, 0]  # (dx, dy) in image coordinates, smallest variance
    theta = float(wrap_angle(np.arctan2(-minor[1], minor[0])))
    # Extent along the minor axis, within a band around the centre line.
    along = (xs - x0) * minor[0] + (ys - y0) * minor[1]
    across = -(xs - x0) * minor[1] + (ys - y0) * minor[0]
    band = np.abs(across) <= 1.5
    extent = along[band].max() - along[band].min() + 1 if band.any() else 2 * np.sqrt(eigvals[0]) * 2
    width = float(extent * (1 + margin))
    return np.array([x0, y0, theta, width, width / 2], np.float64)
