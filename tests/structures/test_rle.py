"""COCO RLE helpers on frames with many masks (pycocotools' area overflows past 255 under numpy 2)."""

from __future__ import annotations

import numpy as np

from sgcli.structures import rle
from sgcli.structures.proposals import Proposals


def many_masks(n: int, height: int = 40, width: int = 50) -> np.ndarray:
    rng = np.random.default_rng(0)
    masks = np.zeros((n, height, width), bool)
    for i in range(n):
        y, x = rng.integers(0, height - 5), rng.integers(0, width - 5)
        masks[i, y : y + 1 + i % 5, x : x + 1 + (i // 5) % 5] = True
    return masks


def test_area_and_boxes_of_more_than_255_masks():
    masks = many_masks(700)
    rles = rle.encode(masks)
    np.testing.assert_array_equal(rle.area(rles), masks.sum(axis=(1, 2)))
    boxes = rle.bbox(rles)
    ys, xs = np.nonzero(masks[300])
    np.testing.assert_array_equal(boxes[300], [xs.min(), ys.min(), np.ptp(xs) + 1, np.ptp(ys) + 1])
    proposals = Proposals(40, 50, rles, np.ones(700), np.ones(700), np.full((700, 2), np.nan))
    assert proposals.areas.shape == (700,) and int(proposals.areas[699]) == int(masks[699].sum())
