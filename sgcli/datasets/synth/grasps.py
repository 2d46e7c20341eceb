"""Grasp rows: the GraspNet ``rect`` rows (N, 7) of a placed object (:func:`grasp_rows`).

The object's grasp candidates, moved to its table pose, opened until both jaws
clear the object as the camera sees it (:func:`_outline_reach`) plus
``jaw_clearance_m``, and projected to pixels; kept where their centre pixel is on
the object's visible label, the opening fits ``max_opening`` and neither jaw lands
on another object.

Why the camera's view: a ``rect`` grasp is planar in the image, the gripper
approaching along the viewing direction, so each jaw comes down beside the
object's silhouette, not beside its footprint. Seen from a tilted camera, a tall
object's side wall and top reach past its footprint (towards the camera, or away
from it as the top leans over), so an opening of footprint + margin still puts a
jaw end on the object's own pixels in about 60 % of the grasps.
"""

from __future__ import annotations

import math

import numpy as np

from sgcli.datasets.synth.config import SynthConfig
from sgcli.datasets.synth.geometry import Geometry
from sgcli.datasets.synth.objects import Instance, Placed
from sgcli.structures.rectangles import to_graspnet, wrap_angle

#: Step (m) along the opening direction when finding where the jaws clear the object.
REACH_STEP = 0.001


def _camera_in_table(geo: Geometry) -> np.ndarray:
    """The camera centre in table coordinates (u, v, h) (m)."""
    return -geo.R.T @ geo.P0


def _hits(
    geo: Geometry, inst: Instance, p: Placed, u: np.ndarray, v: np.ndarray, h: np.ndarray
) -> np.ndarray:
    """Whether the camera ray through each table point (u, v, h) meets the object (alone).

    The ray is sampled at the heights ``_render`` casts (2 mm apart from the top to
    the table), so a hit here is a pixel of the object's unoccluded silhouette.
    """
    shape = inst.shape
    top = shape.h_max
    cam = _camera_in_table(geo)
    n_steps = max(8, int(math.ceil(top / 0.002)) + 1)
    c, sn = math.cos(p.phi), math.sin(p.phi)
    out_shape = np.broadcast_shapes(np.shape(u), np.shape(v), np.shape(h))
    u, v, h = (np.broadcast_to(a, out_shape).ravel() for a in (u, v, h))

    def ray_at(s: float) -> tuple[np.ndarray, np.ndarray]:
        """The rays at height s, relative to the object's origin: cam + k (point - cam)."""
        k = (cam[2] - s) / (cam[2] - h)
        return cam[0] + k * (u - cam[0]) - p.u0, cam[1] + k * (v - cam[1]) - p.v0

    # Only rays passing within the footprint's radius of the object's origin can hit:
    # the nearest point of each ray's segment from the table to the top.
    a_u, a_v = ray_at(0.0)
    b_u, b_v = ray_at(top)
    d_u, d_v = b_u - a_u, b_v - a_v
    f = np.clip(-(a_u * d_u + a_v * d_v) / np.maximum(d_u * d_u + d_v * d_v, 1e-18), 0.0, 1.0)
    near = np.hypot(a_u + f * d_u, a_v + f * d_v) <= shape.radius + 1e-6
    u, v, h = u[near], v[near], h[near]
    hit_near = np.zeros(len(u), bool)
    for s in np.linspace(top, 0.0, n_steps):
        du, dv = ray_at(s)
        hit_near |= shape.height(c * du + sn * dv, -sn * du + c * dv) >= s
    hit = np.zeros(near.shape, bool)
    hit[near] = hit_near
    return hit.reshape(out_shape)


