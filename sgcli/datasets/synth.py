"""Procedural RGB-D tabletop scenes written in the exact GraspNet-1B layout.

This is the embedded default dataset: every later stage (the classical RGB-D
segmentator, the handcrafted few-shot embedder, the grasp-quality heads) can
run on it without downloading anything, and the project's GraspNet reader
serves it unchanged (``scenes/scene_%04d/kinect/{rgb,depth,label,meta,rect}``
plus ``object_id_list.txt``, ``splits.json`` and a ``SYNTH.json`` marker).

What a frame shows, and why:

- **Camera and table.** A pinhole camera with the Kinect intrinsics of
  GraspNet-1B scaled to the chosen size looks at a tilted table plane
  0.45-0.65 m away (the real GraspNet Kinect frame in ``shared/realdata`` has
  its table at 0.40-0.56 m), so the table depth varies smoothly across the
  image. The table is wood, cloth (gingham) or laminate, with noise; beyond
  its far edge (and sometimes a side edge) a floor 0.6-0.8 m lower shows,
  farther away and differently coloured.
- **Objects.** Classes are shape families (box, cylinder, dome, bar; and, for
  novel classes only, triangular prism, ring, L-block) with real sizes of about
  3-14 cm, a base colour, a texture pattern (plain, stripes, checker, dots,
  gradient, rings, speckle) and a gloss. Each scene instance is scaled by up to
  +-20 % and tinted. The scene is a height field over the table that is *ray
  cast* from the camera (not just pasted footprints): tall objects lean away
  from the camera, show their side walls and occlude what lies behind them;
  footprints never intersect. Each object keeps at least 60 % of its
  unoccluded silhouette visible, inside the table and the image.
- **Appearance.** Lambert plus specular shading from normals of the rendered
  depth, soft cast and contact shadows, per-frame exposure and white balance,
  vignetting, a slight blur and sensor noise: recognising a class takes its
  colour, shape and texture together, not matching pixel values.
- **Depth.** uint16 millimetres with Gaussian noise growing with distance
  squared, and zeros where a Kinect has none: depth edges, the emitter's
  shadow beside objects, dark or specular spots, random blobs and a ragged
  band at one image side.
- **Labels.** ``label`` holds object id + 1 on visible pixels; ``meta`` the
  visible objects, their poses, the intrinsics and ``factor_depth`` 1000;
  ``rect`` antipodal planar grasps across each object's footprint (across the
  short axis of elongated shapes, through the centre of round ones, across the
  wall of a ring), scored higher near the centre and kept only where their
  centre pixel is on the object's visible label.
- **Splits.** Train classes appear in the first half of the scenes; the test
  scenes mix train ("seen"), "similar" (a train class's shape in another colour
  and texture) and "novel" (a shape family no train class has) classes, each in
  at least two scenes of its split where the scene count allows. ``splits.json``
  defines train / seen / similar / novel and the 4-fold ``10i``.

Everything is drawn from ``numpy.random.default_rng`` seeded with
``[seed, stream, scene, frame]``: the same seed writes identical arrays.
"""

from __future__ import annotations

import colorsys
import json
import math
import re
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from sgcli.datasets.imageio import write_png
from sgcli.datasets.splits import SplitDef, write_split_file
from sgcli.errors import ConfigError
from sgcli.structures.rectangles import to_graspnet, wrap_angle

#: Kinect intrinsics of GraspNet-1B at 1280x720: fx, fy, cx, cy (pixels).
KINECT_1280x720 = (631.55, 631.21, 638.43, 366.50)
MARKER = "SYNTH.json"
CAMERA = "kinect"
MIN_SIDE = 64
MAX_CLASSES = 254  # label png is uint8: object id + 1 <= 255

TRAIN_FAMILIES = ("box", "cylinder", "dome", "bar")
NOVEL_FAMILIES = ("prism", "ring", "lblock")
PATTERNS = ("plain", "stripes", "checker", "dots", "gradient", "rings", "speckle")
TABLE_KINDS = ("wood", "cloth", "laminate")

# seed streams of default_rng([seed, stream, ...])
_CLASSES, _LAYOUT, _SCENE, _FRAME = 1, 2, 3, 4


