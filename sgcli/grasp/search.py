"""A grasp wherever the object has a part that fits: a search over the whole mask (no heads).

The mask-axis rule (:func:`sgcli.grasp.decode.mask_axis_grasps`) tries
closing directions through one pixel, the one nearest the centroid; an
object a gripper takes by a narrow part (a handle, a rim, the neck of a
bottle) then has no grasp that fits. :func:`search_grasps` tries every part:

1. **Centres**: the mask's pixels on a grid (stride so that at most
   ``max_centres`` remain, the pixel nearest the centroid always among them).
2. **Closing lines**: through each centre, ``directions`` closing directions
   (every 15 degrees by default). The part's top at a centre is the mean
   elevation of the mask's 5x5 neighbourhood there, and the grasp level
   ``grasp_depth`` below it (:func:`sgcli.geometry.camera.grasp_depth`: half
   the part's height, at most ``finger_depth``). Along a line the *solid*
   pixels are the mask's (closed with a 3x3 kernel, so a one-pixel hole does
   not cut a run) that stand no lower than the grasp level less
   ``depth_noise_m`` (a mask pixel without depth counts as solid); the run of
   solid pixels through the centre gives the two contacts, its ends: the rim
   of a bowl is a run, its floor is not. Each finger pad is ``pad_width_m``
   wide: the two lines beside the closing line at half a pad must cross a
   solid part at the centre too, and the contacts are the outermost of the
   three runs' ends (a bump or a corner shorter than a pad is no grasp). The
   grasp's centre is the run's midpoint.
3. **Opening in metres**: the run's two ends measured on the plane parallel
   to the table at the grasp's height (:func:`sgcli.geometry.camera.reproject`),
   plus ``clearance_m`` (5 mm on each side by default). A line whose opening
   exceeds ``max_opening`` is dropped.
4. **Room for the jaws**: each finger lands beyond its contact,
   past half the clearance, over ``finger_width_m`` (on the closing line and
   the two pad lines); there every pixel must stand no higher than the grasp
   level plus ``depth_noise_m``: a neighbour, or the object's own far side,
   blocks it; the table beside a flat object, or a bowl's floor, does not.
   Pixels without depth do not block (depth holes line object edges).
5. **Contacts**: the planar antipodal condition with friction
   coefficient ``friction`` (1.0, the largest GraspNet-1Billion's analytic
   labels use: their scores 0.1-1.0 are 1.1 - mu): at each contact the closing
   direction lies within ``atan(friction)`` (45 degrees) of the mask's boundary normal
   (from its Gaussian-smoothed gradient, sigma 2 px; where a run ends at a
   step in depth inside the mask, e.g. a bowl's rim, the step is taken as
   square to the jaw). A chord across a disc's edge slips and is dropped.
6. **Score** (lower first), three terms, each about 0..1:
   ``opening_weight * opening / max_opening`` (narrower first) ``+ axis_weight * d / r``
   (``d`` the centre's distance to the object's major principal axis, ``r``
   the radius of a disc of the mask's area: a grasp near the axis holds the
   object's mass between the jaws) ``+ contact_weight * (1 - min(cos a, cos b))``
   (``a``, ``b`` the angles between the closing direction and the mask's
   boundary normal at the two contacts: 0 for flat faces square to the jaws,
   the planar antipodal condition).
7. **Ranking**: by score; a grasp within ``nms_px`` pixels and 15 degrees of
   a better one is dropped; the first ``k`` are returned.

Without a table plane the heights are measured along the optical axis from
the median depth of a ring around the mask (the local table). Without depth
or intrinsics there is nothing to measure in metres: the caller falls back
to the mask-axis rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from sgcli.geometry.camera import Plane, grasp_depth, reproject
from sgcli.structures.rectangles import wrap_angle


@dataclass(frozen=True)
class SearchConfig:
    """The search's settings (module docstring); every default is the documented one."""

    directions: int = 12
    max_centres: int = 256
    clearance_m: float = 0.01
    finger_width_m: float = 0.01
    pad_width_m: float = 0.01
    depth_noise_m: float = 0.002
    opening_weight: float = 1.0
    axis_weight: float = 0.5
    contact_weight: float = 1.0
    friction: float = 1.0
    nms_px: float = 4.0
    k: int = 16


