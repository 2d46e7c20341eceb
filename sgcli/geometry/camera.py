"""Camera reprojection: pixel grasps to the camera frame, openings in millimetres.

- :func:`reproject` (with :func:`sample_depth` and :class:`CameraGrasps`):
  a pixel grasp to the camera frame of the pinhole model (OpenCV axes: X
  right, Y down, Z along the optical axis), for a planar top-down grasp.
- :func:`pixels_to_mm`, :func:`mm_to_pixels`: an opening in pixels at a depth
  to millimetres and back, for the GraspNet width bins in millimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.geometry._input import _as_rects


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