@dataclass(frozen=True)
class SynthConfig:
    """What to generate. Lengths in metres, angles in degrees."""

    scenes: int = 4
    frames: int = 4
    classes: int = 8
    width: int = 320
    height: int = 240
    seed: int = 0
    min_objects: int = 4  # fewest objects a scene shows (bounded by the classes allowed there)
    max_objects: int = 7  # most objects a scene draws, unless split coverage needs more
    object_cap: int = 10  # hard limit on objects per scene; coverage needing more is refused
    object_scale: float = 1.0  # multiplies every class's dimensions
    size_jitter: float = 0.2  # per-scene instance size variation, +- fraction
    tint: float = 0.03  # per-instance hue shift, +- fraction of the hue circle
    table_distance: tuple[float, float] = (0.45, 0.65)  # camera to table along the optical axis
    table_tilt: tuple[float, float] = (12.0, 28.0)  # angle between table normal and optical axis
    workspace: tuple[float, float] = (0.46, 0.32)  # table region objects are scattered in (u, v)
    min_visible: float = 0.6  # least visible fraction of an object's unoccluded silhouette
    depth_noise_mm: float = 1.5  # depth noise std at 0.75 m, mm (grows with depth squared)
    depth_holes: int = 4  # most random invalid depth blobs per frame
    rgb_noise: float = 2.0  # RGB sensor noise std, 8-bit levels
    grasp_margin: float = 0.01  # added to the object's extent across a grasp
    max_opening: float = 0.10  # widest gripper opening; wider grasps are dropped
    jaw_ratio: float = 0.5  # jaw size h as a fraction of the opening width w


@dataclass
class SynthSummary:
    """What :func:`generate_synthetic` wrote."""

    root: Path
    scenes: int
    frames: int
    classes: int
    instances: int  # object instances summed over scenes
    grasps: int  # rect rows summed over frames
    bytes_written: int
    splits: dict[str, list[int]]  # split name -> scene ids


# ---- configuration ---------------------------------------------------------------------------


def parse_size(text: str) -> tuple[int, int]:
    """``"320x240"`` -> ``(320, 240)``.

    Raises:
        ConfigError: not ``WxH`` or a side below 64 pixels.
    """
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not match:
        raise ConfigError(f"--size must be WxH, e.g. 320x240; got {text!r}")
    width, height = int(match.group(1)), int(match.group(2))
    if width < MIN_SIDE or height < MIN_SIDE:
        raise ConfigError(
            f"--size must be WxH, e.g. 320x240, with both sides >= {MIN_SIDE} px; got {text!r}"
        )
    return width, height


def _check_range(name: str, value: tuple[float, float], low: float, high: float) -> None:
    if len(value) != 2 or not low <= value[0] <= value[1] <= high:
        raise ConfigError(
            f"{name} must be (min, max) with {low} <= min <= max <= {high}; got {value}"
        )


def _validate(config: SynthConfig) -> None:
    if config.scenes < 2:
        raise ConfigError(f"--scenes must be >= 2 (train and test scenes); got {config.scenes}")
    if config.frames < 1:
        raise ConfigError(f"--frames must be >= 1; got {config.frames}")
    if not 6 <= config.classes <= MAX_CLASSES:
        raise ConfigError(
            f"--classes must be 6..{MAX_CLASSES} (4 folds of 10i plus similar and novel "
            f"classes; labels are 8-bit); got {config.classes}"
        )
    if config.width < MIN_SIDE or config.height < MIN_SIDE:
        raise ConfigError(
            f"--size must be WxH, e.g. 320x240, with both sides >= {MIN_SIDE} px; "
            f"got {config.width}x{config.height}"
        )
    if not 1 <= config.min_objects <= config.max_objects <= config.object_cap:
        raise ConfigError(
            "need 1 <= min_objects <= max_objects <= object_cap; got "
            f"{config.min_objects}, {config.max_objects}, {config.object_cap}"
        )
    if not 0.0 < config.min_visible <= 1.0:
        raise ConfigError(f"min_visible must be in (0, 1]; got {config.min_visible}")
    if not 0.2 <= config.object_scale <= 3.0:
        raise ConfigError(f"object_scale must be in [0.2, 3]; got {config.object_scale}")
    if not 0.0 <= config.size_jitter < 0.5 or not 0.0 <= config.tint < 0.5:
        raise ConfigError("size_jitter and tint must be in [0, 0.5)")
    _check_range("table_distance", config.table_distance, 0.2, 3.0)
    _check_range("table_tilt", config.table_tilt, 5.0, 40.0)
    _check_range("workspace", tuple(sorted(config.workspace)), 0.05, 2.0)
    if config.depth_noise_mm < 0 or config.rgb_noise < 0 or config.depth_holes < 0:
        raise ConfigError("depth_noise_mm, rgb_noise and depth_holes must be >= 0")
    if config.grasp_margin < 0 or config.max_opening <= 0 or config.jaw_ratio <= 0:
        raise ConfigError("grasp_margin must be >= 0, max_opening and jaw_ratio > 0")


