"""Masked crops: the image an embedder sees of one mask (METHOD.md section 1.3).

The image with every pixel outside the mask set to the background colour,
cropped to the mask's box plus a margin, padded to a square with the
background, resized to the embedder's input size. The paper gives the
procedure but not the margin: the default is 10 % of the box's longer side on
each side (an assumption, ``CropConfig.margin``). Normalisation (ImageNet mean
and std for the ViTs) belongs to the embedder.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np

from sgcli.errors import ConfigError


@dataclass(frozen=True)
class CropConfig:
    """How a mask becomes an embedder input."""

    margin: float = 0.1  # box margin on each side, fraction of the box's longer side
    background: tuple[int, int, int] = (0, 0, 0)  # RGB of pixels outside the mask (paper: black)
    square: bool = True  # pad the box to a square before resizing (keeps the aspect)

    def __post_init__(self) -> None:
        if not 0 <= self.margin <= 2:
            raise ConfigError(f"--crop-margin must be in [0, 2], got {self.margin}")

    def to_json(self) -> dict:
        return asdict(self)


def masked_crop(
    rgb: np.ndarray, mask: np.ndarray, size: int, config: CropConfig = CropConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """One mask's crop.

    Args:
        rgb: (H, W, 3) uint8 image.
        mask: (H, W) bool, not empty.
        size: side of the output in pixels.

    Returns:
        crop (size, size, 3) uint8 with the background outside the mask, and
        its mask (size, size) bool.
    """
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        raise ValueError("masked_crop of an empty mask")
    x0, x1, y0, y1 = xs.min(), xs.max() + 1, ys.min(), ys.max() + 1
    side = max(x1 - x0, y1 - y0)
    pad = int(round(config.margin * side))
    if config.square:
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        half = side / 2 + pad
        x0, x1 = int(np.floor(cx - half)), int(np.ceil(cx + half))
        y0, y1 = int(np.floor(cy - half)), int(np.ceil(cy + half))
        # Keep exactly square after rounding.
        extent = max(x1 - x0, y1 - y0)
        x1, y1 = x0 + extent, y0 + extent
    else:
        x0, x1, y0, y1 = x0 - pad, x1 + pad, y0 - pad, y1 + pad
    h, w = mask.shape
    out_h, out_w = y1 - y0, x1 - x0
    canvas = np.empty((out_h, out_w, 3), np.uint8)
    canvas[:] = np.asarray(config.background, np.uint8)
    canvas_mask = np.zeros((out_h, out_w), bool)
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    region = mask[sy0:sy1, sx0:sx1]
    target = canvas[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0]
    target[region] = rgb[sy0:sy1, sx0:sx1][region]
    canvas_mask[sy0 - y0 : sy1 - y0, sx0 - x0 : sx1 - x0] = region
    interpolation = cv2.INTER_AREA if max(out_h, out_w) > size else cv2.INTER_LINEAR
    crop = cv2.resize(canvas, (size, size), interpolation=interpolation)
    crop_mask = cv2.resize(canvas_mask.astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST) > 0
    return crop, crop_mask


def masked_crops(
    rgb: np.ndarray, masks: np.ndarray, size: int, config: CropConfig = CropConfig()
) -> tuple[np.ndarray, np.ndarray]:
    """Crops of several masks of one image: (N, size, size, 3) uint8 and (N, size, size) bool."""
    crops = np.zeros((len(masks), size, size, 3), np.uint8)
    crop_masks = np.zeros((len(masks), size, size), bool)
    for i, mask in enumerate(masks):
        crops[i], crop_masks[i] = masked_crop(rgb, mask, size, config)
    return crops, crop_masks
