"""The objects of a scene: instances, ray casting one object, and placing them on the table.

:func:`make_instance` scales and tints a class and computes its grasp candidates
(and, for ``grasp_labels="analytic"``, its analysed grasps),
``_render`` ray casts one object alone at a table pose, and :func:`place` scatters a
frame's instances without intersecting footprints, each mostly visible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sgcli.datasets.synth.analytic import AnalyticGrasps, analyse
from sgcli.datasets.synth.classes import ClassDef
from sgcli.datasets.synth.config import SynthConfig
from sgcli.datasets.synth.geometry import Geometry
from sgcli.datasets.synth.shapes import Shape
from sgcli.errors import ConfigError


@dataclass
class Instance:
    """One object of a scene: its class, scaled shape, tint and grasp candidates."""

    cls: ClassDef
    shape: Shape
    c1: np.ndarray
    c2: np.ndarray
    g_centre: np.ndarray  # (K, 2) local m
    g_angle: np.ndarray  # (K,) local rad
    g_width: np.ndarray  # (K,) opening width (m)
    g_height: np.ndarray  # (K,) height above the table of the grasp centre (m)
    g_score: np.ndarray  # (K,) in [0.1, 1.1)
    analytic: AnalyticGrasps | None = None  # grasp_labels="analytic": the object's own grasps


def make_instance(cls: ClassDef, config: SynthConfig, rng: np.random.Generator) -> Instance:
    """A scene's instance of ``cls``: scaled, tinted, with its grasp candidates.

    The family candidates (and their random quality draw) are made whatever
    ``grasp_labels`` says, so both label kinds see the same scenes.
    """
    scale = 1.0 + rng.uniform(-config.size_jitter, config.size_jitter)
    shape = cls.shape.scaled(scale)
    c1, c2 = cls.colours(
        rng.uniform(-config.tint, config.tint), rng.uniform(0.9, 1.1), rng.uniform(0.9, 1.1)
    )
    centres, angles, offset, jitter = shape.grasp_candidates()
    width = shape.extent_along(centres, angles) + config.grasp_margin
    h_c = np.maximum(shape.height(centres[:, 0], centres[:, 1]), 0.0)
    quality = (1.0 - 0.7 * offset**2) * np.cos(jitter) ** 2 * rng.uniform(0.88, 1.0, len(offset))
    score = np.clip(0.1 + 0.999 * quality, 0.1, 1.0999)
    keep = (width > config.grasp_margin) & (width <= config.max_opening)
    return Instance(
        cls, shape, c1, c2, centres[keep], angles[keep], width[keep], 0.8 * h_c[keep], score[keep],
        analytic=analyse(shape) if config.grasp_labels == "analytic" else None,
    )  # fmt: skip


@dataclass
class _Render:
    """An object ray cast alone into the crop ``[y0:y1, x0:x1]``."""

    y0: int
    x0: int
    mask: np.ndarray  # (h, w) bool: the ray hits the object
    depth: np.ndarray  # (h, w) m
    x: np.ndarray  # (h, w) local coordinates of the hit point (m)
    y: np.ndarray
    footprint: np.ndarray  # (h, w) bool: the table point under the pixel is under the object


def _render(geo: Geometry, shape: Shape, u0: float, v0: float, phi: float) -> _Render | None:
    """Ray cast one object at table position (u0, v0) m rotated by phi; None if off the image."""
    H, W = geo.U.shape
    r, top = shape.radius, shape.h_max
    cu = np.array([u0 - r, u0 + r, u0 - r, u0 + r] * 2)
    cv = np.array([v0 - r, v0 - r, v0 + r, v0 + r] * 2)
    ch = np.array([0.0] * 4 + [top] * 4)
    px = geo.to_pixels(cu, cv, ch)
    x0, y0 = int(math.floor(px[:, 0].min())) - 1, int(math.floor(px[:, 1].min())) - 1
    x1, y1 = int(math.ceil(px[:, 0].max())) + 2, int(math.ceil(px[:, 1].max())) + 2
    if x0 < 1 or y0 < 1 or x1 > W - 1 or y1 > H - 1:
        return None
    sl = (slice(y0, y1), slice(x0, x1))
    U, V, LU, LV = geo.U[sl], geo.V[sl], geo.LU[sl], geo.LV[sl]
    n_steps = max(8, int(math.ceil(top / 0.002)) + 1)
    s = np.linspace(top, 0.0, n_steps, dtype=np.float32)[:, None, None]
    c, sn = math.cos(phi), math.sin(phi)
    du, dv = U[None] - s * LU[None] - u0, V[None] - s * LV[None] - v0
    xl, yl = c * du + sn * dv, -sn * du + c * dv
    f = shape.height(xl, yl) - s  # (K, h, w): >= 0 where the ray is inside the solid
    hit = f >= 0.0
    mask = hit.any(axis=0)
    k = np.argmax(hit, axis=0)
    # Refine the hit height between the last step outside and the first inside by bisection
    # (walls are a jump in f that linear interpolation would leave as terraces).
    lo = s[np.maximum(k - 1, 0), 0, 0]  # above the surface (f < 0) unless k == 0
    hi = s[k, 0, 0]  # inside (f >= 0)
    refine = mask & (k > 0)
    lo_r, hi_r = lo[refine], hi[refine]
    U_r, V_r, LU_r, LV_r = U[refine], V[refine], LU[refine], LV[refine]
    for _ in range(6):
        mid = 0.5 * (lo_r + hi_r)
        du, dv = U_r - mid * LU_r - u0, V_r - mid * LV_r - v0
        inside = shape.height(c * du + sn * dv, -sn * du + c * dv) >= mid
        hi_r = np.where(inside, mid, hi_r)
        lo_r = np.where(inside, lo_r, mid)
    s_star = hi.copy()
    s_star[refine] = 0.5 * (lo_r + hi_r)
    du, dv = U - s_star * LU - u0, V - s_star * LV - v0
    return _Render(
        y0=y0, x0=x0, mask=mask, depth=geo.Zt[sl] - s_star * geo.DZ[sl],
        x=c * du + sn * dv, y=-sn * du + c * dv, footprint=hit[-1],
    )  # fmt: skip


@dataclass
class Placed:
    index: int
    u0: float
    v0: float
    phi: float
    render: _Render
    area: int


def place(
    geo: Geometry, instances: list[Instance], config: SynthConfig, rng: np.random.Generator
) -> tuple[list[Placed], np.ndarray, np.ndarray]:
    """Scatter the instances without intersecting footprints, each mostly visible.

    Returns the placements and the (H, W) z-buffer (m, inf = no object) and
    owner map (instance index, -1 = none).
    """
    H, W = geo.U.shape
    zbuf = np.full((H, W), np.inf)
    owner = np.full((H, W), -1, np.int32)
    fp_owner = np.full((H, W), -1, np.int32)
    visible = np.zeros(len(instances), np.int64)
    placed: list[Placed] = []
    order = sorted(range(len(instances)), key=lambda i: -instances[i].shape.radius)
    u_lo, u_hi = geo.u_range
    for i in order:
        shape = instances[i].shape
        spread = 1.0
        for attempt in range(400):
            if attempt and attempt % 40 == 0:
                spread *= 1.25
            u0 = geo.ws_centre[0] + rng.uniform(-0.5, 0.5) * config.workspace[0] * spread
            v0 = geo.ws_centre[1] + rng.uniform(-0.5, 0.5) * config.workspace[1] * spread
            phi = rng.uniform(0.0, 2 * math.pi)
            margin = shape.radius + 0.01
            if u0 - margin < u_lo or u0 + margin > u_hi or v0 + margin > geo.v_edge:
                continue
            rend = _render(geo, shape, u0, v0, phi)
            if rend is None:
                continue
            hh, ww = rend.mask.shape
            sl = (slice(rend.y0, rend.y0 + hh), slice(rend.x0, rend.x0 + ww))
            area = int(rend.mask.sum())
            if area == 0 or np.any(rend.footprint & (fp_owner[sl] >= 0)):
                continue
            if not np.all(geo.table[sl][rend.footprint]):
                continue
            wins = rend.mask & (rend.depth < zbuf[sl])
            n_vis = int(wins.sum())
            if n_vis < config.min_visible * area:
                continue
            lost_owner = owner[sl][wins]
            lost = np.bincount(lost_owner[lost_owner >= 0], minlength=len(instances))
            if any(visible[p.index] - lost[p.index] < config.min_visible * p.area for p in placed):
                continue
            visible -= lost
            visible[i] = n_vis
            zbuf[sl][wins] = rend.depth[wins]
            owner[sl][wins] = i
            fp_owner[sl][rend.footprint] = i
            placed.append(Placed(i, u0, v0, phi, rend, area))
            break
        else:
            raise ConfigError(
                f"could not place {len(instances)} objects on the table; use fewer classes "
                "per scene (a lower max_objects / object_cap), smaller object_scale or a larger workspace"
            )
    placed.sort(key=lambda p: p.index)
    return placed, zbuf, owner
