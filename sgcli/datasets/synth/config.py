"""What to generate: :class:`SynthConfig`, its validation, the image size and its camera.

Also the seed streams: every random draw of the generator comes from
``numpy.random.default_rng([seed, stream, ...])`` with one of the streams here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from sgcli.errors import ConfigError

#: Kinect intrinsics of GraspNet-1B at 1280x720: fx, fy, cx, cy (pixels).
KINECT_1280x720 = (631.55, 631.21, 638.43, 366.50)
MIN_SIDE = 64
MAX_CLASSES = 254  # label png is uint8: object id + 1 <= 255

# seed streams of default_rng([seed, stream, ...])
CLASSES, LAYOUT, SCENE, FRAME = 1, 2, 3, 4

#: ``SynthConfig.families``: the shape families classes are drawn from (classes.FAMILY_SETS).
FAMILIES = ("basic", "parts", "mixed")
#: ``SynthConfig.grasp_labels``: how the rect rows are made.
GRASP_LABELS = ("family", "analytic")
#: Options added after the first layout: written to SYNTH.json only when not at their
#: default, so a default dataset stays byte-identical to one written before them.
LATER_OPTIONS = {"families": "basic", "grasp_labels": "family"}


@dataclass(frozen=True)
class SynthConfig:
    """What to generate. Lengths in metres, angles in degrees.

    Grasp openings: a grasp's opening is the wider of the object's footprint
    extent across it + ``grasp_margin`` and the span at which both jaws clear
    the object's outline *as the camera sees it* (a tall object's side wall
    and top reach past its footprint in the image), plus ``jaw_clearance_m``
    on each side, so no jaw end lies on the object's own pixels. Grasps wider
    than ``max_opening`` are dropped. These grasp settings (and ``jaw_ratio``)
    are the ``family`` labels'; ``analytic`` labels follow their own gripper
    model (:mod:`~sgcli.datasets.synth.analytic`).
    """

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
    jaw_clearance_m: float = 0.005  # gap between each jaw and the object's seen outline
    max_opening: float = 0.10  # widest gripper opening; wider grasps are dropped
    jaw_ratio: float = 0.5  # jaw size h as a fraction of the opening width w
    # shape families: "basic" (box, cylinder, dome, bar; novel prism, ring, L-block), "parts"
    # (mug, bottle, tool, bowl; novel T-block, pan, cup) or "mixed" (both, alternating)
    families: str = "basic"
    # rect rows: "family" (each family's rule, Shape.grasp_candidates) or "analytic"
    # (friction-cone analysis with a Franka-sized gripper, see synth/analytic.py)
    grasp_labels: str = "family"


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


def validate(config: SynthConfig) -> None:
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
    if config.families not in FAMILIES:
        raise ConfigError(
            f"--families must be one of {', '.join(FAMILIES)}; got {config.families!r}"
        )
    if config.grasp_labels not in GRASP_LABELS:
        raise ConfigError(
            f"--grasp-labels must be one of {', '.join(GRASP_LABELS)}; got {config.grasp_labels!r}"
        )
    if not 0.0 <= config.jaw_clearance_m <= config.max_opening / 4:
        raise ConfigError(
            "jaw_clearance_m must be in [0, max_opening / 4] (a gap on each side of the "
            f"object); got {config.jaw_clearance_m}"
        )


def intrinsics(width: int, height: int) -> np.ndarray:
    """The Kinect intrinsics of GraspNet-1B scaled to ``width x height``: (3, 3) float64."""
    fx, fy, cx, cy = KINECT_1280x720
    sx, sy = width / 1280.0, height / 720.0
    return np.array([[fx * sx, 0.0, cx * sx], [0.0, fy * sy, cy * sy], [0.0, 0.0, 1.0]])
