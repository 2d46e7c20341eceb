"""A scene's camera, table and background: :class:`Geometry` and :func:`make_geometry`.

The tilted table plane and its edges, the floor beyond them, their textures (wood,
cloth, laminate), the light, the depth emitter's side and invalid band, the per-pixel
rays and the vignetting; all fixed for the frames of a scene.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np

from sgcli.datasets.synth.classes import hash2
from sgcli.datasets.synth.config import SynthConfig, intrinsics

TABLE_KINDS = ("wood", "cloth", "laminate")


@dataclass
class Geometry:
    """A scene's fixed camera/table set-up; per-pixel maps are (H, W)."""

    K: np.ndarray  # (3, 3)
    R: np.ndarray  # (3, 3) table axes (e1, e_far, up) as columns, camera frame
    P0: np.ndarray  # (3,) table origin on the optical axis, camera frame (m)
    U: np.ndarray  # table coordinates (m) where each pixel's ray meets the table plane
    V: np.ndarray
    LU: np.ndarray  # table-coordinate shift per metre of height along each ray
    LV: np.ndarray
    Zt: np.ndarray  # table-plane depth (m)
    DZ: np.ndarray  # depth decrease per metre of height along each ray
    table: np.ndarray  # (H, W) bool: pixel sees the table (else the floor)
    bg_depth: np.ndarray  # (H, W) depth of table or floor (m)
    bg_albedo: np.ndarray  # (H, W, 3) float32
    bg_gloss: float
    u_range: tuple[float, float]  # table extent in u (m)
    v_edge: float  # far edge of the table in v (m)
    ws_centre: tuple[float, float]
    light: np.ndarray  # (3,) unit vector to the light, camera frame
    light_table: np.ndarray  # (3,) the same in the table frame
    ir_shift: tuple[float, float]  # image direction (x, y) of the depth emitter's shadow
    invalid_band: np.ndarray  # (H, W) bool: ragged invalid band at one image side
    rays: np.ndarray  # (H, W, 3) float32 ray directions with z = 1
    view: np.ndarray  # (H, W, 3) float32 unit vectors from the surface to the camera
    vignette: np.ndarray  # (H, W) float32 lens fall-off

    def to_pixels(self, u: np.ndarray, v: np.ndarray, h: np.ndarray | float) -> np.ndarray:
        """Table points (m; h above the table) -> pixels (..., 2) (x, y)."""
        p = self.P0 + np.stack([u, v, np.broadcast_to(h, np.shape(u))], axis=-1) @ self.R.T
        x = self.K[0, 0] * p[..., 0] / p[..., 2] + self.K[0, 2]
        y = self.K[1, 1] * p[..., 1] / p[..., 2] + self.K[1, 2]
        return np.stack([x, y], axis=-1)


def _waves(rng: np.random.Generator, n: int, fmin: float, fmax: float):
    """A smooth random field over the plane: sum of ``n`` sinusoids (cycles per metre)."""
    freq = rng.uniform(fmin, fmax, n) * 2 * math.pi
    ang = rng.uniform(0, 2 * math.pi, n)
    phase = rng.uniform(0, 2 * math.pi, n)
    kx, ky = freq * np.cos(ang), freq * np.sin(ang)

    def field(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        out = np.zeros_like(u)
        for i in range(n):
            out += np.sin(kx[i] * u + ky[i] * v + phase[i])
        return out / math.sqrt(n / 2.0)

    return field


def _table_albedo(rng: np.random.Generator, kind: str, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    low = _waves(rng, 6, 1.0, 6.0)
    if kind == "wood":
        base = np.array(
            colorsys.hsv_to_rgb(
                rng.uniform(0.05, 0.1), rng.uniform(0.4, 0.65), rng.uniform(0.45, 0.8)
            )
        )
        plank = rng.uniform(0.09, 0.16)
        warp = _waves(rng, 5, 3.0, 12.0)
        idx = np.floor(v / plank)
        t = (
            (v + 0.004 * warp(u, v)) * rng.uniform(50.0, 90.0)
            + 0.3 * low(u, v)
            + 7.0 * hash2(idx, idx)
        )
        grain = (0.5 + 0.5 * np.sin(2 * math.pi * t)) ** 3
        grain = grain + 0.5 * (hash2(np.floor(v / 0.0012), np.floor(u / 0.04) + idx) - 0.5)
        frac = v / plank - idx
        seam = np.clip(np.minimum(frac, 1 - frac) * plank / 0.002, 0.0, 1.0)
        shade = (0.82 + 0.2 * (1 - grain) + 0.12 * (hash2(idx, idx + 3) - 0.5)) * (
            0.55 + 0.45 * seam
        )
    elif kind == "cloth":
        base = np.array(
            colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.2, 0.55), rng.uniform(0.45, 0.8))
        )
        period = rng.uniform(0.025, 0.05)
        band_u = np.sin(2 * math.pi * u / period) > 0
        band_v = np.sin(2 * math.pi * v / period) > 0
        weave = hash2(np.floor(u / 0.0015), np.floor(v / 0.0015)) - 0.5
        shade = 1.0 - 0.1 * (band_u.astype(np.float64) + band_v) + 0.08 * weave + 0.04 * low(u, v)
    else:
        base = np.array(
            colorsys.hsv_to_rgb(
                rng.uniform(0.05, 0.6), rng.uniform(0.03, 0.15), rng.uniform(0.6, 0.85)
            )
        )
        speck = hash2(np.floor(u / 0.002), np.floor(v / 0.002)) - 0.5
        shade = 1.0 + 0.05 * low(u, v) + 0.06 * speck
    return (base[None, None] * shade[..., None]).astype(np.float32)