def intrinsics(width: int, height: int) -> np.ndarray:
    """The Kinect intrinsics of GraspNet-1B scaled to ``width x height``: (3, 3) float64."""
    fx, fy, cx, cy = KINECT_1280x720
    sx, sy = width / 1280.0, height / 720.0
    return np.array([[fx * sx, 0.0, cx * sx], [0.0, fy * sy, cy * sy], [0.0, 0.0, 1.0]])


# ---- shapes -----------------------------------------------------------------------------------


def _bevel(d: np.ndarray, top: float, radius: float) -> np.ndarray:
    """Flat-top height with rounded rim of ``radius``; ``d`` = distance inside the outline, -1 outside."""
    r = max(radius, 1e-6)
    dd = np.minimum(d, r)
    h = top - r + np.sqrt(np.maximum(r * r - (r - dd) ** 2, 0.0))
    return np.where(d >= 0.0, h, -1.0)


@dataclass(frozen=True)
class Shape:
    """A solid standing on the table, in its local frame (metres, x = long axis).

    ``dims`` by family: box (L, W, H); cylinder (r, H); dome (a, b, c) semi-axes;
    bar (L, r) a lying capsule; prism (s, H) an equilateral triangle of side s;
    ring (r_out, r_in, H); lblock (L, t, H) an L of arm length L and thickness t.
    """

    family: str
    dims: tuple[float, ...]

    def scaled(self, k: float) -> Shape:
        return Shape(self.family, tuple(float(d * k) for d in self.dims))

    @property
    def h_max(self) -> float:
        """Highest point above the table (m)."""
        f, d = self.family, self.dims
        if f == "cylinder":
            return d[1]
        if f == "bar":
            return 2.0 * d[1]
        return d[2] if f in ("box", "dome", "ring", "lblock") else d[1]

    @property
    def radius(self) -> float:
        """Radius of a circle about the local origin holding the footprint (m)."""
        f, d = self.family, self.dims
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
        elif f == "cylinder":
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


_FAMILY_DIMS = {  # uniform ranges of each dimension, metres (box W and dome b are relative)
    "box": ((0.07, 0.13), (0.035, 0.07), (0.03, 0.09)),
    "cylinder": ((0.022, 0.036), (0.05, 0.12)),
    "dome": ((0.03, 0.05), (0.55, 1.0), (0.025, 0.05)),
    "bar": ((0.09, 0.14), (0.012, 0.02)),
    "prism": ((0.07, 0.11), (0.025, 0.06)),
    "ring": ((0.035, 0.055), (0.45, 0.68), (0.02, 0.05)),
    "lblock": ((0.07, 0.11), (0.022, 0.035), (0.02, 0.05)),
}


def _random_shape(family: str, rng: np.random.Generator, config: SynthConfig) -> Shape:
    """A shape of ``family`` whose narrowest grasp still fits the gripper at the largest size."""
    dims = [float(rng.uniform(lo, hi)) for lo, hi in _FAMILY_DIMS[family]]
    if family == "box":
        dims[1] = min(dims[1], 0.8 * dims[0])
    elif family in ("dome", "ring"):
        dims[1] *= dims[0]
    shape = Shape(family, tuple(dims)).scaled(config.object_scale)
    # 1.03: box grasps are tilted by up to 12 degrees, which widens them
    widest = 1.03 * shape.min_extent * (1.0 + config.size_jitter)
    room = 0.95 * config.max_opening - config.grasp_margin
    return shape.scaled(room / widest) if widest > room else shape


# ---- classes and looks ------------------------------------------------------------------------