@dataclass
class SearchResult:
    """Ranked grasps of one mask (best first) and why the others were dropped.

    Attributes:
        rects: (M, 5) ``[x, y, theta, w, h]`` pixels, ``w`` the opening in
            pixels at the grasp (the reprojected width is ``openings``), h = w / 2.
        openings: (M,) metres, the object's width plus the clearance.
        scores: (M,) the ranking score (lower is better).
        lines: closing lines tried.
        measured: lines whose opening could be measured (depth near their centre).
        too_wide: lines whose opening exceeds ``max_opening`` (or whose run
            leaves the searched segment).
        blocked: lines that fit the stroke but leave no room for a jaw.
        slipping: lines that fit with room for the jaws but fail the antipodal condition.
        narrowest_m: the narrowest opening of the measured lines with antipodal contacts
            (NaN: none).
        tops: (M,) metres above the table of the part's top at each grasp (without a
            plane: above the local table around the mask).
        levels: (M,) metres above the table of the fingertips (``tops`` less the grasp depth).
    """

    rects: np.ndarray
    openings: np.ndarray
    scores: np.ndarray
    lines: int
    measured: int
    too_wide: int
    blocked: int
    narrowest_m: float
    slipping: int = 0
    tops: np.ndarray = field(default_factory=lambda: np.zeros(0))
    levels: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __len__(self) -> int:
        return len(self.rects)


def elevation_map(depth: np.ndarray, K: np.ndarray, plane: Plane | None, mask: np.ndarray) -> np.ndarray:
    """(H, W) metres above the table (NaN without depth): the plane's height, or without a
    plane the depth below the median of a ring 5-20 px around the mask."""
    z = np.where(np.isfinite(depth) & (depth > 0), depth, np.nan).astype(np.float64)
    if plane is not None:
        ys, xs = np.mgrid[0 : depth.shape[0], 0 : depth.shape[1]]
        k_inv = np.linalg.inv(K)
        rays = np.stack([xs, ys, np.ones_like(xs)], axis=-1).astype(np.float64) @ k_inv.T
        return plane.height(z[..., None] * rays)
    m = mask.astype(np.uint8)
    outer = cv2.dilate(m, np.ones((41, 41), np.uint8)).astype(bool)
    inner = cv2.dilate(m, np.ones((11, 11), np.uint8)).astype(bool)
    ring = z[outer & ~inner]
    if np.isfinite(ring).any():
        base = float(np.nanmedian(ring))
    else:  # nothing measured around it: the object's own deepest point stands for the table
        base = float(np.nanmax(z[mask])) if np.isfinite(z[mask]).any() else np.nan
    return base - z


def _centres(mask: np.ndarray, max_centres: int) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    stride = max(1, math.ceil(math.sqrt(len(xs) / max_centres)))
    on_grid = (ys % stride == 0) & (xs % stride == 0)
    cx, cy = xs.mean(), ys.mean()
    nearest = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))
    on_grid[nearest] = True
    return np.stack([xs[on_grid], ys[on_grid]], axis=1).astype(np.float64)


def _sample(image: np.ndarray, x: np.ndarray, y: np.ndarray, fill):
    """Nearest-pixel samples of ``image`` at float coordinates; ``fill`` outside the frame."""
    h, w = image.shape
    xi, yi = np.rint(x).astype(np.int64), np.rint(y).astype(np.int64)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out = np.full(x.shape, fill, dtype=image.dtype)
    out[inside] = image[yi[inside], xi[inside]]
    return out


def _runs(
    closed: np.ndarray, elevation: np.ndarray, floor: np.ndarray, centres: np.ndarray, u: np.ndarray,
    t: np.ndarray, reach: int, offset: float,
) -> tuple[np.ndarray, np.ndarray]:
    """(right, left) (C, D) ints: on the line through each centre along each direction, shifted
    ``offset`` pixels sideways, the distance from the centre to the first sample that is not
    solid on each side (0: the centre's own sample is not; ``reach + 1``: all are within reach).
    Solid: on the (closed) mask and not below the centre's ``floor`` (C,) metres; a mask
    pixel without depth counts as solid."""
    normal = np.stack([u[:, 1], -u[:, 0]], axis=1) * offset
    sx = centres[:, None, None, 0] + normal[None, :, None, 0] + u[None, :, None, 0] * t[None, None, :]
    sy = centres[:, None, None, 1] + normal[None, :, None, 1] + u[None, :, None, 1] * t[None, None, :]
    elev = _sample(elevation, sx, sy, np.nan)
    with np.errstate(invalid="ignore"):
        solid = _sample(closed, sx, sy, False) & ~(elev < floor[:, None, None])
    right, left = solid[..., reach:], solid[..., reach::-1]
    r_off = np.where((~right).any(-1), np.argmax(~right, -1), right.shape[-1])
    l_off = np.where((~left).any(-1), np.argmax(~left, -1), left.shape[-1])
    return r_off, l_off