def make_geometry(config: SynthConfig, rng: np.random.Generator) -> Geometry:
    W, H = config.width, config.height
    K = intrinsics(W, H)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    dist = rng.uniform(*config.table_distance)
    tilt = math.radians(rng.uniform(*config.table_tilt))
    azim = rng.choice([-math.pi / 2, math.pi / 2]) + rng.uniform(-0.35, 0.35)  # far side up or down
    n_away = np.array(
        [math.sin(tilt) * math.cos(azim), math.sin(tilt) * math.sin(azim), math.cos(tilt)]
    )
    up = -n_away
    ez = np.array([0.0, 0.0, 1.0])
    e_far = ez - ez.dot(n_away) * n_away
    e_far /= np.linalg.norm(e_far)
    e1 = np.cross(e_far, up)
    R = np.stack([e1, e_far, up], axis=1)
    P0 = np.array([0.0, 0.0, dist])

    xs = (np.arange(W) - cx) / fx
    ys = (np.arange(H) - cy) / fy
    rx, ry = np.meshgrid(xs, ys)
    rays = np.stack([rx, ry, np.ones_like(rx)], axis=-1)  # (H, W, 3), z = 1
    denom = rays @ n_away  # > 0: every ray meets the table in front (tilt <= 40 deg)
    Zt = n_away.dot(P0) / denom
    pts = rays * Zt[..., None] - P0
    U, V = pts @ e1, pts @ e_far
    LU, LV = (rays @ e1) / denom, (rays @ e_far) / denom
    DZ = 1.0 / denom

    # Table extent: a far edge always in view, a side edge sometimes.
    v_view = float(V.max())
    ws_u, ws_v = config.workspace
    v_edge = max(v_view * rng.uniform(0.55, 0.85), ws_v / 2 + 0.1)
    u_lo, u_hi = -np.inf, np.inf
    if rng.uniform() < 0.5:
        side = float(np.abs(U[np.abs(V) < 0.05]).max()) if np.any(np.abs(V) < 0.05) else 1.0
        edge = max(side * rng.uniform(0.6, 0.9), ws_u / 2 + 0.1)
        if rng.uniform() < 0.5:
            u_hi = edge
        else:
            u_lo = -edge
    table = (V <= v_edge) & (U >= u_lo) & (U <= u_hi)
    drop = rng.uniform(0.6, 0.8)
    Zf = (n_away.dot(P0) + drop) / denom
    fpts = rays * Zf[..., None] - P0
    bg_depth = np.where(table, Zt, Zf)

    kind = str(rng.choice(TABLE_KINDS))
    albedo = _table_albedo(rng, kind, U, V)
    floor_base = np.array(
        colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.05, 0.35), rng.uniform(0.18, 0.4))
    )
    fu, fv = fpts @ e1, fpts @ e_far
    floor_shade = (
        1.0
        + 0.1 * _waves(rng, 5, 0.5, 3.0)(fu, fv)
        + 0.16 * (hash2(np.floor(fu / 0.003), np.floor(fv / 0.003)) - 0.5)
    )
    floor = (floor_base[None, None] * floor_shade[..., None]).astype(np.float32)
    bg_albedo = np.where(table[..., None], albedo, floor)

    elev = math.radians(rng.uniform(45.0, 72.0))
    laz = rng.uniform(0, 2 * math.pi)
    light_table = np.array(
        [math.cos(elev) * math.cos(laz), math.cos(elev) * math.sin(laz), math.sin(elev)]
    )
    ir_angle = rng.choice([0.0, math.pi])  # the emitter sits beside the lens: shadows on one side
    width = rng.uniform(0.008, 0.025) * W
    ragged = width * (1 + 0.5 * np.sin(np.arange(H) / H * rng.uniform(3, 9) + rng.uniform(0, 6)))
    cols = np.arange(W)[None]
    if rng.uniform() < 0.5:
        band = cols < ragged[:, None]
    else:
        band = cols >= W - ragged[:, None]
    view = -rays / np.linalg.norm(rays, axis=-1, keepdims=True)
    rr = ((np.arange(W)[None] - W / 2) / (W / 2)) ** 2 + (
        (np.arange(H)[:, None] - H / 2) / (H / 2)
    ) ** 2
    vignette = (1.0 - 0.12 * rr).astype(np.float32)
    return Geometry(
        K=K, R=R, P0=P0, U=U.astype(np.float32), V=V.astype(np.float32),
        LU=LU.astype(np.float32), LV=LV.astype(np.float32), Zt=Zt, DZ=DZ, table=table, bg_depth=bg_depth,
        bg_albedo=bg_albedo, bg_gloss=0.15 if kind == "laminate" else 0.04,
        u_range=(u_lo, u_hi), v_edge=v_edge, ws_centre=(0.0, float(rng.uniform(-0.03, 0.03))),
        light=R @ light_table, light_table=light_table,
        ir_shift=(math.cos(ir_angle), math.sin(ir_angle)), invalid_band=band,
        rays=rays.astype(np.float32), view=view.astype(np.float32), vignette=vignette,
    )  # fmt: skip
