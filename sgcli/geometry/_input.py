"""Argument checking shared by the geometry modules: arrays of rectangles as float64.

Every rectangle is ``(x, y, theta, w, h)`` as defined in
:mod:`sgcli.structures.rectangles` (centre in pixels, x = column, y = row with
image y down; ``theta`` counter-clockwise on screen; ``w`` the opening,
``h`` the jaw); corners always come from :func:`rectangles.to_corners`.
A rectangle is *proper* when it is finite with ``w > 0`` and ``h > 0``.
"""

from __future__ import annotations

import numpy as np


def _as_rects(rects: np.ndarray, name: str) -> np.ndarray:
    """Any array of rectangles -> (N, 5) float64."""
    arr = np.asarray(rects, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != 5:
        raise ValueError(f"{name}: expected rectangles of shape (5,) or (N, 5), got {arr.shape}")
    return arr.reshape(-1, 5)


def _as_rect(rect: np.ndarray, name: str) -> np.ndarray:
    """One rectangle -> (5,) float64."""
    arr = np.asarray(rect, dtype=np.float64)
    if arr.size != 5:
        raise ValueError(f"{name}: expected one rectangle of shape (5,), got {arr.shape}")
    return arr.reshape(5)


def _status(rects: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(finite, proper) masks of (N, 5) rectangles: proper = finite with w > 0 and h > 0."""
    finite = np.isfinite(rects).all(axis=1)
    with np.errstate(invalid="ignore"):
        proper = finite & (rects[:, 3] > 0) & (rects[:, 4] > 0)
    return finite, proper