def search_grasps(
    mask: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    plane: Plane | None,
    max_opening: float,
    finger_depth: float = 0.03,
    config: SearchConfig | None = None,
) -> SearchResult:
    """Ranked grasps over the whole mask that fit a stroke of ``max_opening`` metres (module docstring).

    Args:
        mask: (H, W) bool, the target.
        depth: (H, W) float metres, NaN (or <= 0) where invalid.
        K: (3, 3) intrinsics.
        plane: the table in the camera frame, or None.
        max_opening: the gripper's stroke, metres.
        finger_depth: metres the fingertips may reach below the part's top.
    """
    cfg = config or SearchConfig()
    mask = np.asarray(mask, bool)
    empty = SearchResult(np.zeros((0, 5)), np.zeros(0), np.zeros(0), 0, 0, 0, 0, float("nan"))
    valid_depth = np.isfinite(depth) & (depth > 0)
    if not (mask & valid_depth).any():
        return empty
    closed = cv2.morphologyEx(mask.astype(np.uint8), cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8)).astype(bool) | mask
    elevation = elevation_map(depth, K, plane, mask)
    z_obj = float(np.median(depth[mask & valid_depth]))
    px_per_m = float(K[0, 0]) / z_obj
    half_span = int(math.ceil(max_opening * px_per_m * 0.75 + 2))  # the widest run that can fit, tilt included
    room_far = int(math.ceil((cfg.clearance_m / 2 + cfg.finger_width_m) * px_per_m)) + 1
    reach = half_span + room_far

    # centres with depth; the part's top there (the mean of its 5x5 neighbourhood's valid
    # elevations on the mask) and the grasp level below it
    centres = _centres(mask & np.isfinite(elevation), cfg.max_centres)
    local = cv2.blur(np.where(mask & np.isfinite(elevation), elevation, 0).astype(np.float32), (5, 5))
    weight = cv2.blur((mask & np.isfinite(elevation)).astype(np.float32), (5, 5))
    top = _sample(local, centres[:, 0], centres[:, 1], np.float32(0)) / np.maximum(
        _sample(weight, centres[:, 0], centres[:, 1], np.float32(1)), 1e-6
    )
    top = top.astype(np.float64)
    level = top - np.array([grasp_depth(h, finger_depth) for h in top])
    floor = level - cfg.depth_noise_m  # what is solid at the grasp level

    thetas = np.array([wrap_angle(math.pi * i / cfg.directions) for i in range(cfg.directions)])
    u = np.stack([np.cos(thetas), -np.sin(thetas)], axis=1)  # image (dx, dy) of each closing direction
    t = np.arange(-reach, reach + 1, dtype=np.float64)
    # the finger pads: the lines at +-pad_half beside the closing line must cross a solid part
    # too (a pad presses on a face, not a point), and the jaws clear the widest of the three runs
    pad_half = cfg.pad_width_m / 2 * px_per_m
    runs = [_runs(closed, elevation, floor, centres, u, t, reach, offset) for offset in (0.0, -pad_half, pad_half)]
    r_off = np.maximum.reduce([r for r, _ in runs])
    l_off = np.maximum.reduce([l_ for _, l_ in runs])
    on_part = np.logical_and.reduce([(r > 0) & (l_ > 0) for r, l_ in runs])
    run_px = (r_off + l_off - 1).astype(np.float64)  # the widest run through the pads' span
    bounded = (r_off <= half_span) & (l_off <= half_span) & on_part
    shift = (r_off - l_off) / 2.0  # the run's midpoint, from the centre
    gx = centres[:, None, 0] + u[None, :, 0] * shift
    gy = centres[:, None, 1] + u[None, :, 1] * shift
    theta_grid = np.broadcast_to(thetas[None, :], run_px.shape)
    levels = np.broadcast_to(level[:, None], run_px.shape).reshape(-1)
    tops = np.broadcast_to(top[:, None], run_px.shape).reshape(-1)

    rects = np.stack([gx, gy, theta_grid, run_px, run_px / 2], axis=-1).reshape(-1, 5)
    camera = reproject(rects, depth, K, plane=plane, heights=levels if plane is not None else None)
    width_m = np.where(camera.valid, camera.width, np.nan)
    opening = width_m + cfg.clearance_m
    lines = len(rects)
    measured = np.isfinite(opening) & bounded.reshape(-1) & (run_px.reshape(-1) > 0)
    fits = measured & (opening <= max_opening)

    # room for each jaw: the band past half the clearance, one finger wide, no higher than the level
    with np.errstate(all="ignore"):
        m_per_px = width_m / np.maximum(run_px.reshape(-1), 1)
    near = np.ceil(cfg.clearance_m / 2 / m_per_px)
    far = np.ceil((cfg.clearance_m / 2 + cfg.finger_width_m) / m_per_px)
    r_flat, l_flat = r_off.reshape(-1), l_off.reshape(-1)
    c_all, d_all = np.unravel_index(np.arange(lines), run_px.shape)
    idx = np.flatnonzero(fits)
    blocked = np.zeros(lines, bool)
    if len(idx):
        c_i, d_i = c_all[idx], d_all[idx]
        offsets = np.arange(0, room_far + 1, dtype=np.float64)
        for side, start in ((1.0, r_flat[idx]), (-1.0, l_flat[idx])):
            rel = offsets[None, :]
            use = (rel >= near[idx][:, None] - 1) & (rel <= far[idx][:, None])
            pos = start[:, None] + rel
            use &= pos <= reach
            for pad in (0.0, -pad_half, pad_half):
                nx, ny = u[d_i, 1] * pad, -u[d_i, 0] * pad
                px = centres[c_i, 0][:, None] + nx[:, None] + side * u[d_i, 0][:, None] * pos
                py = centres[c_i, 1][:, None] + ny[:, None] + side * u[d_i, 1][:, None] * pos
                elev = _sample(elevation, px, py, np.nan)
                with np.errstate(invalid="ignore"):
                    high = elev > levels[idx][:, None] + cfg.depth_noise_m
                blocked[idx] |= (use & high).any(axis=1)
    # score terms
    ys, xs = np.nonzero(mask)
    cx, cy = xs.mean(), ys.mean()
    if len(xs) > 1:
        _, vecs = np.linalg.eigh(np.cov(np.stack([xs - cx, ys - cy])))
        major = vecs[:, 1]
    else:
        major = np.array([1.0, 0.0])
    radius = math.sqrt(len(xs) / math.pi)
    axis_d = np.abs(-(rects[:, 0] - cx) * major[1] + (rects[:, 1] - cy) * major[0]) / radius
    smooth = cv2.GaussianBlur(mask.astype(np.float32), (0, 0), 2.0)
    gxm, gym = cv2.Sobel(smooth, cv2.CV_32F, 1, 0), cv2.Sobel(smooth, cv2.CV_32F, 0, 1)
    cosines = []
    u_l = u[d_all]
    for side, off in ((1.0, r_flat), (-1.0, l_flat)):
        ex = centres[c_all, 0] + side * u_l[:, 0] * (off - 1)
        ey = centres[c_all, 1] + side * u_l[:, 1] * (off - 1)
        nx, ny = _sample(gxm, ex, ey, np.float32(0)), _sample(gym, ex, ey, np.float32(0))
        norm = np.hypot(nx, ny)
        with np.errstate(all="ignore"):
            cosines.append(np.where(norm > 0, np.abs(nx * u_l[:, 0] + ny * u_l[:, 1]) / norm, 1.0))
    contact = 1.0 - np.minimum(*cosines)
    # the planar antipodal condition: the closing line inside both contacts' friction cones
    antipodal = np.minimum(*cosines) >= math.cos(math.atan(cfg.friction))
    # what a refusal reports: the narrowest line that would hold (its contacts antipodal)
    holding = measured & antipodal
    narrowest = float(np.min(opening[holding])) if holding.any() else float("nan")
    good = fits & ~blocked & antipodal

    score = cfg.opening_weight * opening / max_opening + cfg.axis_weight * axis_d + cfg.contact_weight * contact

    order = [int(i) for i in np.argsort(np.where(good, score, np.inf), kind="stable") if good[i]]
    kept: list[int] = []
    for i in order:
        if len(kept) >= cfg.k:
            break
        close = any(
            math.hypot(rects[i, 0] - rects[j, 0], rects[i, 1] - rects[j, 1]) <= cfg.nms_px
            and abs(math.remainder(rects[i, 2] - rects[j, 2], math.pi)) <= math.radians(15.0) + 1e-9
            for j in kept
        )
        if not close:
            kept.append(i)
    out = rects[kept].copy()
    # scale the pixel opening so that the rectangle reprojects to the opening (h = w / 2)
    out[:, 3] *= opening[kept] / width_m[kept]
    out[:, 4] = out[:, 3] / 2
    return SearchResult(
        out, opening[kept], score[kept], lines, int(np.isfinite(opening).sum()),
        int((~bounded).sum() + (measured & ~fits).sum()),
        int((fits & blocked).sum()), narrowest, int((fits & ~blocked & ~antipodal).sum()), tops[kept], levels[kept],
    )