@dataclass(frozen=True)
class ClassDef:
    """One object class: a shape and a look. Colours are RGB in [0, 1]."""

    class_id: int
    group: str  # "train", "similar" or "novel"
    shape: Shape
    hue: float
    sat: float
    val: float
    pattern: str
    contrast: str  # how the pattern's second colour derives from the first
    contrast_amount: float
    period: float  # pattern period (m)
    angle: float  # pattern direction (rad)
    gloss: float  # specular strength
    source: int | None = None  # the train class a similar class copies the shape of

    def colours(self, hue_shift: float = 0.0, sat_gain: float = 1.0, val_gain: float = 1.0):
        """(c1, c2) RGB (3,) float arrays of an instance tinted by the given shifts."""
        hue = (self.hue + hue_shift) % 1.0
        sat = float(np.clip(self.sat * sat_gain, 0.0, 1.0))
        val = float(np.clip(self.val * val_gain, 0.0, 1.0))
        c1 = np.array(colorsys.hsv_to_rgb(hue, sat, val))
        k = self.contrast_amount
        if self.contrast == "dark":
            c2 = c1 * (1.0 - k)
        elif self.contrast == "light":
            c2 = c1 + (1.0 - c1) * k
        else:
            c2 = np.array(
                colorsys.hsv_to_rgb((hue + 0.5) % 1.0, sat * 0.85, min(1.0, val * (0.6 + k)))
            )
        return c1, c2

    def to_json(self) -> dict:
        c1, c2 = self.colours()
        return {
            "id": self.class_id,
            "group": self.group,
            "family": self.shape.family,
            "dims_m": [round(d, 4) for d in self.shape.dims],
            "pattern": self.pattern,
            "colour": [round(float(v), 3) for v in c1],
            "colour2": [round(float(v), 3) for v in c2],
            "gloss": round(self.gloss, 3),
            "source": self.source,
        }


def _random_look(rng: np.random.Generator, shape: Shape, hue: float, pattern: str) -> dict:
    return {
        "hue": hue % 1.0,
        "sat": float(rng.uniform(0.45, 0.9)),
        "val": float(rng.uniform(0.55, 0.95)),
        "pattern": pattern,
        "contrast": str(rng.choice(["dark", "light", "complement"])),
        "contrast_amount": float(rng.uniform(0.45, 0.7)),
        "period": max(0.006, float(rng.uniform(0.3, 0.5)) * shape.min_extent),
        "angle": float(rng.uniform(0.0, math.pi)),
        "gloss": float(rng.choice([0.0, 0.08, 0.3])),
    }


def make_classes(config: SynthConfig) -> list[ClassDef]:
    """The classes: train ids first, then similar, then novel (ids 0..classes-1)."""
    rng = np.random.default_rng([config.seed, _CLASSES])
    n_group = config.classes // 4
    n_train = config.classes - 2 * n_group
    golden = 0.6180339887
    hue0 = float(rng.uniform())
    out: list[ClassDef] = []
    for k in range(n_train):
        shape = _random_shape(TRAIN_FAMILIES[k % len(TRAIN_FAMILIES)], rng, config)
        hue = hue0 + k * golden + rng.uniform(-0.03, 0.03)
        look = _random_look(rng, shape, hue, str(rng.choice(PATTERNS)))
        out.append(ClassDef(k, "train", shape, **look))
    sources = rng.permutation(n_train)[:n_group]
    for j in range(n_group):
        src = out[int(sources[j])]
        hue = src.hue + rng.choice([-1, 1]) * rng.uniform(0.15, 0.4)
        pattern = str(rng.choice([p for p in PATTERNS if p != src.pattern]))
        look = _random_look(rng, src.shape, hue, pattern)
        out.append(ClassDef(n_train + j, "similar", src.shape, source=src.class_id, **look))
    for j in range(n_group):
        k = n_train + n_group + j
        shape = _random_shape(NOVEL_FAMILIES[j % len(NOVEL_FAMILIES)], rng, config)
        hue = hue0 + k * golden + rng.uniform(-0.03, 0.03)
        look = _random_look(rng, shape, hue, str(rng.choice(PATTERNS)))
        out.append(ClassDef(k, "novel", shape, **look))
    return out


