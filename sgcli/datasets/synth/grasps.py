"""Grasp rows: the GraspNet ``rect`` rows (N, 7) of a placed object (:func:`grasp_rows`).

The object's grasp candidates, moved to its table pose and projected to pixels, kept
where their centre pixel is on the object's visible label.
"""

from __future__ import annotations

import math

import numpy as np

from sgcli.datasets.synth.config import SynthConfig
from sgcli.datasets.synth.geometry import Geometry
from sgcli.datasets.synth.objects import Instance, Placed
from sgcli.structures.rectangles import to_graspnet, wrap_angle


def grasp_rows(
    geo: Geometry, inst: Instance, p: Placed, label: np.ndarray, config: SynthConfig
) -> np.ndarray:
    """GraspNet rect rows (N, 7) of one placed object whose centre pixel is on its label."""
    H, W = label.shape
    c, s = math.cos(p.phi), math.sin(p.phi)
    gx = p.u0 + c * inst.g_centre[:, 0] - s * inst.g_centre[:, 1]
    gy = p.v0 + s * inst.g_centre[:, 0] + c * inst.g_centre[:, 1]
    ga = inst.g_angle + p.phi
    half_w = inst.g_width / 2
    centre = geo.to_pixels(gx, gy, inst.g_height)
    jaw_a = geo.to_pixels(gx + half_w * np.cos(ga), gy + half_w * np.sin(ga), inst.g_height)
    jaw_b = geo.to_pixels(gx - half_w * np.cos(ga), gy - half_w * np.sin(ga), inst.g_height)
    vec = jaw_a - jaw_b
    w_px = np.hypot(vec[:, 0], vec[:, 1])
    theta = wrap_angle(np.arctan2(-vec[:, 1], vec[:, 0]))
    ix, iy = np.rint(centre[:, 0]).astype(int), np.rint(centre[:, 1]).astype(int)
    inside = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
    ok = np.zeros(len(ix), bool)
    ok[inside] = label[iy[inside], ix[inside]] == inst.cls.class_id + 1
    rects = np.stack([centre[:, 0], centre[:, 1], theta, w_px, config.jaw_ratio * w_px], axis=1)
    return to_graspnet(rects[ok], inst.g_score[ok], np.full(int(ok.sum()), inst.cls.class_id))
