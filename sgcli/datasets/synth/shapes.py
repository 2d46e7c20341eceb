"""The solids objects are made of: :class:`Shape` (height field, footprint, grasp candidates).

Every object is a height field over its footprint, ``Shape.height(x, y)`` (the solid
fills the table up to that height), so rendering, depth and masks need nothing else.
Families with parts (``PART_FAMILIES``: mugs, bottles, tools, T shapes, pans) are the
max of their parts' height fields (:class:`Part`, :func:`_parts`); cups and bowls are
hollow primitives (a rim wall round a cavity with a floor).

Also the size ranges of each shape family and :func:`random_shape`, which draws one
that the gripper can still grasp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from sgcli.datasets.synth.config import SynthConfig


def _bevel(d: np.ndarray, top: float, radius: float) -> np.ndarray:
    """Flat-top height with rounded rim of ``radius``; ``d`` = distance inside the outline, -1 outside."""
    r = max(radius, 1e-6)
    dd = np.minimum(d, r)
    h = top - r + np.sqrt(np.maximum(r * r - (r - dd) ** 2, 0.0))
    return np.where(d >= 0.0, h, -1.0)


#: Families made of parts (their height is the max of the parts'), see :func:`_parts`.
COMPOSITE_FAMILIES = ("mug", "bottle", "tool", "tblock", "pan")
#: Hollow primitives: a rim wall of thickness w round a cavity whose floor is w thick.
HOLLOW_FAMILIES = ("cup", "bowl")
#: The families of objects with parts (``SynthConfig.families`` "parts" and "mixed").
PART_FAMILIES = COMPOSITE_FAMILIES + HOLLOW_FAMILIES


@dataclass(frozen=True)
class Shape:
    """A solid standing on the table, in its local frame (metres, x = long axis).

    ``dims`` by family: box (L, W, H); cylinder (r, H); dome (a, b, c) semi-axes;
    bar (L, r) a lying capsule; prism (s, H) an equilateral triangle of side s;
    ring (r_out, r_in, H); lblock (L, t, H) an L of arm length L and thickness t.

    Objects with parts (every length scales with the shape):
    cup (r, H, w) an open cylinder, wall and floor w thick; bowl (r, H, w) a rim
    wall round an ellipsoidal cavity (floor w thick); mug (r, H, w, Lh, th) a cup
    with a handle Lh long, th thick and 0.8 H high (a handle's loop seen from above
    is a slab); bottle (r, Hb, rn, H) a body of radius r to Hb, a domed shoulder and
    a neck of radius rn to H; tool (L, r, a, b, c) a round handle (a bar of length
    L, radius r) with a head a x b wide (b across the handle) and c high at one
    end; tblock (L, t, H) a T of bar length L and thickness t; pan (r, H, w, Lh, th)
    a shallow cup with a handle Lh long, th thick and 0.9 H high.
    """

    family: str
    dims: tuple[float, ...]

    def scaled(self, k: float) -> Shape:
        return Shape(self.family, tuple(float(d * k) for d in self.dims))

    @cached_property
    def parts(self) -> tuple[Part, ...]:
        """The parts of a composite family (empty for a primitive)."""
        return _parts(self.family, self.dims) if self.family in COMPOSITE_FAMILIES else ()

    @property
    def h_max(self) -> float:
        """Highest point above the table (m)."""
        f, d = self.family, self.dims
        if self.parts:
            return max(part.shape.h_max for part in self.parts)
        if f in HOLLOW_FAMILIES:
            return d[1]
        if f == "cylinder":
            return d[1]
        if f == "bar":
            return 2.0 * d[1]
        return d[2] if f in ("box", "dome", "ring", "lblock") else d[1]

    @property
    def radius(self) -> float:
        """Radius of a circle about the local origin holding the footprint (m)."""
        f, d = self.family, self.dims
        if self.parts:
            return max(math.hypot(q.x, q.y) + q.shape.radius for q in self.parts)
        if f in HOLLOW_FAMILIES:
            return d[0]
        if f == "box":
            return 0.5 * math.hypot(d[0], d[1])
        if f in ("cylinder", "ring"):
            return d[0]
        if f == "dome":
            return max(d[0], d[1])
        if f == "bar":
            return 0.5 * d[0]
        if f == "prism":
            return d[0] / math.sqrt(3.0)
        c = self._lblock_centroid()
        corners = np.array([[0, 0], [d[0], 0], [d[0], d[1]], [0, d[0]], [d[1], d[0]]]) - c
        return float(np.hypot(corners[:, 0], corners[:, 1]).max())

    @property
    def min_extent(self) -> float:
        """Narrowest footprint dimension (m), sets texture periods."""
        f, d = self.family, self.dims
        if f in ("cup", "bowl", "mug", "bottle", "pan"):
            return 2 * d[0]  # the body's (a handle or a neck is a detail of it)
        if f == "tool":
            return 2 * d[1]
        if f == "tblock":
            return d[1]
        return {
            "box": d[1] if len(d) > 1 else d[0],
            "cylinder": 2 * d[0],
            "dome": 2 * min(d[0], d[1]),
            "bar": 2 * d[1],
            "prism": d[0] * math.sqrt(3) / 2,
            "ring": d[0] - d[1],
            "lblock": d[1],
        }[f]

    def _lblock_centroid(self) -> np.ndarray:
        length, t = self.dims[0], self.dims[1]
        area = 2 * length * t - t * t
        c = (length * t * length / 2 + length * t * t / 2 - t * t * t / 2) / area
        return np.array([c, c])

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Surface height above the table (m) at local (x, y) (m); -1 outside the footprint."""
        f, d = self.family, self.dims
        if self.parts:
            out = None
            for q in self.parts:
                h = q.height(x, y)
                out = h if out is None else np.maximum(out, h)
            return out
        if f in HOLLOW_FAMILIES:
            r, top, w = d
            rho = np.hypot(x, y)
            r_in = r - w
            wall = _bevel(np.minimum(r - rho, rho - r_in), top, min(0.0015, 0.25 * w))
            if f == "cup":
                cavity = np.full(np.shape(rho), w)
            else:
                q = np.minimum(rho / r_in, 1.0)
                cavity = top - (top - w) * np.sqrt(np.maximum(1.0 - q * q, 0.0))
            return np.where(rho < r_in, cavity, wall)
        if f == "box":
            length, width, top = d
            dist = np.minimum(length / 2 - np.abs(x), width / 2 - np.abs(y))
            return _bevel(dist, top, min(0.003, 0.3 * top))
        if f == "cylinder":
            r, top = d
            return _bevel(r - np.hypot(x, y), top, min(0.003, 0.3 * top))
        if f == "dome":
            a, b, c = d
            q = 1.0 - (x / a) ** 2 - (y / b) ** 2
            return np.where(q >= 0.0, c * np.sqrt(np.maximum(q, 0.0)), -1.0)
        if f == "bar":
            length, r = d
            dx = np.maximum(np.abs(x) - (length / 2 - r), 0.0)
            d2 = dx * dx + y * y
            return np.where(d2 <= r * r, r + np.sqrt(np.maximum(r * r - d2, 0.0)), -1.0)
        if f == "prism":
            s, top = d
            inradius = s / (2 * math.sqrt(3.0))
            dist = None
            for angle in (-math.pi / 2, math.pi / 6, 5 * math.pi / 6):
                di = inradius - (x * math.cos(angle) + y * math.sin(angle))
                dist = di if dist is None else np.minimum(dist, di)
            return _bevel(dist, top, min(0.003, 0.3 * top))
        if f == "ring":
            r_out, r_in, top = d
            rho = np.hypot(x, y)
            return _bevel(
                np.minimum(rho - r_in, r_out - rho), top, min(0.003, 0.25 * (r_out - r_in))
            )
        if f == "lblock":
            length, t, top = d
            c = self._lblock_centroid()
            xs, ys = x + c[0], y + c[1]
            da = np.minimum(np.minimum(xs, length - xs), np.minimum(ys, t - ys))
            db = np.minimum(np.minimum(xs, t - xs), np.minimum(ys, length - ys))
            return _bevel(np.maximum(da, db), top, min(0.003, 0.3 * top))
        raise ValueError(f"unknown shape family {f!r}")

    def grasp_candidates(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Antipodal grasp candidates in the local frame.

        Returns:
            centres (K, 2) m, opening angles (K,) rad, normalised offset from the
            object's centre (K,) in [0, 1] and angle jitter (K,) rad.
        """
        f, d = self.family, self.dims
        if self.parts:  # the union of the parts' candidates, moved to their poses
            out = [[], [], [], []]
            for q in self.parts:
                centres, angles, offset, jitter = q.shape.grasp_candidates()
                c, s = math.cos(q.phi), math.sin(q.phi)
                moved = np.stack(
                    [q.x + c * centres[:, 0] - s * centres[:, 1],
                     q.y + s * centres[:, 0] + c * centres[:, 1]], axis=1,
                )  # fmt: skip
                for k, a in enumerate((moved, angles + q.phi, offset, jitter)):
                    out[k].append(a)
            return tuple(np.concatenate(a) for a in out)  # type: ignore[return-value]
        deg = math.pi / 180
        rows: list[tuple[float, float, float, float, float]] = []

        def along(half: float, n: int, base_angle: float, jitters, axis: str, penalty: float = 0.0):
            for t in np.linspace(-1.0, 1.0, n):
                for j in jitters:
                    c = (t * half, 0.0) if axis == "x" else (0.0, t * half)
                    rows.append(
                        (c[0], c[1], base_angle + j * deg, min(1.0, penalty + abs(t)), j * deg)
                    )

        def round_(r: float, n_angles: int, offsets) -> None:
            for a in np.linspace(0.0, math.pi, n_angles, endpoint=False):
                for o in offsets:
                    c = (-o * r * math.sin(a), o * r * math.cos(a))
                    rows.append((c[0], c[1], a, abs(o), 0.0))

        if f == "box":
            length, width, _ = d
            along(0.8 * length / 2, 9, math.pi / 2, (-12, -6, 0, 6, 12), "x")
            along(0.6 * width / 2, 5, 0.0, (-6, 0, 6), "y", penalty=0.3)
        elif f in ("cylinder",) + HOLLOW_FAMILIES:  # a cup or a bowl as a whole, like a can
            round_(d[0], 24, (-0.35, 0.0, 0.35))
        elif f == "dome":
            a, b, _ = d
            if a > 1.3 * b:
                along(0.6 * a, 9, math.pi / 2, (-10, -5, 0, 5, 10), "x")
            else:
                round_(min(a, b), 24, (-0.3, 0.0, 0.3))
        elif f == "bar":
            length, r = d
            along(max(length / 2 - r, 0.2 * length), 9, math.pi / 2, (-10, -5, 0, 5, 10), "x")
        elif f == "prism":
            s = d[0]
            for normal in (-math.pi / 2, math.pi / 6, 5 * math.pi / 6):
                tangent = (-math.sin(normal), math.cos(normal))
                for k in np.linspace(-0.4, 0.4, 5):
                    for j in (-8, 0, 8):
                        c = (k * s / 2 * tangent[0], k * s / 2 * tangent[1])
                        rows.append((c[0], c[1], normal + j * deg, abs(k) / 0.4 * 0.6, j * deg))
        elif f == "ring":
            r_mid = 0.5 * (d[0] + d[1])
            for a in np.linspace(0.0, 2 * math.pi, 36, endpoint=False):
                rows.append((r_mid * math.cos(a), r_mid * math.sin(a), a, 0.2, 0.0))
        elif f == "lblock":
            length, t, _ = d
            c = self._lblock_centroid()
            radius = self.radius
            for p in np.linspace(t + 0.15 * (length - t), length - 0.15 * (length - t), 5):
                for j in (-8, 0, 8):
                    for cx, cy, a in ((p, t / 2, math.pi / 2), (t / 2, p, 0.0)):
                        x, y = cx - c[0], cy - c[1]
                        rows.append(
                            (x, y, a + j * deg, min(1.0, math.hypot(x, y) / radius), j * deg)
                        )
        arr = np.asarray(rows, dtype=np.float64).reshape(-1, 5)
        return arr[:, 0:2], arr[:, 2], arr[:, 3], arr[:, 4]

    def extent_along(
        self, centres: np.ndarray, angles: np.ndarray, step: float = 0.0005
    ) -> np.ndarray:
        """Length (m) of the footprint chord through each centre along each angle (0 if outside)."""
        half = 1.5 * self.radius
        t = np.arange(-half, half + step / 2, step)
        i0 = int(np.argmin(np.abs(t)))
        x = centres[:, 0:1] + t[None] * np.cos(angles)[:, None]
        y = centres[:, 1:2] + t[None] * np.sin(angles)[:, None]
        inside = self.height(x, y) >= 0.0
        idx = np.arange(len(t))[None]
        right = np.where(~inside & (idx > i0), idx, len(t)).min(axis=1)
        left = np.where(~inside & (idx < i0), idx, -1).max(axis=1)
        return np.where(inside[:, i0], (right - left - 1) * step, 0.0)


@dataclass(frozen=True)
class Part:
    """One part of a composite: a primitive at (x, y) (m) turned by phi (rad) in the composite's frame."""

    shape: Shape
    x: float
    y: float
    phi: float = 0.0

    def height(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The part's height at the composite's local (x, y) (m); -1 outside it."""
        c, s = math.cos(self.phi), math.sin(self.phi)
        dx, dy = x - self.x, y - self.y
        return self.shape.height(c * dx + s * dy, -s * dx + c * dy)


def _parts(family: str, d: tuple[float, ...]) -> tuple[Part, ...]:
    """The parts of a composite family, about an origin in the middle of its extent."""
    if family in ("mug", "pan"):
        r, top, w, length, t = d
        body = Shape("cup", (r, top, w))
        # the handle starts inside the wall (no seam) and ends ``length`` beyond it
        handle = Shape("box", (length + w, t, (0.8 if family == "mug" else 0.9) * top))
        shift = -length / 2
        return (Part(body, shift, 0.0), Part(handle, shift + r + (length - w) / 2, 0.0))
    if family == "bottle":
        r, h_body, r_neck, top = d
        shoulder = h_body + 0.4 * (r - r_neck)
        return (
            Part(Shape("cylinder", (r, h_body)), 0.0, 0.0),
            Part(Shape("dome", (r, r, shoulder)), 0.0, 0.0),
            Part(Shape("cylinder", (r_neck, top)), 0.0, 0.0),
        )
    if family == "tool":
        length, r, a, b, c = d
        overlap = min(0.005, a / 2)
        x0 = -(length + a - overlap) / 2  # the handle's far end
        return (
            Part(Shape("bar", (length, r)), x0 + length / 2, 0.0),
            # the head: a box b long across the handle (its x turned to the y axis), a wide
            Part(Shape("box", (b, a, c)), x0 + length - overlap + a / 2, 0.0, math.pi / 2),
        )
    if family == "tblock":
        length, t, top = d
        # the stem runs into the bar by t / 2, where the bar is at full height
        return (
            Part(Shape("box", (length, t, top)), 0.0, (length - t) / 2),
            Part(Shape("box", (length - t / 2, t, top)), 0.0, -t / 4, math.pi / 2),
        )
    raise ValueError(f"{family!r} has no parts")


_FAMILY_DIMS = {  # uniform ranges of each dimension, metres (box W and dome b are relative)
    "box": ((0.07, 0.13), (0.035, 0.07), (0.03, 0.09)),
    "cylinder": ((0.022, 0.036), (0.05, 0.12)),
    "dome": ((0.03, 0.05), (0.55, 1.0), (0.025, 0.05)),
    "bar": ((0.09, 0.14), (0.012, 0.02)),
    "prism": ((0.07, 0.11), (0.025, 0.06)),
    "ring": ((0.035, 0.055), (0.45, 0.68), (0.02, 0.05)),
    "lblock": ((0.07, 0.11), (0.022, 0.035), (0.02, 0.05)),
    # objects with parts, all absolute (bottle: H is the neck's length above the shoulder)
    "cup": ((0.03, 0.04), (0.07, 0.11), (0.003, 0.006)),
    "bowl": ((0.05, 0.07), (0.04, 0.07), (0.004, 0.007)),
    "mug": ((0.032, 0.042), (0.07, 0.1), (0.003, 0.006), (0.025, 0.035), (0.008, 0.013)),
    "bottle": ((0.025, 0.035), (0.06, 0.09), (0.009, 0.014), (0.035, 0.05)),
    "tool": ((0.09, 0.14), (0.007, 0.011), (0.02, 0.03), (0.05, 0.08), (0.025, 0.04)),
    "tblock": ((0.07, 0.11), (0.022, 0.035), (0.02, 0.05)),
    "pan": ((0.04, 0.055), (0.025, 0.04), (0.003, 0.005), (0.05, 0.08), (0.012, 0.02)),
}


def random_shape(family: str, rng: np.random.Generator, config: SynthConfig) -> Shape:
    """A shape of ``family`` whose narrowest grasp still fits the gripper at the largest size.

    Objects with parts are not shrunk to fit: their narrow parts (handles, rims,
    necks) are what a gripper takes.
    """
    dims = [float(rng.uniform(lo, hi)) for lo, hi in _FAMILY_DIMS[family]]
    if family in PART_FAMILIES:
        if family == "bottle":  # the neck's top: body, shoulder, then the neck's length
            dims[3] += dims[1] + 0.4 * (dims[0] - dims[2])
        return Shape(family, tuple(dims)).scaled(config.object_scale)
    if family == "box":
        dims[1] = min(dims[1], 0.8 * dims[0])
    elif family in ("dome", "ring"):
        dims[1] *= dims[0]
    shape = Shape(family, tuple(dims)).scaled(config.object_scale)
    # 1.03: box grasps are tilted by up to 12 degrees, which widens them
    widest = 1.03 * shape.min_extent * (1.0 + config.size_jitter)
    room = 0.95 * config.max_opening - config.grasp_margin
    return shape.scaled(room / widest) if widest > room else shape
