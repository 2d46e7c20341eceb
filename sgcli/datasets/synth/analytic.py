"""Grasp labels by analysis (``SynthConfig.grasp_labels = "analytic"``), not by family.

Top-down parallel-jaw grasps on the height-field objects of :mod:`~sgcli.datasets.synth.shapes`,
labelled the way GraspNet-1Billion labels its grasps: by the smallest friction
coefficient that closes them, with a gripper model (:class:`Gripper`) that must not
collide. The rules, in order:

1. **Candidates** (:func:`analyse`, once per object, alone, in its local frame).
   Closing directions every ``ANGLE_STEP`` (15 degrees, 0-165: a grasp and its half
   turn are one); for each, closing lines ``LINE_STEP`` (5 mm) apart and centres on
   them every ``CENTRE_STEP`` (2 mm, so 3 mm rims are hit): a grid over the footprint.
2. **Grasp height.** The fingertips go ``insertion`` (2 cm) below the object's height
   h(c) at the centre, at most half of it: z = h(c) - min(insertion, h(c) / 2). The
   fingers close at that height on the slice {h >= z} of the object.
3. **Contacts.** The solid run of the slice along the closing line through the centre;
   its two ends (to 0.01 mm) are the contacts, the grasp is re-centred at their
   midpoint. Of the grasps of one closing line whose midpoints round to the same
   ``DISTINCT`` (5 mm) step along it (the same run seen from several centres, or
   at several heights) the best is kept: the lowest mu, then the highest. The object's width is the contacts' distance; the opening is the width +
   ``clearance`` (1 cm, 5 mm beside each contact) and at most the ``stroke`` (8 cm).
   A centre over a cup's or a bowl's cavity takes the floor's height, so its
   fingers reach down beside the floor: an enveloping grasp that the palm (on the
   rim) or the stroke rules out unless the vessel is low and narrow.
4. **Normals.** The outward surface normal at a contact comes from the run ends of
   the neighbouring closing lines ``NORMAL_STEP`` (1 mm) to either side and at 1 mm
   above and below: if the contact moves along the closing direction e by dt/ds per
   metre sideways (s) and dt/dz per metre up (k), the normal is parallel to
   e - (dt/ds) s - (dt/dz) k, so its angle alpha to the closing line has
   tan(alpha) = hypot(dt/ds, dt/dz). A contact whose neighbours leave the object on
   both sides (a corner) is dropped.
5. **Friction** (GraspNet's label rule; graspnetAPI's dex-net ``force_closure``): a grasp
   closes with friction coefficient mu when both contact angles are at most atan(mu);
   its mu is the smallest of 0.1, 0.2, ... 1.0 that closes it and its score is
   1.1 - mu (graspnetAPI: ``scores = 1.1 - fric_coefs``). None closes: dropped.
6. **Collisions** (:class:`Gripper`). A finger collides where anything rises above its
   fingertips (height > z) inside its footprint, the palm where anything reaches its
   underside (height > z + ``finger_length``) inside its footprint, and the fingertips
   may not be below the table (z <= 0). Against the object itself (in :func:`analyse`)
   the fingers stand at the open position, 5 mm outside the contacts, as GraspNet
   checks its opened gripper against the object: the pads are points at the contacts
   (a flat pad inside a curved rim touches it first at the pad's edges; that is a
   contact, not a collision). Against the other objects (per frame, in
   :func:`frame_rows`, through the scene's height map of the other objects,
   :class:`HeightMap`, 1 mm cells) a finger's footprint is swept from the open
   position in to the contact: nothing may stand in the gap it closes.
7. **Rect rows** (:func:`frame_rows`), as GraspNet turns top-down grasps into
   rectangles: the centre, the jaws at +-opening / 2 along the closing line and the
   finger depth across it (GraspNet's 2 cm ``height``), all at the grasp height z,
   projected to pixels; a row is kept when its centre pixel is on the object's
   visible label (what is labelled can be seen). Rows go through
   ``rectangles.to_graspnet`` with score 1.1 - mu and the class id, as the family
   rows do.

The approach is along the table's normal, not the camera's axis (the table is tilted
12-28 degrees to it): a rect row is the image of a grasp from straight above the
table, as the family rows are.

:func:`agreement` compares these labels with the per-family ones (docs/experiments/datasets.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sgcli.datasets.synth.config import SynthConfig
from sgcli.datasets.synth.shapes import Shape, random_shape
from sgcli.structures.rectangles import to_graspnet, wrap_angle

if TYPE_CHECKING:  # objects imports this module
    from sgcli.datasets.synth.geometry import Geometry
    from sgcli.datasets.synth.objects import Instance, Placed

ANGLE_STEP = math.radians(15.0)  #: between closing directions
LINE_STEP = 0.005  #: between parallel closing lines (m)
CENTRE_STEP = 0.002  #: between centres on a closing line (m)
PROFILE_STEP = 0.0005  #: height samples along a closing line, before refining the ends (m)
NORMAL_STEP = 0.001  #: offset of the neighbouring lines that give a contact's normal (m)
MIN_WIDTH = 0.001  #: narrowest solid run a gripper can hold (m)
DISTINCT = 0.005  #: grasps on one line closer than this (midpoints, m) are one: the best is kept
FRICTION = np.round(np.arange(1, 11) * 0.1, 1)  #: GraspNet's friction coefficients
CELL = 0.001  #: height map cell (m)
_REFINE = 12  # bisection steps: a 0.5 mm bracket to 0.1 um, a 6 mm one to 1.5 um


@dataclass(frozen=True)
class Gripper:
    """A Franka-Hand-sized parallel-jaw gripper coming straight down (lengths in m).

    Fingers: boxes ``finger_width`` along the closing line by ``finger_depth`` across it
    (the sizes of GraspNet's collision model of its gripper), reaching
    ``finger_length`` from the fingertips up to the palm (a Franka Hand finger sticks
    out about 4.5 cm). Palm: ``palm_length`` along the closing line by ``palm_depth``
    across, centred on the grasp, its underside ``finger_length`` above the
    fingertips (about the Franka Hand's housing; approximate, not from a datasheet).
    ``stroke``: the widest opening (the Franka Hand's 80 mm). The opening is the
    object's width + ``clearance``; the fingertips go ``insertion`` below the object's
    height at the grasp centre, at most half of it.
    """

    finger_width: float = 0.01
    finger_depth: float = 0.02
    finger_length: float = 0.045
    palm_length: float = 0.20
    palm_depth: float = 0.06
    stroke: float = 0.08
    clearance: float = 0.01
    insertion: float = 0.02


FRANKA = Gripper()


@dataclass
class AnalyticGrasps:
    """Top-down grasps of one object in its local frame (K rows)."""

    centre: np.ndarray  # (K, 2) m, the contacts' midpoint
    angle: np.ndarray  # (K,) rad in [0, pi): the closing direction
    width: np.ndarray  # (K,) m between the contacts
    z: np.ndarray  # (K,) m above the table: the fingertips and the contacts
    mu: np.ndarray  # (K,) the smallest friction coefficient that closes the grasp

    def __len__(self) -> int:
        return len(self.mu)

    @property
    def score(self) -> np.ndarray:
        """GraspNet's score 1.1 - mu, (K,)."""
        return 1.1 - self.mu

    def select(self, keep: np.ndarray) -> AnalyticGrasps:
        return AnalyticGrasps(
            self.centre[keep], self.angle[keep], self.width[keep], self.z[keep], self.mu[keep]
        )


def _bisect(inside, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The boundary between ``inside(lo)`` (True) and ``inside(hi)`` (False), per row."""
    for _ in range(_REFINE):
        mid = 0.5 * (lo + hi)
        ins = inside(mid)
        lo, hi = np.where(ins, mid, lo), np.where(ins, hi, mid)
    return 0.5 * (lo + hi)


def _line_end(
    shape: Shape,
    p: np.ndarray,
    e: np.ndarray,
    z: np.ndarray,
    guess: np.ndarray,
    window: float = 0.003,
) -> np.ndarray:
    """Where the slice {h >= z} ends along p + t e near t = ``guess`` (+-``window``); NaN if not there.

    Args:
        p: (K, 2) points on the lines, e: (K, 2) unit directions, z, guess: (K,) m.
    """

    def inside(t: np.ndarray) -> np.ndarray:
        return shape.height(p[:, 0] + t * e[:, 0], p[:, 1] + t * e[:, 1]) >= z

    lo, hi = guess - window, guess + window
    ok = inside(lo) & ~inside(hi)
    return np.where(ok, _bisect(inside, lo, hi), np.nan)


def _candidates(shape: Shape, gripper: Gripper) -> dict[str, np.ndarray]:
    """Rules 1-3: distinct (line, run, height) grasps with their contacts' distances."""
    n_s = int(math.floor(shape.radius / LINE_STEP))
    offsets = np.arange(-n_s, n_s + 1) * LINE_STEP  # (S,) lines, one through the origin
    n_t = int(math.ceil(1.2 * shape.radius / PROFILE_STEP))
    t = np.arange(-n_t, n_t + 1) * PROFILE_STEP  # (T,) along each line, t[n_t] = 0
    every = int(round(CENTRE_STEP / PROFILE_STEP))
    t_index = np.arange(len(t))
    centre_idx = t_index[(t_index - n_t) % every == 0]
    angles = np.arange(0.0, math.pi - 1e-9, ANGLE_STEP)  # (A,)
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("a", "s", "lo", "hi", "z")}
    for a in angles:
        e, n = np.array([math.cos(a), math.sin(a)]), np.array([-math.sin(a), math.cos(a)])
        px = offsets[:, None] * n[0] + t[None] * e[0]
        py = offsets[:, None] * n[1] + t[None] * e[1]
        profile = shape.height(px, py)  # (S, T)
        line, ci = np.nonzero(profile[:, centre_idx] > 0.0)
        ci = centre_idx[ci]
        hc = profile[line, ci]
        z = hc - np.minimum(gripper.insertion, hc / 2)
        solid = profile[line] >= z[:, None]  # (K, T): the slice along each centre's line
        right = np.where(~solid & (t_index > ci[:, None]), t_index, len(t)).min(axis=1)
        left = np.where(~solid & (t_index < ci[:, None]), t_index, -1).max(axis=1)
        ok = (right < len(t)) & (left >= 0)
        # one candidate per line, run and height (5 mm bins): centres on one run are one
        # grasp, the highest of a bin taken (np.unique keeps the first of each key)
        by_height = np.flatnonzero(ok)[np.argsort(-z[ok], kind="stable")]
        key = np.stack([line, left, right, np.rint(z / 0.005).astype(np.int64)], axis=1)
        _, first = np.unique(key[by_height], axis=0, return_index=True)
        pick = np.sort(by_height[first])
        out["a"].append(np.full(len(pick), a))
        out["s"].append(offsets[line[pick]])
        out["lo"].append(t[left[pick]])  # last sample outside on the low side
        out["hi"].append(t[right[pick]])  # first sample outside on the high side
        out["z"].append(z[pick])
    return {k: np.concatenate(v) for k, v in out.items()}


def _slope(t_minus: np.ndarray, t_0: np.ndarray, t_plus: np.ndarray, step: float) -> np.ndarray:
    """dt per metre from ends at -step, 0, +step (NaN = off the object): central, else one-sided."""
    central = (t_plus - t_minus) / (2 * step)
    up = (t_plus - t_0) / step
    down = (t_0 - t_minus) / step
    return np.where(np.isfinite(central), central, np.where(np.isfinite(up), up, down))


def analyse(shape: Shape, gripper: Gripper = FRANKA) -> AnalyticGrasps:
    """The grasps of ``shape`` alone on the table that close (mu <= 1) and collide with nothing.

    Rules 1-6 of the module's docstring, except the other objects (per frame).
    """
    c = _candidates(shape, gripper)
    a, s, z = c["a"], c["s"], c["z"]
    e = np.stack([np.cos(a), np.sin(a)], axis=1)
    n = np.stack([-np.sin(a), np.cos(a)], axis=1)
    base = s[:, None] * n  # the point t = 0 of each line

    def inside(t: np.ndarray) -> np.ndarray:
        return shape.height(base[:, 0] + t * e[:, 0], base[:, 1] + t * e[:, 1]) >= z

    # rule 3: the run's ends between the profile's last sample inside and first outside
    hi = _bisect(inside, c["hi"] - PROFILE_STEP, c["hi"])
    lo = -_bisect(lambda t: inside(-t), -(c["lo"] + PROFILE_STEP), -c["lo"])  # t -> -t
    width = hi - lo
    keep = (width >= MIN_WIDTH) & (width + gripper.clearance <= gripper.stroke + 1e-9)
    a, s, z, e, n, base, lo, hi, width = (v[keep] for v in (a, s, z, e, n, base, lo, hi, width))

    # rule 4: each contact's normal from its neighbours across (ds) and above / below (dz)
    tan_alpha = []
    for end, sign in ((hi, 1.0), (lo, -1.0)):
        d = sign * e
        ends = {}
        for name, ds, dz in (("s-", -1, 0), ("s+", 1, 0), ("z-", 0, -1), ("z+", 0, 1)):
            p = base + (ds * NORMAL_STEP) * n
            ends[name] = sign * _line_end(shape, p, d, z + dz * NORMAL_STEP, sign * end)
        t_s = _slope(ends["s-"], end, ends["s+"], NORMAL_STEP)
        t_z = _slope(ends["z-"], end, ends["z+"], NORMAL_STEP)
        tan_alpha.append(np.hypot(t_s, t_z))  # NaN: both neighbours off the object
    worst = np.fmax(tan_alpha[0], tan_alpha[1])
    worst = np.where(np.isnan(tan_alpha[0]) | np.isnan(tan_alpha[1]), np.inf, worst)
    # rule 5: the smallest mu in 0.1..1.0 with tan(alpha) <= mu at both contacts
    k = np.searchsorted(FRICTION, worst - 1e-9, side="left")
    closes = k < len(FRICTION)
    mu = FRICTION[np.minimum(k, len(FRICTION) - 1)]
    mid = 0.5 * (lo + hi)
    grasps = AnalyticGrasps(base + mid[:, None] * e, a, width, z, mu)
    # rule 6, the object itself and the table
    ok = closes & (z > 0.0)
    ok[ok] = ~self_collision(shape, grasps.select(ok), gripper)
    # one grasp per line and 5 mm along it: the best (lowest mu, then highest) of its heights
    key = np.stack(
        [np.rint(a / ANGLE_STEP), np.rint(s / LINE_STEP), np.rint(mid / DISTINCT)], axis=1
    ).astype(np.int64)[ok]
    order = np.lexsort((-z[ok], mu[ok], key[:, 2], key[:, 1], key[:, 0]))
    first = np.ones(len(order), bool)
    first[1:] = np.any(np.diff(key[order], axis=0) != 0, axis=1)
    return grasps.select(np.flatnonzero(ok)[np.sort(order[first])])


def _footprints(
    centre: np.ndarray, angle: np.ndarray, width: np.ndarray, gripper: Gripper, start: float
) -> tuple[np.ndarray, np.ndarray]:
    """Sample points (m) of the fingers' footprints (K, F, 2) and of the palm's (K, P, 2).

    A finger covers from ``start`` past its contact out to its outer face at the open
    position (clearance / 2 + finger_width), over its depth across the closing line:
    ``start`` = clearance / 2 is the finger at the open position, 0 its sweep in to
    the contact. Finger samples are at most 1.7 mm apart along the line and 2.5 mm
    across it, the palm's 5 mm.
    """
    e = np.stack([np.cos(angle), np.sin(angle)], axis=1)[:, None]
    n = np.stack([-np.sin(angle), np.cos(angle)], axis=1)[:, None]
    out_ = np.linspace(start, gripper.clearance / 2 + gripper.finger_width, 10)
    across = np.linspace(-gripper.finger_depth / 2, gripper.finger_depth / 2, 9)
    grid_t, grid_s = (g.ravel() for g in np.meshgrid(out_, across))
    half = width[:, None] / 2
    fingers = np.concatenate(
        [
            centre[:, None] + (half + grid_t)[..., None] * e + grid_s[None, :, None] * n,
            centre[:, None] - (half + grid_t)[..., None] * e + grid_s[None, :, None] * n,
        ],
        axis=1,
    )
    palm_t = np.linspace(-gripper.palm_length / 2, gripper.palm_length / 2, 41)
    palm_s = np.linspace(-gripper.palm_depth / 2, gripper.palm_depth / 2, 13)
    pt, ps = (g.ravel() for g in np.meshgrid(palm_t, palm_s))
    palm = centre[:, None] + pt[None, :, None] * e + ps[None, :, None] * n
    return fingers, palm


def self_collision(shape: Shape, grasps: AnalyticGrasps, gripper: Gripper = FRANKA) -> np.ndarray:
    """(K,) bool: a finger at the open position or the palm meets the object itself (rule 6)."""
    fingers, palm = _footprints(
        grasps.centre, grasps.angle, grasps.width, gripper, gripper.clearance / 2
    )
    z = grasps.z[:, None]
    hit = np.any(shape.height(fingers[..., 0], fingers[..., 1]) > z, axis=1)
    high = shape.h_max > grasps.z + gripper.finger_length  # only then can the palm meet it
    if np.any(high):
        h = shape.height(palm[high, :, 0], palm[high, :, 1])
        hit[high] |= np.any(h > z[high] + gripper.finger_length, axis=1)
    return hit


@dataclass
class HeightMap:
    """The scene's height (m) over the table on ``CELL`` cells, and whose it is.

    ``top`` is the highest object's height per cell (0 = table), ``owner`` its
    placement index (-1 = none) and ``second`` the next highest object's height, so
    the height map of the others of object i is ``top`` where i is not the owner and
    ``second`` where it is.
    """

    u0: float
    v0: float
    top: np.ndarray  # (H, W) float32
    second: np.ndarray  # (H, W) float32
    owner: np.ndarray  # (H, W) int32

    @classmethod
    def of_scene(cls, instances: list[Instance], placed: list[Placed], margin: float) -> HeightMap:
        """Rasterise every placed object's height field, ``margin`` (m) around them all."""
        boxes = np.array(
            [[p.u0, p.v0, instances[p.index].shape.radius] for p in placed], dtype=np.float64
        ).reshape(-1, 3)
        u0 = float((boxes[:, 0] - boxes[:, 2]).min()) - margin
        v0 = float((boxes[:, 1] - boxes[:, 2]).min()) - margin
        W = int(math.ceil((float((boxes[:, 0] + boxes[:, 2]).max()) + margin - u0) / CELL)) + 1
        H = int(math.ceil((float((boxes[:, 1] + boxes[:, 2]).max()) + margin - v0) / CELL)) + 1
        top = np.zeros((H, W), np.float32)
        second = np.zeros((H, W), np.float32)
        owner = np.full((H, W), -1, np.int32)
        for p in placed:
            shape = instances[p.index].shape
            r = shape.radius
            i0, i1 = int((p.v0 - r - v0) / CELL), int(math.ceil((p.v0 + r - v0) / CELL)) + 1
            j0, j1 = int((p.u0 - r - u0) / CELL), int(math.ceil((p.u0 + r - u0) / CELL)) + 1
            vv, uu = np.meshgrid(
                v0 + CELL * np.arange(i0, i1), u0 + CELL * np.arange(j0, j1), indexing="ij"
            )
            c, sn = math.cos(p.phi), math.sin(p.phi)
            du, dv = uu - p.u0, vv - p.v0
            h = np.maximum(shape.height(c * du + sn * dv, -sn * du + c * dv), 0.0).astype(
                np.float32
            )
            sl = (slice(i0, i1), slice(j0, j1))
            t, s2, o = top[sl], second[sl], owner[sl]
            higher = h > t
            s2[:] = np.where(higher, t, np.maximum(s2, h))
            o[:] = np.where(higher, p.index, o)
            t[:] = np.maximum(t, h)
        return cls(u0, v0, top, second, owner)

    def others(self, index: int, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Height (m) of the objects other than placement ``index`` at table points (u, v).

        The highest of the 2 x 2 cells round each point (a thin wall is not missed
        between cells); 0 (the table) off the map.
        """
        H, W = self.top.shape
        fi = (np.asarray(v) - self.v0) / CELL
        fj = (np.asarray(u) - self.u0) / CELL
        out = np.zeros(np.shape(fi), np.float32)
        for di in (0, 1):
            for dj in (0, 1):
                i = np.floor(fi).astype(np.int64) + di
                j = np.floor(fj).astype(np.int64) + dj
                on = (i >= 0) & (i < H) & (j >= 0) & (j < W)
                ic, jc = np.clip(i, 0, H - 1), np.clip(j, 0, W - 1)
                h = np.where(self.owner[ic, jc] == index, self.second[ic, jc], self.top[ic, jc])
                out = np.maximum(out, np.where(on, h, 0.0))
        return out


def scene_height_map(
    instances: list[Instance], placed: list[Placed], gripper: Gripper = FRANKA
) -> HeightMap:
    """The height map a frame's grasps are checked against (reaching past every palm)."""
    margin = 0.5 * math.hypot(gripper.palm_length, gripper.palm_depth) + CELL
    return HeightMap.of_scene(instances, placed, margin)


def neighbour_collision(
    grasps: AnalyticGrasps, placed: Placed, heights: HeightMap, gripper: Gripper = FRANKA
) -> np.ndarray:
    """(K,) bool: a finger's sweep or the palm of a grasp of ``placed`` meets another object (rule 6)."""
    fingers, palm = _footprints(grasps.centre, grasps.angle, grasps.width, gripper, 0.0)
    c, s = math.cos(placed.phi), math.sin(placed.phi)

    def others(points: np.ndarray) -> np.ndarray:
        u = placed.u0 + c * points[..., 0] - s * points[..., 1]
        v = placed.v0 + s * points[..., 0] + c * points[..., 1]
        return heights.others(placed.index, u, v)

    z = grasps.z[:, None]
    return np.any(others(fingers) > z, axis=1) | np.any(
        others(palm) > z + gripper.finger_length, axis=1
    )


def frame_rows(
    geo: Geometry,
    inst: Instance,
    p: Placed,
    label: np.ndarray,
    heights: HeightMap,
    gripper: Gripper = FRANKA,
) -> np.ndarray:
    """GraspNet rect rows (N, 7) of one placed object's analytic grasps (rules 6 and 7)."""
    g = inst.analytic
    if g is None or len(g) == 0:
        return np.zeros((0, 7), np.float32)
    g = g.select(~neighbour_collision(g, p, heights, gripper))
    c, s = math.cos(p.phi), math.sin(p.phi)
    gu = p.u0 + c * g.centre[:, 0] - s * g.centre[:, 1]
    gv = p.v0 + s * g.centre[:, 0] + c * g.centre[:, 1]
    ga = g.angle + p.phi
    eu, ev = np.cos(ga), np.sin(ga)
    half = (g.width + gripper.clearance) / 2
    depth = gripper.finger_depth / 2
    centre = geo.to_pixels(gu, gv, g.z)
    vec = geo.to_pixels(gu + half * eu, gv + half * ev, g.z) - geo.to_pixels(
        gu - half * eu, gv - half * ev, g.z
    )
    jaw = geo.to_pixels(gu - depth * ev, gv + depth * eu, g.z) - geo.to_pixels(
        gu + depth * ev, gv - depth * eu, g.z
    )
    w_px = np.hypot(vec[:, 0], vec[:, 1])
    h_px = np.hypot(jaw[:, 0], jaw[:, 1])
    theta = wrap_angle(np.arctan2(-vec[:, 1], vec[:, 0]))
    H, W = label.shape
    ix, iy = np.rint(centre[:, 0]).astype(int), np.rint(centre[:, 1]).astype(int)
    inside = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
    seen = np.zeros(len(ix), bool)
    seen[inside] = label[iy[inside], ix[inside]] == inst.cls.class_id + 1
    rects = np.stack([centre[:, 0], centre[:, 1], theta, w_px, h_px], axis=1)[seen]
    return to_graspnet(rects, g.score[seen], np.full(int(seen.sum()), inst.cls.class_id))


def family_labels(shape: Shape, config: SynthConfig) -> tuple[np.ndarray, np.ndarray]:
    """The per-family labels of ``shape`` as ``make_instance`` keeps them: centres (K, 2) m, angles (K,)."""
    centres, angles, _, _ = shape.grasp_candidates()
    width = shape.extent_along(centres, angles) + config.grasp_margin
    keep = (width > config.grasp_margin) & (width <= config.max_opening)
    return centres[keep], angles[keep]


def _near(
    c1: np.ndarray, a1: np.ndarray, c2: np.ndarray, a2: np.ndarray, dist: float, angle: float
) -> np.ndarray:
    """(K1, K2) bool: grasp j of set 2 lies within ``dist`` (m) and ``angle`` (rad) of grasp i of set 1.

    Centres (K, 2) m, angles (K,) rad compared mod pi.
    """
    d = np.hypot(c1[:, None, 0] - c2[None, :, 0], c1[:, None, 1] - c2[None, :, 1])
    da = np.abs(wrap_angle(a1[:, None] - a2[None, :]))
    return (d <= dist) & (da <= angle + 1e-9)


def agreement(
    families: tuple[str, ...],
    shapes_per_family: int = 20,
    seed: int = 0,
    config: SynthConfig | None = None,
    dist: float = 0.005,
    angle_deg: float = 15.0,
    gripper: Gripper = FRANKA,
) -> list[dict]:
    """How many per-family labels the analysis keeps, and what it adds, per family.

    Shapes are drawn as classes draw them (``random_shape``), scaled as scene instances
    are (+-``size_jitter``), each alone on the table. A family label is *kept* when an
    analytic grasp lies within ``dist`` of its centre and ``angle_deg`` of its angle
    (mod 180 degrees); an analytic grasp is *added* when no family label lies that near.

    Returns:
        one dict per family: ``family``, ``shapes``, ``family_labels``, ``kept``,
        ``kept_mu`` (median over kept labels of the lowest mu of the analytic grasps
        near them), ``analytic``, ``added``, ``mu_0.1`` (analytic grasps with
        mu = 0.1) and ``opening_cm`` (median analytic opening).
    """
    config = config or SynthConfig()
    rng = np.random.default_rng(seed)
    rows = []
    for family in families:
        old_n = new_n = added = low_mu = 0
        kept_mu, openings = [], []
        for _ in range(shapes_per_family):
            shape = random_shape(family, rng, config)
            shape = shape.scaled(1.0 + rng.uniform(-config.size_jitter, config.size_jitter))
            oc, oa = family_labels(shape, config)
            g = analyse(shape, gripper)
            near = _near(oc, oa, g.centre, g.angle, dist, math.radians(angle_deg))  # (old, new)
            old_n += len(oc)
            new_n += len(g)
            best = np.where(near, g.mu[None, :], np.inf).min(axis=1, initial=np.inf)
            kept_mu.append(best[np.isfinite(best)])
            added += int((~near.any(axis=0)).sum())
            low_mu += int(np.sum(g.mu < 0.15))
            openings.append(g.width + gripper.clearance)
        kept = np.concatenate(kept_mu)
        opening = np.concatenate(openings)
        rows.append(
            {
                "family": family,
                "shapes": shapes_per_family,
                "family_labels": old_n,
                "kept": len(kept),
                "kept_mu": float(np.median(kept)) if len(kept) else float("nan"),
                "analytic": new_n,
                "added": added,
                "mu_0.1": low_mu,
                "opening_cm": float(np.median(opening) * 100) if len(opening) else float("nan"),
            }
        )
    return rows
