"""COCO run-length encoding, the one format masks are stored and exchanged in.

pycocotools' RLE: a mask (H, W) is read in column-major (Fortran) order and
stored as alternating run lengths starting with a run of zeros; "compressed"
RLE packs those counts into an ASCII string (``{"size": [H, W], "counts":
b"..."}``). Every mask in a cache, in a COCO results JSON and in a
``Proposals`` record is such a dict. This module wraps the few pycocotools
calls the project needs, so none other needs to know the array layout.
"""

from __future__ import annotations

import numpy as np
from pycocotools import mask as mask_utils


def encode(masks: np.ndarray) -> list[dict]:
    """(N, H, W) or (H, W) bool masks -> compressed RLE dicts (counts as bytes)."""
    masks = np.asarray(masks, dtype=bool)
    if masks.ndim == 2:
        masks = masks[None]
    if len(masks) == 0:
        return []
    return mask_utils.encode(np.asfortranarray(masks.transpose(1, 2, 0).astype(np.uint8)))


def decode(rles: list[dict]) -> np.ndarray:
    """Compressed RLE dicts -> (N, H, W) bool masks."""
    if not rles:
        raise ValueError("decode needs at least one RLE")
    return mask_utils.decode(list(rles)).transpose(2, 0, 1).astype(bool)


def decode_one(rle: dict) -> np.ndarray:
    """One compressed RLE -> (H, W) bool."""
    return mask_utils.decode(rle).astype(bool)


#: pycocotools 2.0.x ``area`` overflows on 256 or more RLEs under numpy 2 (a uint8 count)
_AREA_CHUNK = 255


def area(rles: list[dict]) -> np.ndarray:
    """Pixel count of each mask, (N,) int64 (any N: pycocotools is called 255 masks at a time)."""
    rles = list(rles)
    if not rles:
        return np.zeros(0, np.int64)
    parts = [mask_utils.area(rles[i : i + _AREA_CHUNK]) for i in range(0, len(rles), _AREA_CHUNK)]
    return np.concatenate([np.asarray(p, dtype=np.int64).reshape(-1) for p in parts])


def bbox(rles: list[dict]) -> np.ndarray:
    """COCO boxes ``[x, y, w, h]`` of each mask, (N, 4) float32 pixels."""
    if not rles:
        return np.zeros((0, 4), np.float32)
    return np.asarray(mask_utils.toBbox(list(rles)), dtype=np.float32).reshape(-1, 4)


def intersection_area(rles: list[dict], other: dict) -> np.ndarray:
    """Pixels each mask shares with ``other``, (N,) int64."""
    return np.array(
        [int(mask_utils.area(mask_utils.merge([r, other], intersect=True))) for r in rles], np.int64
    )


def iou_matrix(a: list[dict], b: list[dict]) -> np.ndarray:
    """Mask IoU of every pair, (len(a), len(b)) float64."""
    if not a or not b:
        return np.zeros((len(a), len(b)))
    return np.asarray(mask_utils.iou(list(a), list(b), [0] * len(b)), dtype=np.float64).reshape(
        len(a), len(b)
    )


def to_json(rle: dict) -> dict:
    """An RLE with ``counts`` as str, for JSON files."""
    counts = rle["counts"]
    return {
        "size": list(rle["size"]),
        "counts": counts.decode("ascii") if isinstance(counts, bytes) else counts,
    }


def from_json(rle: dict) -> dict:
    """An RLE read from JSON (str counts, or uncompressed list counts) -> compressed, bytes counts."""
    height, width = rle["size"]
    counts = rle["counts"]
    if isinstance(counts, list):
        return mask_utils.frPyObjects(rle, height, width)
    return {
        "size": [int(height), int(width)],
        "counts": counts.encode("ascii") if isinstance(counts, str) else counts,
    }
