"""Object classes: :class:`ClassDef` (a shape and a look), :func:`make_classes` and albedo.

The shape families of train and novel classes (``FAMILY_SETS``, chosen by
``SynthConfig.families``), the texture patterns, how a class's look is drawn, and
:func:`albedo`, the surface colour of a class's texture at local points (with
:func:`hash2`, the lattice noise the table textures use too).
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass

import numpy as np

from sgcli.datasets.synth.config import CLASSES, SynthConfig
from sgcli.datasets.synth.shapes import Shape, random_shape

TRAIN_FAMILIES = ("box", "cylinder", "dome", "bar")
NOVEL_FAMILIES = ("prism", "ring", "lblock")
#: Objects with parts: train classes take these, novel classes the others.
PART_TRAIN_FAMILIES = ("mug", "bottle", "tool", "bowl")
PART_NOVEL_FAMILIES = ("tblock", "pan", "cup")


def _interleave(a: tuple[str, ...], b: tuple[str, ...]) -> tuple[str, ...]:
    out = [f for pair in zip(a, b) for f in pair]
    n = min(len(a), len(b))
    return tuple(out) + a[n:] + b[n:]


#: ``SynthConfig.families`` -> (train families, novel families), cycled through by class.
#: "basic" is today's; "parts" only objects with parts; "mixed" alternates both.
FAMILY_SETS = {
    "basic": (TRAIN_FAMILIES, NOVEL_FAMILIES),
    "parts": (PART_TRAIN_FAMILIES, PART_NOVEL_FAMILIES),
    "mixed": (
        _interleave(TRAIN_FAMILIES, PART_TRAIN_FAMILIES),
        _interleave(NOVEL_FAMILIES, PART_NOVEL_FAMILIES),
    ),
}
PATTERNS = ("plain", "stripes", "checker", "dots", "gradient", "rings", "speckle")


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
    rng = np.random.default_rng([config.seed, CLASSES])
    n_group = config.classes // 4
    n_train = config.classes - 2 * n_group
    golden = 0.6180339887
    hue0 = float(rng.uniform())
    train_families, novel_families = FAMILY_SETS[config.families]
    out: list[ClassDef] = []
    for k in range(n_train):
        shape = random_shape(train_families[k % len(train_families)], rng, config)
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
        shape = random_shape(novel_families[j % len(novel_families)], rng, config)
        hue = hue0 + k * golden + rng.uniform(-0.03, 0.03)
        look = _random_look(rng, shape, hue, str(rng.choice(PATTERNS)))
        out.append(ClassDef(k, "novel", shape, **look))
    return out


def hash2(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Deterministic pseudo-random values in [0, 1) of integer-ish lattice coordinates."""
    v = np.sin(i * 12.9898 + j * 78.233) * 43758.5453
    return v - np.floor(v)


def albedo(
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
        m = (hash2(np.floor(xr / cell), np.floor(yr / cell)) > 0.6).astype(np.float64)
    else:
        m = np.zeros_like(x)
    grain = 1.0 + 0.06 * (hash2(np.floor(x / 0.002), np.floor(y / 0.002)) - 0.5)
    colour = c1[None] * (1.0 - m[:, None]) + c2[None] * m[:, None]
    return colour * grain[:, None]