def _outline_reach(
    geo: Geometry,
    inst: Instance,
    p: Placed,
    gx: np.ndarray,
    gy: np.ndarray,
    ga: np.ndarray,
    reach: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Where each grasp's jaws clear the object as the camera sees it.

    Jaw points are sampled every ``REACH_STEP`` from the grasp centre along the
    opening direction, on both sides, in the grasp's plane (its height above the
    table) up to ``reach``.

    Returns:
        the distance (m) from the centre to the first sample whose viewing ray
        misses the object, per side (K, 2) (``reach`` + one step where none does),
        and the hit samples (K, 2, T) bool with the distances ``REACH_STEP * arange(T)``.
    """
    t = np.arange(0.0, reach + REACH_STEP, REACH_STEP)
    sides = np.array([1.0, -1.0])[None, :, None] * t[None, None, :]  # (1, 2, T)
    ju = gx[:, None, None] + sides * np.cos(ga)[:, None, None]
    jv = gy[:, None, None] + sides * np.sin(ga)[:, None, None]
    jh = np.broadcast_to(inst.g_height[:, None, None], ju.shape)
    hit = _hits(geo, inst, p, ju, jv, jh)
    first_miss = np.where(~hit, np.arange(len(t)), len(t)).min(axis=2)
    return first_miss * REACH_STEP, hit


def grasp_rows(
    geo: Geometry, inst: Instance, p: Placed, label: np.ndarray, config: SynthConfig
) -> np.ndarray:
    """GraspNet rect rows (N, 7) of one placed object whose centre pixel is on its label.

    Each grasp keeps its centre, angle and score; its opening is the wider of the
    footprint's extent + ``grasp_margin`` and twice the farther jaw's reach to the
    object's outline as the camera sees it, plus ``jaw_clearance_m`` on each side
    (the jaws are symmetric about the centre, as GraspNet's ``open`` point implies).
    Dropped: openings wider than ``max_opening``, jaws whose clearance still meets
    the object (a concave shape), and jaws on another object's label.
    """
    H, W = label.shape
    own = inst.cls.class_id + 1
    c, s = math.cos(p.phi), math.sin(p.phi)
    gx = p.u0 + c * inst.g_centre[:, 0] - s * inst.g_centre[:, 1]
    gy = p.v0 + s * inst.g_centre[:, 0] + c * inst.g_centre[:, 1]
    ga = inst.g_angle + p.phi
    clearance = config.jaw_clearance_m
    reach, hit = _outline_reach(
        geo, inst, p, gx, gy, ga, config.max_opening / 2 + clearance + REACH_STEP
    )
    half_w = np.maximum(inst.g_width / 2, reach.max(axis=1) + clearance)
    # the jaw and its clearance on either side of it must be clear of the object
    t = REACH_STEP * np.arange(hit.shape[2])
    near = np.abs(t[None, :] - half_w[:, None]) <= clearance + 1e-9  # (K, T)
    clear = ~np.any(hit & near[:, None, :], axis=(1, 2))
    ok = clear & (2 * half_w <= config.max_opening + 1e-9)

    centre = geo.to_pixels(gx, gy, inst.g_height)
    jaw_a = geo.to_pixels(gx + half_w * np.cos(ga), gy + half_w * np.sin(ga), inst.g_height)
    jaw_b = geo.to_pixels(gx - half_w * np.cos(ga), gy - half_w * np.sin(ga), inst.g_height)
    vec = jaw_a - jaw_b
    w_px = np.hypot(vec[:, 0], vec[:, 1])
    theta = wrap_angle(np.arctan2(-vec[:, 1], vec[:, 0]))
    # GraspNet's jaws are centre +- w/2 along the opening (perspective makes the projected
    # jaws a fraction of a pixel asymmetric): the centre on the object's visible label,
    # each jaw on no other object's
    half_vec = vec / 2
    for point, wanted in ((centre, True), (centre + half_vec, False), (centre - half_vec, False)):
        ix, iy = np.rint(point[:, 0]).astype(int), np.rint(point[:, 1]).astype(int)
        inside = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
        lab = np.zeros(len(ix), np.int64)
        lab[inside] = label[iy[inside], ix[inside]]
        ok &= (lab == own) if wanted else ((lab == 0) | (lab == own))
    rects = np.stack([centre[:, 0], centre[:, 1], theta, w_px, config.jaw_ratio * w_px], axis=1)
    return to_graspnet(rects[ok], inst.g_score[ok], np.full(int(ok.sum()), inst.cls.class_id))
