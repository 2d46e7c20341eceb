"""Head inputs and ground-truth heatmaps (METHOD.md section 2).

The heads work at a reduced resolution: the frame scaled so that its long
side is ``long_side`` pixels (aspect kept), padded at the bottom and right to
a multiple of 16 for the UNet. ``WorkGrid`` owns that mapping.

Inputs, 2 channels: depth centred on the frame's median valid depth and
scaled by 0.1 m (clipped to +-5; NaN -> 0, the median), and the heatmap H_q
in [0, 1]. Centring makes a global depth shift (FSG-Net's up-to-400 mm shift
augmentation) irrelevant, so that augmentation is not needed.

Targets (:class:`TargetRules`, each choice an option of ``train-heads``):
start blank; for each selected grasp a patch is drawn centred on it, a
rotated rectangle along the opening by across the jaw (``patch``: ``fsg``,
FSG-Net's ``compact_polygon_coords``, a sixth of the opening by half the jaw,
the default; ``sgcli``, a third of the opening by half the jaw), with the
angle's class and the width's class (``sgcli.grasp.bins``). Quality is 1 on
the target's patches only. The angle and width maps are drawn from every
object's grasps (``maps="all"``, FSG-Net's heatmap generator, the default)
or the target's only (``maps="target"``); the target's patches are drawn
last, so where they overlap another object's the target's grasp wins.
Grasps per object (``selection``): ``stride``, FSG-Net's
``load_from_graspnet_file`` (the rows whose score is below 1.0, its friction
filter, then every ``n // 300``-th row in file order, drawn in that order),
the default; or ``top``, the 300 best by score drawn worst first so the best
owns overlaps. Background: quality 0, angle = the bin of 0 degrees, width =
class 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import cv2
import numpy as np

from sgcli.errors import ConfigError
from sgcli.geometry.camera import pixels_to_mm
from sgcli.grasp.bins import Bins
from sgcli.structures import rectangles

MAX_GRASPS_PER_OBJECT = 300
DEPTH_SCALE_M = 0.1
#: FSG-Net keeps the rect rows whose score column is below this (its ``frict_th=1.0``)
FSG_SCORE_FILTER = 1.0
PATCHES = {"fsg": (1 / 6, 1 / 2), "sgcli": (1 / 3, 1 / 2)}  # (along the opening, across the jaw)
MAPS = ("all", "target")
SELECTIONS = ("stride", "top")


@dataclass(frozen=True)
class TargetRules:
    """How grasps become target maps (defaults: FSG-Net's; see the module docstring)."""

    patch: str = "fsg"
    maps: str = "all"
    selection: str = "stride"

    def __post_init__(self) -> None:
        for name, value, allowed in (("patch", self.patch, tuple(PATCHES)), ("grasp-maps", self.maps, MAPS),
                                     ("selection", self.selection, SELECTIONS)):  # fmt: skip
            if value not in allowed:
                raise ConfigError(f"unknown --{name} {value!r}; choose {' or '.join(allowed)}")

    def to_json(self) -> dict:
        return {"patch": self.patch, "maps": self.maps, "selection": self.selection}


@dataclass(frozen=True)
class WorkGrid:
    """The mapping between frame pixels and the heads' grid.

    Attributes:
        height, width: the frame's size.
        scale: grid pixels per frame pixel.
        grid_height, grid_width: the scaled frame's size.
        padded_height, padded_width: the grid the UNet sees (multiples of 16).
    """

    height: int
    width: int
    scale: float
    grid_height: int
    grid_width: int
    padded_height: int
    padded_width: int

    @classmethod
    def for_frame(cls, height: int, width: int, long_side: int, multiple: int = 16) -> WorkGrid:
        scale = long_side / max(height, width)
        gh, gw = max(1, round(height * scale)), max(1, round(width * scale))
        ph, pw = -(-gh // multiple) * multiple, -(-gw // multiple) * multiple
        return cls(height, width, scale, gh, gw, ph, pw)

    def to_grid(self, rects: np.ndarray) -> np.ndarray:
        """(N, 5) frame-pixel rectangles -> grid pixels (uniform scale: angles unchanged)."""
        r = np.array(rects, np.float64).reshape(-1, 5)
        r[:, [0, 1, 3, 4]] *= self.scale
        return r

    def to_frame(self, rects: np.ndarray) -> np.ndarray:
        r = np.array(rects, np.float64).reshape(-1, 5)
        r[:, [0, 1, 3, 4]] /= self.scale
        return r

    def resize(self, image: np.ndarray, interpolation: int) -> np.ndarray:
        """A frame-sized (or heatmap-sized) image -> the padded grid (zeros in the padding)."""
        resized = cv2.resize(image, (self.grid_width, self.grid_height), interpolation=interpolation)
        out = np.zeros((self.padded_height, self.padded_width), resized.dtype)
        out[: self.grid_height, : self.grid_width] = resized
        return out


#: how missing depth enters the heads (``head_inputs``): ``inpaint`` (GG-CNN's
#: ``DepthImage.inpaint``, OpenCV's Navier-Stokes inpainting, the default) or ``median``
#: (the frame's median depth: the rule of checkpoints written before the option)
DEPTH_FILLS = ("inpaint", "median")


def head_inputs(depth: np.ndarray, heatmap: np.ndarray, grid: WorkGrid, depth_fill: str = "inpaint") -> np.ndarray:
    """(2, Hp, Wp) float32: centred depth and the heatmap in [0, 1].

    Missing depth (a real sensor's holes at object edges and on dark or shiny surfaces) is
    filled by ``depth_fill`` (:data:`DEPTH_FILLS`). ``median`` puts the frame's median depth
    there, a false edge around every hole; ``inpaint`` follows GG-CNN (``DepthImage.inpaint``):
    on the heads' grid, where each cell is the mean of its valid pixels, the cells without one
    are filled by Navier-Stokes inpainting (radius 1) over a one-cell mirrored border, the
    depth scaled to [-1, 1] for it and back.

    Args:
        depth: (H, W) float32 metres, NaN = invalid.
        heatmap: (h, w) uint8 (255 = 1) or float in [0, 1], any size of the frame's aspect.
    """
    if depth_fill not in DEPTH_FILLS:
        raise ValueError(f"depth_fill must be one of {DEPTH_FILLS}, got {depth_fill!r}")
    valid = np.isfinite(depth)
    median = float(np.median(depth[valid])) if valid.any() else 0.0
    centred = np.where(valid, (depth - median) / DEPTH_SCALE_M, 0.0).astype(np.float32)
    centred = np.clip(centred, -5.0, 5.0)
    if depth_fill == "median" or valid.all() or not valid.any():
        depth_grid = grid.resize(centred, cv2.INTER_AREA)
    else:
        depth_grid = _inpainted(grid, centred, valid)
    heat = heatmap.astype(np.float32) / 255.0 if heatmap.dtype == np.uint8 else heatmap.astype(np.float32)
    return np.stack([depth_grid, grid.resize(heat, cv2.INTER_LINEAR)]).astype(np.float32)


def _inpainted(grid: WorkGrid, centred: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """:func:`head_inputs`' ``inpaint`` rule on the padded grid (zeros in the padding)."""
    total = cv2.resize(centred, (grid.grid_width, grid.grid_height), interpolation=cv2.INTER_AREA)
    share = cv2.resize(valid.astype(np.float32), (grid.grid_width, grid.grid_height), interpolation=cv2.INTER_AREA)
    missing = share <= 1e-6
    cells = np.where(missing, 0.0, total / np.maximum(share, 1e-6)).astype(np.float32)
    if missing.any():
        bordered = cv2.copyMakeBorder(cells, 1, 1, 1, 1, cv2.BORDER_DEFAULT)
        holes = cv2.copyMakeBorder(missing.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_DEFAULT)
        scale = float(np.abs(bordered).max()) or 1.0
        cells = (cv2.inpaint(bordered / scale, holes, 1, cv2.INPAINT_NS)[1:-1, 1:-1] * scale).astype(np.float32)
    out = np.zeros((grid.padded_height, grid.padded_width), np.float32)
    out[: grid.grid_height, : grid.grid_width] = cells
    return out


def centre_depth(depth: np.ndarray, x: float, y: float, radius: int = 3) -> float:
    """Median valid depth in a (2r+1)^2 window around (x, y), metres; NaN if none."""
    h, w = depth.shape
    xi, yi = int(round(x)), int(round(y))
    window = depth[max(0, yi - radius) : min(h, yi + radius + 1), max(0, xi - radius) : min(w, xi + radius + 1)]
    valid = window[np.isfinite(window)]
    return float(np.median(valid)) if valid.size else float("nan")


def grasp_widths(rects: np.ndarray, depth: np.ndarray | None, fx: float | None, bins: Bins) -> np.ndarray:
    """Opening widths of (N, 5) frame-pixel rectangles in the bins' unit (mm or px)."""
    rects = np.asarray(rects, np.float64).reshape(-1, 5)
    if bins.width_unit == "px":
        return rects[:, 3].copy()
    if depth is None or fx is None:
        raise ValueError("metric width bins need depth and fx")
    z = centre_depths(depth, rects[:, 0], rects[:, 1])
    median = np.nanmedian(depth) if np.isfinite(depth).any() else np.nan
    z = np.where(np.isfinite(z), z, median)
    return pixels_to_mm(rects[:, 3], z, fx)


def centre_depths(depth: np.ndarray, xs: np.ndarray, ys: np.ndarray, radius: int = 3) -> np.ndarray:
    """:func:`centre_depth` of many points at once (the same windows, clipped at the borders)."""
    h, w = depth.shape
    if not len(xs):
        return np.zeros(0)
    pad = 2 * radius + 1  # a centre past the frame by more than the radius sees nothing
    padded = np.pad(depth.astype(np.float64), pad, constant_values=np.nan)
    xi = np.clip(np.round(np.asarray(xs)).astype(np.int64), -radius - 1, w + radius) + pad
    yi = np.clip(np.round(np.asarray(ys)).astype(np.int64), -radius - 1, h + radius) + pad
    offsets = np.arange(-radius, radius + 1)
    windows = padded[yi[:, None, None] + offsets[None, :, None], xi[:, None, None] + offsets[None, None, :]]
    windows = windows.reshape(len(xi), -1)
    out = np.full(len(xi), np.nan)
    valid = np.isfinite(windows).any(axis=1)
    if valid.any():
        out[valid] = np.nanmedian(windows[valid], axis=1)
    return out


def select_grasps(scores: np.ndarray, object_ids: np.ndarray, selection: str, max_grasps: int = MAX_GRASPS_PER_OBJECT) -> np.ndarray:
    """Indices of the grasps drawn, per object, in drawing order (later ones overwrite)."""
    scores, object_ids = np.asarray(scores), np.asarray(object_ids)
    chosen = []
    for obj in np.unique(object_ids):
        rows = np.flatnonzero(object_ids == obj)
        if selection == "top":
            best = rows[np.argsort(-scores[rows], kind="stable")[:max_grasps]]
            chosen.append(best[::-1])  # worst first: the best grasp owns overlaps
        else:
            rows = rows[scores[rows] < FSG_SCORE_FILTER]
            step = len(rows) // max_grasps if len(rows) > max_grasps else 1
            chosen.append(rows[::step])
    return np.concatenate(chosen) if chosen else np.zeros(0, np.int64)


class TargetMaps(NamedTuple):
    """The maps of one sample, (Hp, Wp) int64 each."""

    quality: np.ndarray  # 1 on the target's patches
    angle: np.ndarray  # angle class (background: the bin of 0 degrees)
    width: np.ndarray  # width class (background: 0)
    labelled: np.ndarray  # 1 where any drawn grasp's patch lies (the ``labelled`` loss region)


def item_index(name: str) -> int:
    """Where a map sits in a training item, ``(inputs, *TargetMaps)``: ``item_index("angle")`` is 2."""
    return 1 + TargetMaps._fields.index(name)


def grasp_targets(
    rects: np.ndarray,
    scores: np.ndarray,
    widths: np.ndarray,
    grid: WorkGrid,
    bins: Bins,
    max_grasps: int = MAX_GRASPS_PER_OBJECT,
    *,
    is_target: np.ndarray | None = None,
    object_ids: np.ndarray | None = None,
    rules: TargetRules = TargetRules(patch="sgcli", maps="target", selection="top"),
) -> TargetMaps:
    """Quality, angle, width class maps and the labelled region (:class:`TargetMaps`).

    Args:
        rects: (N, 5) frame-pixel rectangles (the target's, or every object's with ``is_target``).
        scores: (N,) the grasps' scores (higher is better for ``top``; ``stride`` filters them).
        widths: (N,) opening widths in the bins' unit.
        is_target: (N,) bool, the target's grasps (None: all are); only they make quality.
        object_ids: (N,) the object of each grasp (None: one object); selection is per object.
        rules: patch, maps and selection (the default here is the rule before issue 11, kept for
            direct callers; training passes its own).
    """
    shape = (grid.padded_height, grid.padded_width)
    quality = np.zeros(shape, np.uint8)
    angle = np.full(shape, bins.angle_background, np.uint8)
    width = np.zeros(shape, np.uint8)
    labelled = np.zeros(shape, np.uint8)
    rects = np.asarray(rects, np.float64).reshape(-1, 5)
    n = len(rects)
    is_target = np.ones(n, bool) if is_target is None else np.asarray(is_target, bool)
    object_ids = np.zeros(n, np.int64) if object_ids is None else np.asarray(object_ids)
    if rules.maps == "target":
        keep = np.flatnonzero(is_target)
    else:
        keep = np.arange(n)
    if not len(keep):
        return TargetMaps(*(m.astype(np.int64) for m in (quality, angle, width, labelled)))
    order = keep[select_grasps(np.asarray(scores)[keep], object_ids[keep], rules.selection, max_grasps)]
    order = np.concatenate([order[~is_target[order]], order[is_target[order]]])  # the target last
    grid_rects = grid.to_grid(rects[order])
    along, across = PATCHES[rules.patch]
    patches = grid_rects.copy()
    patches[:, 3] = np.maximum(grid_rects[:, 3] * along, 1.0)
    patches[:, 4] = np.maximum(grid_rects[:, 4] * across, 1.0)
    corners = rectangles.to_corners(patches)
    angle_k = bins.angle_class(grid_rects[:, 2])
    width_k = bins.width_class(np.asarray(widths)[order])
    for poly, a, w, t in zip(corners, angle_k, width_k, is_target[order]):
        pts = np.round(poly).astype(np.int32)
        if t:
            cv2.fillPoly(quality, [pts], 1)
        cv2.fillPoly(angle, [pts], int(a))
        cv2.fillPoly(width, [pts], int(w))
        cv2.fillPoly(labelled, [pts], 1)
    return TargetMaps(*(m.astype(np.int64) for m in (quality, angle, width, labelled)))
