"""OpenCV's GrabCut (Rother et al. 2004), seeded and deterministic: one place for both of its users.

- ``sgcli.support.grabcut_box_mask``: a box support's mask without SAM (seeded by the box).
- the classic segmentator's small objects (``sgcli.segment.classic.rgbd``): a flat object's
  region, found from depth, is cut again by colour (seeded by the region).

GrabCut's k-means initialisation draws from OpenCV's global RNG; it is seeded 0
before every call, so the same input gives the same mask.
"""

from __future__ import annotations

import cv2
import numpy as np


def grabcut_foreground(
    rgb: np.ndarray,
    labels: np.ndarray | None = None,
    rect: tuple[int, int, int, int] | None = None,
    iterations: int = 5,
) -> np.ndarray:
    """(H, W) bool foreground of a GrabCut on ``rgb``, seeded by ``labels`` or by ``rect``.

    Args:
        rgb: (H, W, 3) uint8 RGB (converted to OpenCV's BGR here).
        labels: (H, W) uint8 of ``cv2.GC_BGD``, ``GC_FGD``, ``GC_PR_BGD``,
            ``GC_PR_FGD`` (the mask initialisation); None with ``rect``.
        rect: x, y, w, h: outside is background, inside probably foreground.
    """
    image = np.ascontiguousarray(rgb[..., ::-1])
    work = np.zeros(rgb.shape[:2], np.uint8) if labels is None else labels.copy()
    bgd, fgd = np.zeros((1, 65), np.float64), np.zeros((1, 65), np.float64)
    cv2.setRNGSeed(0)
    if labels is None:
        cv2.grabCut(image, work, rect, bgd, fgd, iterations, cv2.GC_INIT_WITH_RECT)
    else:
        cv2.grabCut(image, work, None, bgd, fgd, iterations, cv2.GC_INIT_WITH_MASK)
    return (work == cv2.GC_FGD) | (work == cv2.GC_PR_FGD)
