"""One frame: placing, shading, sensor depth and grasp rows (:func:`frame`).

The rows are the family rule's (:mod:`~sgcli.datasets.synth.grasps`) or, for
``grasp_labels="analytic"``, the analysed grasps checked against the frame's other
objects (:mod:`~sgcli.datasets.synth.analytic`).

Shading is Lambert plus specular light from the normals of the rendered depth, with
cast and contact shadows, exposure, vignetting, blur and noise; the sensor depth is
noisy uint16 millimetres with a Kinect's invalid (0) pixels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from sgcli.datasets.synth import analytic
from sgcli.datasets.synth.classes import albedo as _albedo  # _shade's image is called albedo
from sgcli.datasets.synth.config import SynthConfig
from sgcli.datasets.synth.geometry import Geometry
from sgcli.datasets.synth.grasps import grasp_rows
from sgcli.datasets.synth.objects import Instance, Placed, place


def _normals(geo: Geometry, depth: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Camera-frame unit normals (H, W, 3) float32 of a depth map (m), not differencing across regions."""
    P = geo.rays * depth.astype(np.float32)[..., None]

    def diff(axis: int) -> np.ndarray:
        d = np.diff(P, axis=axis)
        same = np.diff(region, axis=axis) == 0
        d *= same[..., None]
        pad_front = [(0, 0)] * 3
        pad_back = [(0, 0)] * 3
        pad_front[axis] = (1, 0)
        pad_back[axis] = (0, 1)
        ok = np.pad(same, pad_back[:2])
        return np.where(ok[..., None], np.pad(d, pad_back), np.pad(d, pad_front))

    n = np.cross(diff(0), diff(1))  # dP/dy x dP/dx points towards the camera
    norm = np.sqrt(np.sum(n * n, axis=-1, keepdims=True))
    up = geo.R[:, 2].astype(np.float32)
    return np.where(norm > 1e-12, n / np.maximum(norm, 1e-12), up[None, None])


def _paste_max(dst: np.ndarray, src: np.ndarray, y: int, x: int, value: float = 1.0) -> None:
    """dst[y:, x:] = max(dst, value * src), clipped to dst."""
    H, W = dst.shape
    h, w = src.shape
    ya, xa = max(y, 0), max(x, 0)
    yb, xb = min(y + h, H), min(x + w, W)
    if ya >= yb or xa >= xb:
        return
    part = src[ya - y : yb - y, xa - x : xb - x] * value
    dst[ya:yb, xa:xb] = np.maximum(dst[ya:yb, xa:xb], part)


