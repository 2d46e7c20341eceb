"""Head inputs and ground-truth heatmaps (METHOD.md section 2).

The heads work at a reduced resolution: the frame scaled so that its long
side is ``long_side`` pixels (aspect kept), padded at the bottom and right to
a multiple of 16 for the UNet. ``WorkGrid`` owns that mapping.

Inputs, 2 channels: depth centred on the frame's median valid depth and
scaled by 0.1 m (clipped to +-5; NaN -> 0, the median), and the heatmap H_q
in [0, 1]. Centring makes a global depth shift (FSG-Net's up-to-400 mm shift
augmentation) irrelevant, so that augmentation is not needed.

Targets: start blank; for each of the target object's grasps (at most 300,
best score first) a patch is drawn centred on the grasp: a rotated rectangle
of a third of the opening by half the jaw (GG-CNN's convention), with
quality 1, the angle's class and the width's class (``sgcli.grasp.bins``).
Patches are drawn worst first so the best grasp wins where they overlap.
Background: quality 0, angle = the bin of 0 degrees, width = class 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from sgcli.geometry.camera import pixels_to_mm
from sgcli.grasp.bins import Bins
from sgcli.structures import rectangles

MAX_GRASPS_PER_OBJECT = 300
DEPTH_SCALE_M = 0.1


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


def head_inputs(depth: np.ndarray, heatmap: np.ndarray, grid: WorkGrid) -> np.ndarray:
    """(2, Hp, Wp) float32: centred depth and the heatmap in [0, 1].

    Args:
        depth: (H, W) float32 metres, NaN = invalid.
        heatmap: (h, w) uint8 (255 = 1) or float in [0, 1], any size of the frame's aspect.
    """
    valid = np.isfinite(depth)
    median = float(np.median(depth[valid])) if valid.any() else 0.0
    centred = np.where(valid, (depth - median) / DEPTH_SCALE_M, 0.0).astype(np.float32)
    centred = np.clip(centred, -5.0, 5.0)
    heat = heatmap.astype(np.float32) / 255.0 if heatmap.dtype == np.uint8 else heatmap.astype(np.float32)
    return np.stack(
        [grid.resize(centred, cv2.INTER_AREA), grid.resize(heat, cv2.INTER_LINEAR)]
    ).astype(np.float32)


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
    z = np.array([centre_depth(depth, x, y) for x, y in rects[:, :2]])
    median = np.nanmedian(depth) if np.isfinite(depth).any() else np.nan
    z = np.where(np.isfinite(z), z, median)
    return pixels_to_mm(rects[:, 3], z, fx)


def grasp_targets(
    rects: np.ndarray,
    scores: np.ndarray,
    widths: np.ndarray,
    grid: WorkGrid,
    bins: Bins,
    max_grasps: int = MAX_GRASPS_PER_OBJECT,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quality, angle and width class maps (Hp, Wp) int64 of one target's grasps.

    Args:
        rects: (N, 5) frame-pixel rectangles of the target object(s).
        scores: (N,) higher is better; the best ``max_grasps`` are drawn.
        widths: (N,) opening widths in the bins' unit.
    """
    shape = (grid.padded_height, grid.padded_width)
    quality = np.zeros(shape, np.uint8)
    angle = np.full(shape, bins.angle_background, np.uint8)
    width = np.zeros(shape, np.uint8)
    rects = np.asarray(rects, np.float64).reshape(-1, 5)
    if len(rects):
        order = np.argsort(-np.asarray(scores), kind="stable")[:max_grasps][::-1]  # worst first
        grid_rects = grid.to_grid(rects[order])
        patches = grid_rects.copy()
        patches[:, 3] = np.maximum(grid_rects[:, 3] / 3.0, 1.0)
        patches[:, 4] = np.maximum(grid_rects[:, 4] / 2.0, 1.0)
        corners = rectangles.to_corners(patches)
        angle_k = bins.angle_class(grid_rects[:, 2])
        width_k = bins.width_class(np.asarray(widths)[order])
        for poly, a, w in zip(corners, angle_k, width_k):
            pts = np.round(poly).astype(np.int32)
            cv2.fillPoly(quality, [pts], 1)
            cv2.fillPoly(angle, [pts], int(a))
            cv2.fillPoly(width, [pts], int(w))
    return quality.astype(np.int64), angle.astype(np.int64), width.astype(np.int64)
