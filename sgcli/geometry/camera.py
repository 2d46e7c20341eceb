"""Camera reprojection: pixel grasps to the camera frame, the table plane, openings in millimetres.

- :func:`reproject` (with :func:`sample_depth` and :class:`CameraGrasps`):
  a pixel grasp to the camera frame of the pinhole model (OpenCV axes: X
  right, Y down, Z along the optical axis): approaching along the optical
  axis, or along a table plane's normal when one is given.
- :class:`Plane`, :func:`fit_plane` (seeded RANSAC + least squares, shared
  with the classic segmentator), :func:`back_project`, :func:`table_plane`:
  the support plane in the camera frame, its normal oriented toward the camera.
- :func:`object_height`, :func:`grasp_depth`, :func:`lower_to_grasp_depth`:
  how far below an object's top the fingertips go, and the grasp point there;
  :func:`band_extent`: an object's metric width across a closing line.
- :func:`pixels_to_mm`, :func:`mm_to_pixels`: an opening in pixels at a depth
  to millimetres and back, for the GraspNet width bins in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.geometry._input import _as_rects

#: a table plane tilted more than this from facing the camera is not taken as the table
MAX_TABLE_TILT_DEG = 60.0


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . X + offset = 0`` in the camera frame (metres).

    Sign convention: ``normal`` is a unit vector pointing to the camera's side
    of the plane, and ``offset >= 0`` is the camera's distance to it; for the
    table that is "up", from the table toward the camera. ``height(X) =
    normal . X + offset`` is a point's signed height above the plane. A
    gripper approaches the table moving *down*, along ``approach = -normal``
    (which is (0, 0, 1), the optical axis, for a table facing the camera).

    Attributes:
        normal: (3,) unit normal, toward the camera.
        offset: metres, >= 0.
        inliers: fraction of the fitted points within the inlier distance.
    """

    normal: np.ndarray
    offset: float
    inliers: float = 1.0

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed height above the plane (metres, positive on the camera's side) of (N, 3) or (3,) points."""
        return np.asarray(points, np.float64) @ self.normal + self.offset

    @property
    def approach(self) -> np.ndarray:
        """(3,) unit direction a gripper moves in to reach the table: ``-normal``."""
        return -self.normal

    @property
    def tilt_deg(self) -> float:
        """Angle in degrees between the approach ``-normal`` and the optical axis (0, 0, 1)."""
        return float(np.degrees(np.arccos(np.clip(-self.normal[2], -1.0, 1.0))))

    def to_json(self) -> dict:
        return {
            "normal": [float(v) for v in self.normal],
            "offset_m": float(self.offset),
            "inliers": float(self.inliers),
            "tilt_deg": self.tilt_deg,
        }


def fit_plane(
    points: np.ndarray,
    rng: np.random.Generator,
    iterations: int,
    inlier_m: float,
    refine_iterations: int = 3,
    score_points: int = 4000,
) -> tuple[np.ndarray, float, float]:
    """Robust plane ``n . X + d = 0`` through 3-D points, oriented toward the origin.

    RANSAC: ``iterations`` planes through 3 random points, each scored by its
    inliers (distance < ``inlier_m``) among the first ``score_points`` points
    (pass a shuffled sample), the best refitted by least squares on its inliers.

    Args:
        points: (N, 3) float64 metres (camera frame), N >= 3.

    Returns:
        (unit normal (3,), offset d (m), inlier fraction of ``points``), with
        ``d >= 0``: the signed distance ``n . X + d`` is positive on the camera's side.
    """
    points = np.asarray(points, np.float64)
    n_points = len(points)
    if n_points < 3:
        raise ValueError("fit_plane needs at least 3 points")
    idx = rng.integers(0, n_points, size=(iterations, 3))
    p0, p1, p2 = points[idx[:, 0]], points[idx[:, 1]], points[idx[:, 2]]
    normals = np.cross(p1 - p0, p2 - p0)
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-12
    normals = normals / np.maximum(norms, 1e-12)[:, None]
    offsets = -np.einsum("ij,ij->i", normals, p0)
    scoring = points[: min(score_points, n_points)]
    counts = (np.abs(scoring @ normals.T + offsets[None]) < inlier_m).sum(axis=0)
    counts[~ok] = -1
    best = int(np.argmax(counts))
    normal, offset = normals[best], float(offsets[best])
    for _ in range(refine_iterations):
        inliers = points[np.abs(points @ normal + offset) < inlier_m]
        if len(inliers) < 3:
            break
        centroid = inliers.mean(axis=0)
        normal = np.linalg.svd(inliers - centroid, full_matrices=False)[2][-1]
        offset = -float(normal @ centroid)
    if offset < 0:
        normal, offset = -normal, -offset
    fraction = float(np.mean(np.abs(points @ normal + offset) < inlier_m))
    return normal, offset, fraction


def back_project(depth: np.ndarray, K: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) camera-frame points ``Z K^-1 (x, y, 1)`` of the valid depth pixels (in ``mask`` if given).

    Valid: finite and > 0. Points come in row-major pixel order.
    """
    depth = np.asarray(depth, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an (H, W) image, got shape {depth.shape}")
    K = _check_intrinsics(K)
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        if mask.shape != depth.shape:
            raise ValueError(f"mask of shape {mask.shape} for depth of shape {depth.shape}")
        valid &= mask.astype(bool)
    ys, xs = np.nonzero(valid)
    z = depth[ys, xs]
    homog = np.stack([xs, ys, np.ones(len(xs))], axis=1).astype(np.float64)
    return z[:, None] * (homog @ np.linalg.inv(K).T)


def table_plane(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    seed: int = 0,
    inlier_m: float = 0.01,
    sample: int = 20000,
    iterations: int = 300,
    min_points: int = 100,
    min_inliers: float = 0.5,
    max_tilt_deg: float = MAX_TABLE_TILT_DEG,
) -> Plane | None:
    """The table plane in the camera frame from the valid depth of its region, or None.

    The region's valid depth is back-projected, a seeded subsample of at most
    ``sample`` points (``default_rng(seed)``) goes through :func:`fit_plane`
    (RANSAC, then least squares on the inliers); the normal points toward the
    camera (:class:`Plane`). None when the region has fewer than
    ``min_points`` valid pixels, fewer than ``min_inliers`` of them lie within
    ``inlier_m`` of the plane (not a plane), or the plane is tilted more than
    ``max_tilt_deg`` from facing the camera (a wall, not a table).
    """
    points = back_project(depth, K, mask)
    if len(points) < max(min_points, 3):
        return None
    rng = np.random.default_rng(seed)
    if len(points) > sample:
        points = points[rng.choice(len(points), size=sample, replace=False)]
    else:
        points = points[rng.permutation(len(points))]
    normal, offset, fraction = fit_plane(points, rng, iterations, inlier_m)
    plane = Plane(normal, offset, fraction)
    if fraction < min_inliers or plane.tilt_deg > max_tilt_deg:
        return None
    return plane


def object_height(
    depth: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane, percentile: float = 90.0
) -> float:
    """An object's height above the plane: the ``percentile`` of its mask's valid pixels' heights.

    A high percentile rather than the maximum: depth edges and flying pixels
    overshoot. NaN without valid depth in the mask.
    """
    points = back_project(depth, K, mask)
    if len(points) == 0:
        return float("nan")
    return float(np.percentile(plane.height(points), percentile))


def band_extent(
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    rect: np.ndarray,
    direction: np.ndarray,
    band_px: float = 1.5,
    plane: Plane | None = None,
    min_height: float = 0.005,
) -> float:
    """An object's metric width across a grasp: its 3-D points' extent along ``direction``.

    The mask's pixels within ``band_px`` of the grasp's closing line (through
    the rectangle's centre along ``(cos theta, -sin theta)``) with valid depth
    are back-projected at their own depth and projected on the unit
    ``direction`` (the 3-D closing direction); the width is max - min. Unlike
    the silhouette's extent measured at one depth, side faces seen in
    perspective do not widen it. With a ``plane``, points less than
    ``min_height`` above it (mask pixels bleeding onto the table) are left out.
    NaN with fewer than two points.
    """
    rect = np.asarray(rect, np.float64).reshape(5)
    ys, xs = np.nonzero(mask)
    u = np.array([np.cos(rect[2]), -np.sin(rect[2])])
    across = -(xs - rect[0]) * u[1] + (ys - rect[1]) * u[0]
    band = np.abs(across) <= band_px
    selected = np.zeros(mask.shape, bool)
    selected[ys[band], xs[band]] = True
    points = back_project(depth, K, selected)
    if plane is not None:
        points = points[plane.height(points) >= min_height]
    if len(points) < 2:
        return float("nan")
    along = points @ np.asarray(direction, np.float64)
    return float(along.max() - along.min())


def grasp_depth(height: float, finger_depth: float) -> float:
    """How far below the object's top the fingertips go: half its height, at most ``finger_depth``.

    0 when the height is unknown (NaN) or not positive: the fingertips stop
    at the top surface.
    """
    if not np.isfinite(height) or height <= 0:
        return 0.0
    return float(min(0.5 * height, finger_depth))


def lower_to_grasp_depth(
    surface: np.ndarray, plane: Plane, height: float, depth_below_top: float
) -> np.ndarray:
    """The grasp points: each surface point moved along the approach to ``height - depth_below_top``
    above the plane (the fingertips ``depth_below_top`` below the object's top).

    Args:
        surface: (N, 3) or (3,) points on the object (the depth at the grasp centre).
        plane: the table.
        height: the object's top above the plane (metres).
        depth_below_top: metres.
    """
    surface = np.asarray(surface, np.float64)
    travel = plane.height(surface) - (height - depth_below_top)
    return surface + np.asarray(travel)[..., None] * plane.approach


@dataclass(frozen=True)
class CameraGrasps:
    """Planar grasps in the camera frame (OpenCV: X right, Y down, Z along the optical axis).

    Without a table plane a top-down planar grasp approaches along the
    optical axis, ``approach`` (0, 0, 1), and the jaws close along
    ``closing``, the opening direction ``u = (cos theta, -sin theta)`` of the
    image carried onto the plane ``Z = depth`` (perpendicular to the axis).
    With a table plane, ``approach`` is ``-normal`` (down onto the table) and
    ``closing`` lies in the plane parallel to the table (see :func:`reproject`).

    Attributes:
        position: (N, 3) grasp centre in metres; NaN where ``valid`` is False.
        width: (N,) opening in metres; NaN where ``valid`` is False.
        depth: (N,) Z in metres used for the grasp (median of the valid depth
            around the centre); NaN where no valid depth was found.
        closing: (N, 3) unit jaw-closing direction, orthogonal to ``approach``.
        approach: (N, 3) unit approach direction: (0, 0, 1), or the table's ``-normal``.
        valid: (N,) bool, whether a depth (and, with a plane, an opening) was found.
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

    def take(self, order: np.ndarray) -> CameraGrasps:
        """The grasps at indices ``order``, in that order (each grasp is reprojected on its own,
        so this equals reprojecting the reordered rectangles)."""
        return CameraGrasps(
            self.position[order], self.width[order], self.depth[order], self.closing[order],
            self.approach[order], self.valid[order],
        )  # fmt: skip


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
    plane: Plane | None = None,
    heights: np.ndarray | float | None = None,
) -> CameraGrasps:
    """Pixel grasps -> camera-frame grasps (pinhole model; optical-axis or table-normal approach).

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

    With a table ``plane`` (:class:`Plane`, normal toward the camera) the
    approach is ``-normal`` (the gripper moves down onto the table), and the
    opening is measured on the plane parallel to the table at ``heights``
    above it (default: the height of each grasp's centre point): the rays of
    the two jaw ends ``(x, y) +- w/2 (cos theta, -sin theta)`` meet that plane
    at two points; ``width`` is their distance and ``closing`` their unit
    direction, the 3-D line in the table's plane that the image's closing
    line shows, hence orthogonal to the approach. For a plane facing the
    camera (normal (0, 0, -1)) this is the formula above.

    Args:
        rects: (5,) or (N, 5) rectangles (a single rectangle gives N = 1).
        depth: (H, W) depth in metres, NaN where invalid.
        K: (3, 3) intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
        window: half-size of the depth window (0: the centre pixel alone).
        strict: raise ``ValueError`` instead of returning NaN when a grasp has
            no valid depth around its centre.
        plane: the table plane in the camera frame, or None (optical axis).
        heights: (N,) or scalar metres above ``plane`` of the plane the
            opening is measured on (e.g. the object's top); only with ``plane``.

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
    if plane is not None:
        width, closing, approach, on_plane = _on_table(rects, position, k_inv, plane, heights)
        valid = valid & on_plane
        width = np.where(valid, width, np.nan)
    return CameraGrasps(position, width, z, closing, approach, valid)


def _on_table(
    rects: np.ndarray, position: np.ndarray, k_inv: np.ndarray, plane: Plane, heights
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Width, closing and approach of grasps measured on planes parallel to the table."""
    n = len(rects)
    normal = np.asarray(plane.normal, np.float64)
    level = plane.height(position) if heights is None else np.broadcast_to(np.asarray(heights, np.float64), (n,))
    offset = plane.offset - level  # the measuring plane: normal . X + offset = 0

    def on_plane(half: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = np.stack([np.cos(rects[:, 2]), -np.sin(rects[:, 2])], axis=1) * half[:, None]
        ends = []
        for sign in (1.0, -1.0):
            pixel = np.concatenate([rects[:, :2] + sign * u, np.ones((n, 1))], axis=1)
            ray = pixel @ k_inv.T
            with np.errstate(divide="ignore", invalid="ignore"):
                t = -offset / (ray @ normal)
            ends.append((t, t[:, None] * ray))
        ok = (ends[0][0] > 0) & (ends[1][0] > 0)
        return ends[0][1] - ends[1][1], ok

    span, ok_w = on_plane(rects[:, 3] / 2)
    width = np.linalg.norm(span, axis=1)
    step, ok_c = on_plane(np.full(n, 0.5))  # one pixel about the centre: a direction even for w = 0
    length = np.linalg.norm(step, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        closing = step / length[:, None]
    ok = ok_w & ok_c & np.isfinite(width) & (length > 0) & np.isfinite(offset)
    closing = np.where(ok[:, None], closing, np.nan)
    approach = np.tile(-normal, (n, 1))
    return width, closing, approach, ok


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