def _hash2(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) of integer-ish lattice coordinates."""
    v = np.sin(i * 12.9898 + j * 78.233) * 43758.5453
    return v - np.floor(v)


def _albedo(
    cls: ClassDef, c1: np.ndarray, c2: np.ndarray, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """Surface colour (N, 3) in [0, 1] of local points (N,) metres of an object of ``cls``."""
    p, a = cls.period, cls.angle
    xr = x * math.cos(a) + y * math.sin(a)
    yr = -x * math.sin(a) + y * math.cos(a)
    two_pi = 2 * math.pi
    pattern = cls.pattern
    if pattern == "stripes":
        m = np.clip(0.5 + 2.0 * np.sin(two_pi * xr / p), 0.0, 1.0)
    elif pattern == "checker":
        m = np.clip(0.5 + 4.0 * np.sin(two_pi * xr / p) * np.sin(two_pi * yr / p), 0.0, 1.0)
    elif pattern == "dots":
        fx = xr / p - np.floor(xr / p) - 0.5
        fy = yr / p - np.floor(yr / p) - 0.5
        m = np.clip((0.3 - np.hypot(fx, fy)) / 0.06, 0.0, 1.0)
    elif pattern == "gradient":
        m = np.clip(0.5 + xr / (2.0 * cls.shape.radius), 0.0, 1.0)
    elif pattern == "rings":
        m = np.clip(0.5 + 2.0 * np.sin(two_pi * np.hypot(x, y) / p), 0.0, 1.0)
    elif pattern == "speckle":
        cell = p / 3.0
        m = (_hash2(np.floor(xr / cell), np.floor(yr / cell)) > 0.6).astype(np.float64)
    else:
        m = np.zeros_like(x)
    grain = 1.0 + 0.06 * (_hash2(np.floor(x / 0.002), np.floor(y / 0.002)) - 0.5)
    colour = c1[None] * (1.0 - m[:, None]) + c2[None] * m[:, None]
    return colour * grain[:, None]


# ---- scene composition -------------------------------------------------------------------------


def _coverage_ok(n_classes: int, n_scenes: int, cap: int) -> bool:
    return n_classes * min(2, n_scenes) <= n_scenes * cap


def _min_scenes(config: SynthConfig, n_train: int) -> int:
    for scenes in range(2, 100000):
        n_tr = (scenes + 1) // 2
        if _coverage_ok(n_train, n_tr, config.object_cap) and _coverage_ok(
            config.classes, scenes - n_tr, config.object_cap
        ):
            return scenes
    return 100000


def compose_scenes(config: SynthConfig, classes: list[ClassDef]) -> list[list[int]]:
    """Class ids (sorted) of each scene.

    Train scenes hold train classes only; test scenes mix all groups. Within each
    group of scenes every allowed class appears in ``min(2, scenes)`` of them;
    the rest is filled at random up to ``min_objects..max_objects`` objects.

    Raises:
        ConfigError: a scene would need more than ``object_cap`` objects.
    """
    rng = np.random.default_rng([config.seed, _LAYOUT])
    train = [c.class_id for c in classes if c.group == "train"]
    every = [c.class_id for c in classes]
    n_tr = (config.scenes + 1) // 2
    groups = [(list(range(n_tr)), train), (list(range(n_tr, config.scenes)), every)]
    for scene_ids, allowed in groups:
        if not _coverage_ok(len(allowed), len(scene_ids), config.object_cap):
            need = _min_scenes(config, len(train))
            raise ConfigError(
                f"--classes {config.classes} with --scenes {config.scenes}: a scene would need more "
                f"than {config.object_cap} objects to show every class twice; use --scenes >= {need} "
                "or fewer classes"
            )
    contents: list[set[int]] = [set() for _ in range(config.scenes)]
    for scene_ids, allowed in groups:
        repeats = min(2, len(scene_ids))
        for cls in rng.permutation(allowed):
            load = np.array([len(contents[s]) for s in scene_ids], dtype=np.float64)
            order = np.argsort(load + rng.uniform(0.0, 0.5, len(scene_ids)), kind="stable")
            for i in order[:repeats]:
                contents[scene_ids[i]].add(int(cls))
        for s in scene_ids:
            target = int(rng.integers(config.min_objects, config.max_objects + 1))
            target = max(min(target, len(allowed)), len(contents[s]))
            spare = [c for c in allowed if c not in contents[s]]
            extra = rng.permutation(spare)[: target - len(contents[s])]
            contents[s].update(int(c) for c in extra)
    return [sorted(c) for c in contents]


# ---- camera, table and background ----------------------------------------------------------------


@dataclass
class _Geometry:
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
            + 7.0 * _hash2(idx, idx)
        )
        grain = (0.5 + 0.5 * np.sin(2 * math.pi * t)) ** 3
        grain = grain + 0.5 * (_hash2(np.floor(v / 0.0012), np.floor(u / 0.04) + idx) - 0.5)
        frac = v / plank - idx
        seam = np.clip(np.minimum(frac, 1 - frac) * plank / 0.002, 0.0, 1.0)
        shade = (0.82 + 0.2 * (1 - grain) + 0.12 * (_hash2(idx, idx + 3) - 0.5)) * (
            0.55 + 0.45 * seam
        )
    elif kind == "cloth":
        base = np.array(
            colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.2, 0.55), rng.uniform(0.45, 0.8))
        )
        period = rng.uniform(0.025, 0.05)
        band_u = np.sin(2 * math.pi * u / period) > 0
        band_v = np.sin(2 * math.pi * v / period) > 0
        weave = _hash2(np.floor(u / 0.0015), np.floor(v / 0.0015)) - 0.5
        shade = 1.0 - 0.1 * (band_u.astype(np.float64) + band_v) + 0.08 * weave + 0.04 * low(u, v)
    else:
        base = np.array(
            colorsys.hsv_to_rgb(
                rng.uniform(0.05, 0.6), rng.uniform(0.03, 0.15), rng.uniform(0.6, 0.85)
            )
        )
        speck = _hash2(np.floor(u / 0.002), np.floor(v / 0.002)) - 0.5
        shade = 1.0 + 0.05 * low(u, v) + 0.06 * speck
    return (base[None, None] * shade[..., None]).astype(np.float32)


def _make_geometry(config: SynthConfig, rng: np.random.Generator) -> _Geometry:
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
        + 0.16 * (_hash2(np.floor(fu / 0.003), np.floor(fv / 0.003)) - 0.5)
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
    return _Geometry(
        K=K, R=R, P0=P0, U=U.astype(np.float32), V=V.astype(np.float32),
        LU=LU.astype(np.float32), LV=LV.astype(np.float32), Zt=Zt, DZ=DZ, table=table, bg_depth=bg_depth,
        bg_albedo=bg_albedo, bg_gloss=0.15 if kind == "laminate" else 0.04,
        u_range=(u_lo, u_hi), v_edge=v_edge, ws_centre=(0.0, float(rng.uniform(-0.03, 0.03))),
        light=R @ light_table, light_table=light_table,
        ir_shift=(math.cos(ir_angle), math.sin(ir_angle)), invalid_band=band,
        rays=rays.astype(np.float32), view=view.astype(np.float32), vignette=vignette,
    )  # fmt: skip


# ---- objects --------------------------------------------------------------------------------------


@dataclass
class _Instance:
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


def _make_instance(cls: ClassDef, config: SynthConfig, rng: np.random.Generator) -> _Instance:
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
    return _Instance(
        cls, shape, c1, c2, centres[keep], angles[keep], width[keep], 0.8 * h_c[keep], score[keep]
    )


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


def _render(geo: _Geometry, shape: Shape, u0: float, v0: float, phi: float) -> _Render | None:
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
class _Placed:
    index: int
    u0: float
    v0: float
    phi: float
    render: _Render
    area: int


def _place(
    geo: _Geometry, instances: list[_Instance], config: SynthConfig, rng: np.random.Generator
) -> tuple[list[_Placed], np.ndarray, np.ndarray]:
    """Scatter the instances without intersecting footprints, each mostly visible.

    Returns the placements and the (H, W) z-buffer (m, inf = no object) and
    owner map (instance index, -1 = none).
    """
    H, W = geo.U.shape
    zbuf = np.full((H, W), np.inf)
    owner = np.full((H, W), -1, np.int32)
    fp_owner = np.full((H, W), -1, np.int32)
    visible = np.zeros(len(instances), np.int64)
    placed: list[_Placed] = []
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
            placed.append(_Placed(i, u0, v0, phi, rend, area))
            break
        else:
            raise ConfigError(
                f"could not place {len(instances)} objects on the table; use fewer classes "
                "per scene (a lower max_objects / object_cap), smaller object_scale or a larger workspace"
            )
    placed.sort(key=lambda p: p.index)
    return placed, zbuf, owner


# ---- one frame ------------------------------------------------------------------------------------


def _normals(geo: _Geometry, depth: np.ndarray, region: np.ndarray) -> np.ndarray:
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
    geo: _Geometry,
    instances: list[_Instance],
    placed: list[_Placed],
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
    geo: _Geometry,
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


def _grasp_rows(
    geo: _Geometry, inst: _Instance, p: _Placed, label: np.ndarray, config: SynthConfig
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


def _frame(
    geo: _Geometry, instances: list[_Instance], config: SynthConfig, rng: np.random.Generator
) -> dict[str, np.ndarray]:
    """Render one frame: rgb, depth (uint16 mm), label (uint8), cls_indexes, poses and rect rows."""
    placed, zbuf, owner = _place(geo, instances, config, rng)
    ids = np.array([inst.cls.class_id for inst in instances], np.int32)
    label = np.where(owner >= 0, ids[np.maximum(owner, 0)] + 1, 0).astype(np.uint8)
    depth = np.where(owner >= 0, zbuf, geo.bg_depth)
    rgb, spec, ir = _shade(geo, instances, placed, owner, label, depth, config, rng)
    depth_mm = _sensor_depth(geo, depth, label, rgb, spec, ir, config, rng)
    poses, rows = [], []
    for p in placed:
        inst = instances[p.index]
        c, s = math.cos(p.phi), math.sin(p.phi)
        rot = geo.R @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        t = geo.P0 + geo.R @ np.array([p.u0, p.v0, inst.shape.h_max / 2])
        poses.append(np.concatenate([rot, t[:, None]], axis=1))
        rows.append(_grasp_rows(geo, inst, p, label, config))
    return {
        "rgb": rgb,
        "depth": depth_mm,
        "label": label,
        "cls_indexes": np.array([[instances[p.index].cls.class_id + 1 for p in placed]], np.int64),
        "poses": np.stack(poses, axis=2).astype(np.float64),
        "rect": np.concatenate(rows).astype(np.float32),
    }


# ---- writing --------------------------------------------------------------------------------------


def _is_synth_output(root: Path) -> bool:
    try:
        data = json.loads((root / MARKER).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("generator") == "sgcli.datasets.synth"


def _prepare(root: Path) -> Path:
    if root.exists() or root.is_symlink():
        if not root.is_dir():
            raise ConfigError(
                f"{root}: exists and is not a folder; choose a new folder or remove it"
            )
        if any(root.iterdir()) and not _is_synth_output(root):
            raise ConfigError(f"{root}: exists and is not empty; choose a new folder or remove it")
    partial = root.with_name(root.name + ".partial")
    if partial.is_dir() and not partial.is_symlink():
        shutil.rmtree(partial)
    elif partial.exists() or partial.is_symlink():
        partial.unlink()
    partial.mkdir(parents=True)
    return partial


def _publish(partial: Path, root: Path) -> None:
    """Move the finished dataset to ``root``, replacing an earlier synthetic output."""
    if root.is_dir() and any(root.iterdir()):
        old = root.with_name(root.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        root.rename(old)
        partial.rename(root)
        shutil.rmtree(old)
    else:
        if root.is_dir():
            root.rmdir()
        partial.rename(root)


def _splits(config: SynthConfig, classes: list[ClassDef]) -> dict[str, SplitDef]:
    n_tr = (config.scenes + 1) // 2
    train_scenes = tuple(range(n_tr))
    test_scenes = tuple(range(n_tr, config.scenes))
    group = {
        g: tuple(c.class_id for c in classes if c.group == g) for g in ("train", "similar", "novel")
    }
    folds = tuple(
        tuple(int(c) for c in f) for f in np.array_split(np.array(sorted(group["train"])), 4)
    )
    return {
        "train": SplitDef(scenes=train_scenes, classes=group["train"]),
        "seen": SplitDef(scenes=test_scenes, classes=group["train"]),
        "similar": SplitDef(scenes=test_scenes, classes=group["similar"]),
        "novel": SplitDef(scenes=test_scenes, classes=group["novel"]),
        "10i": SplitDef(scenes=tuple(range(config.scenes)), folds=folds),
    }


def generate_synthetic(
    root: Path, config: SynthConfig, progress: Callable[[int, int], None] | None = None
) -> SynthSummary:
    """Write ``config.scenes`` x ``config.frames`` synthetic frames in the GraspNet-1B layout.

    The dataset is written to ``<root>.partial`` and renamed to ``root`` when
    complete. ``root`` may be new, empty or an earlier output of this
    generator (it is replaced).

    Args:
        root: the dataset folder to create.
        config: sizes, counts, seed and tunables.
        progress: called as ``progress(done_frames, total_frames)`` after each frame.

    Raises:
        ConfigError: an invalid config, or ``root`` holds something else.
    """
    _validate(config)
    root = Path(root)
    classes = make_classes(config)
    scenes = compose_scenes(config, classes)
    partial = _prepare(root)
    try:
        summary = _write(partial, root, config, classes, scenes, progress)
        _publish(partial, root)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return summary


def _write(
    out: Path,
    root: Path,
    config: SynthConfig,
    classes: list[ClassDef],
    scenes: list[list[int]],
    progress: Callable[[int, int], None] | None,
) -> SynthSummary:
    total = config.scenes * config.frames
    done = grasps = written = 0

    def track(path: Path) -> None:
        nonlocal written
        written += path.stat().st_size

    for scene_id, class_ids in enumerate(scenes):
        rng = np.random.default_rng([config.seed, _SCENE, scene_id])
        geo = _make_geometry(config, rng)
        instances = [_make_instance(classes[c], config, rng) for c in class_ids]
        scene_dir = out / "scenes" / f"scene_{scene_id:04d}"
        cam = scene_dir / CAMERA
        for sub in ("rgb", "depth", "label", "meta", "rect"):
            (cam / sub).mkdir(parents=True, exist_ok=True)
        (scene_dir / "object_id_list.txt").write_text("".join(f"{c}\n" for c in class_ids))
        track(scene_dir / "object_id_list.txt")
        np.save(cam / "camK.npy", geo.K)
        np.save(cam / "camera_poses.npy", np.tile(np.eye(4), (config.frames, 1, 1)))
        table_in_cam = np.eye(4)
        table_in_cam[:3, :3], table_in_cam[:3, 3] = geo.R, geo.P0
        np.save(cam / "cam0_wrt_table.npy", np.linalg.inv(table_in_cam))
        for name in ("camK.npy", "camera_poses.npy", "cam0_wrt_table.npy"):
            track(cam / name)
        for frame_id in range(config.frames):
            frng = np.random.default_rng([config.seed, _FRAME, scene_id, frame_id])
            frame = _frame(geo, instances, config, frng)
            name = f"{frame_id:04d}"
            write_png(cam / "rgb" / f"{name}.png", frame["rgb"])
            write_png(cam / "depth" / f"{name}.png", frame["depth"])
            write_png(cam / "label" / f"{name}.png", frame["label"])
            scipy.io.savemat(
                str(cam / "meta" / f"{name}.mat"),
                {
                    "cls_indexes": frame["cls_indexes"],
                    "poses": frame["poses"],
                    "intrinsic_matrix": geo.K,
                    "factor_depth": np.array([[1000.0]]),
                },
            )
            np.save(cam / "rect" / f"{name}.npy", frame["rect"])
            for path in (
                cam / "rgb" / f"{name}.png",
                cam / "depth" / f"{name}.png",
                cam / "label" / f"{name}.png",
                cam / "meta" / f"{name}.mat",
                cam / "rect" / f"{name}.npy",
            ):
                track(path)
            grasps += len(frame["rect"])
            done += 1
            if progress is not None:
                progress(done, total)

    splits = _splits(config, classes)
    write_split_file(out / "splits.json", "graspnet", splits)
    track(out / "splits.json")
    summary = SynthSummary(
        root=root,
        scenes=config.scenes,
        frames=config.frames,
        classes=config.classes,
        instances=sum(len(c) for c in scenes),
        grasps=grasps,
        bytes_written=written,
        splits={name: list(s.scenes) for name, s in splits.items()},
    )
    marker = {
        "generator": "sgcli.datasets.synth",
        "version": 1,
        "config": asdict(config),
        "summary": {k: v for k, v in asdict(summary).items() if k != "root"},
        "scene_objects": scenes,
        "classes": [c.to_json() for c in classes],
    }
    # bytes_written counts SYNTH.json too: iterate to the fixed point of its own size.
    for _ in range(8):
        size = len((json.dumps(marker, indent=2) + "\n").encode())
        if marker["summary"]["bytes_written"] == written + size:
            break
        marker["summary"]["bytes_written"] = written + size
    (out / MARKER).write_text(json.dumps(marker, indent=2) + "\n")
    summary.bytes_written = marker["summary"]["bytes_written"]
    return summary