def _shade(
    geo: Geometry,
    instances: list[Instance],
    placed: list[Placed],
    owner: np.ndarray,
    label: np.ndarray,
    depth: np.ndarray,
    config: SynthConfig,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The colour image (H, W, 3) uint8, the specular map and the emitter-shadow map (H, W)."""
    H, W = label.shape
    albedo = geo.bg_albedo.copy()
    gloss = np.where(geo.table, np.float32(geo.bg_gloss), np.float32(0.0))
    shadow = np.zeros((H, W), np.float32)
    contact = np.zeros((H, W), np.float32)
    ir = np.zeros((H, W), np.float32)
    lt = geo.light_table
    fx = geo.K[0, 0]
    for p in placed:
        inst, rend = instances[p.index], p.render
        hh, ww = rend.mask.shape
        sl = (slice(rend.y0, rend.y0 + hh), slice(rend.x0, rend.x0 + ww))
        mine = owner[sl] == p.index
        albedo[sl][mine] = _albedo(inst.cls, inst.c1, inst.c2, rend.x[mine], rend.y[mine])
        gloss[sl][mine] = inst.cls.gloss
        top = inst.shape.h_max
        centre = geo.to_pixels(np.array(p.u0), np.array(p.v0), 0.0)
        fp = rend.footprint.astype(np.float32)
        for frac in (0.35, 0.7, 1.0):  # cast shadow: the footprint swept away from the light
            reach = frac * top / max(lt[2], 0.2)
            tip = geo.to_pixels(np.array(p.u0 - reach * lt[0]), np.array(p.v0 - reach * lt[1]), 0.0)
            d = np.rint(tip - centre).astype(int)
            _paste_max(shadow, fp, rend.y0 + d[1], rend.x0 + d[0], 1.0 - 0.25 * frac)
        _paste_max(contact, fp, rend.y0, rend.x0)
        shift = 0.4 * top * fx / float(np.mean(rend.depth[rend.mask]))
        dx, dy = int(round(shift * geo.ir_shift[0])), int(round(shift * geo.ir_shift[1]))
        _paste_max(ir, rend.mask.astype(np.float32), rend.y0 + dy, rend.x0 + dx)

    sigma = max(0.7, 0.006 * fx)
    shadow = cv2.GaussianBlur(shadow, (0, 0), sigma)
    contact = cv2.GaussianBlur(contact, (0, 0), 2.5 * sigma)
    background = label == 0
    darken = np.where(background, np.clip(1.0 - 0.45 * shadow - 0.3 * contact, 0.35, 1.0), 1.0)

    region = label.astype(np.int16)
    region[~geo.table & background] = -1
    n = _normals(geo, depth, region)
    light = geo.light.astype(np.float32)
    diffuse = np.clip(n @ light, 0.0, 1.0)
    half = geo.view + light
    half /= np.sqrt(np.sum(half * half, axis=-1, keepdims=True))
    spec = gloss * np.clip(np.sum(n * half, axis=-1), 0.0, 1.0) ** 30 * darken
    exposure = (rng.uniform(0.92, 1.08) * (1.0 + rng.uniform(-0.03, 0.03, 3))).astype(np.float32)
    light_level = (0.42 + 0.62 * diffuse) * darken
    rgb = (albedo * light_level[..., None] + spec[..., None]) * exposure * geo.vignette[..., None]
    rgb = cv2.GaussianBlur(rgb, (0, 0), max(0.5, W / 1280.0))
    noise = rng.standard_normal((H, W, 3), dtype=np.float32) * np.float32(config.rgb_noise)
    rgb8 = np.clip(np.rint(rgb * 255.0 + noise), 0, 255).astype(np.uint8)
    return rgb8, spec, ir


def _sensor_depth(
    geo: Geometry,
    depth: np.ndarray,
    label: np.ndarray,
    rgb: np.ndarray,
    spec: np.ndarray,
    ir: np.ndarray,
    config: SynthConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Noisy, quantised uint16 millimetre depth (H, W) with a Kinect's invalid (0) pixels."""
    H, W = depth.shape
    sigma = (config.depth_noise_mm / 1000.0) * (depth / 0.75) ** 2
    noisy = depth + rng.standard_normal((H, W)) * sigma
    chance = rng.random((H, W), dtype=np.float32)
    jump = np.zeros((H, W), bool)  # mixed pixels at depth edges
    jx = np.abs(np.diff(depth, axis=1)) > 0.02
    jy = np.abs(np.diff(depth, axis=0)) > 0.02
    jump[:, 1:] |= jx
    jump[:, :-1] |= jx
    jump[1:] |= jy
    jump[:-1] |= jy
    # a smooth random field in [0, 1]: dropouts on dark or shiny surfaces come in patches
    coarse = rng.random((max(2, H // 12), max(2, W // 12)), dtype=np.float32)
    patches = cv2.resize(coarse, (W, H), interpolation=cv2.INTER_LINEAR)
    invalid = geo.invalid_band | (jump & (chance < 0.5))
    invalid |= (ir > 0.5) & (label == 0) & (chance < 0.97)  # the emitter's shadow beside objects
    dark = rgb.astype(np.uint16).sum(axis=-1) < 90  # dark surfaces return little light
    invalid |= dark & (patches < 0.45)
    invalid |= (spec > 0.25) & (patches < 0.75)
    blobs = np.zeros((H, W), np.uint8)
    for _ in range(int(rng.integers(0, config.depth_holes + 1))):
        centre = (int(rng.integers(0, W)), int(rng.integers(0, H)))
        axes = (
            max(1, int(rng.uniform(0.004, 0.02) * W)),
            max(1, int(rng.uniform(0.004, 0.02) * W)),
        )
        cv2.ellipse(blobs, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
    invalid |= (blobs > 0) | (depth > 4.5)  # beyond a Kinect's range
    depth_mm = np.clip(np.rint(noisy * 1000.0), 1, 65535).astype(np.uint16)
    depth_mm[invalid] = 0
    return depth_mm


def frame(
    geo: Geometry, instances: list[Instance], config: SynthConfig, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """Render one frame: rgb, depth (uint16 mm), label (uint8), cls_indexes, poses and rect rows."""
    placed, zbuf, owner = place(geo, instances, config, rng)
    ids = np.array([inst.cls.class_id for inst in instances], np.int32)
    label = np.where(owner >= 0, ids[np.maximum(owner, 0)] + 1, 0).astype(np.uint8)
    depth = np.where(owner >= 0, zbuf, geo.bg_depth)
    rgb, spec, ir = _shade(geo, instances, placed, owner, label, depth, config, rng)
    depth_mm = _sensor_depth(geo, depth, label, rgb, spec, ir, config, rng)
    poses, rows = [], []
    heights = (
        analytic.scene_height_map(instances, placed) if config.grasp_labels == "analytic" else None
    )
    for p in placed:
        inst = instances[p.index]
        c, s = math.cos(p.phi), math.sin(p.phi)
        rot = geo.R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        t = geo.P0 + geo.R @ np.array([p.u0, p.v0, inst.shape.h_max / 2])
        poses.append(np.concatenate([rot, t[:, None]], axis=1))
        if heights is None:
            rows.append(grasp_rows(geo, inst, p, label, config))
        else:
            rows.append(analytic.frame_rows(geo, inst, p, label, heights))
    return {
        "rgb": rgb,
        "depth": depth_mm,
        "label": label,
        "cls_indexes": np.array([[instances[p.index].cls.class_id + 1 for p in placed]], np.int64),
        "poses": np.stack(poses, axis=2).astype(np.float64),
        "rect": np.concatenate(rows).astype(np.float32),
    }
