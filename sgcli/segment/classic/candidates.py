"""Candidate masks before encoding, and their packing into a :class:`Proposals` record.

Both paths produce :class:`Candidate` lists, the plane first and then objects
best first; :func:`pack` drops near-duplicates (IoU above ``dedupe_iou`` with
an earlier, better one), caps them at ``max_proposals`` and encodes them.
When the budget is tight, candidates mostly off the table's convex hull (a
robot, a shelf) go last: the paper's filter drops them anyway. Stability is 1;
the point is the mask pixel nearest the mask's centroid; heatmaps are soft
masks (``soft_heatmap``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.segment.classic.config import ClassicConfig
from sgcli.segment.classic.regions import convex_hull, inner_point
from sgcli.structures import rle as rle_utils
from sgcli.structures.proposals import Proposals, heatmap_shape, soft_heatmap


@dataclass
class Candidate:
    """One proposal before encoding: a full-resolution mask and its score."""

    mask: np.ndarray  # (H, W) bool
    score: float


def pack(c: ClassicConfig, height: int, width: int, candidates: list[Candidate]) -> Proposals:
    """Dedupe, cap and encode candidates (plane first) into a :class:`Proposals`."""
    if len(candidates) > c.max_proposals:
        # over budget: candidates mostly off the table's hull go last (the filter drops them)
        hull = convex_hull(candidates[0].mask)
        rest = candidates[1:]
        on = [2 * (cd.mask & hull).sum() >= cd.mask.sum() for cd in rest]
        candidates = [candidates[0]] + [cd for cd, o in zip(rest, on) if o]
        candidates += [cd for cd, o in zip(rest, on) if not o]
    kept: list[Candidate] = []
    kept_rles: list[dict] = []
    for cand in candidates:
        if len(kept) >= c.max_proposals:
            break
        if not cand.mask.any():
            continue
        rle = rle_utils.encode(cand.mask)[0]
        if kept_rles and rle_utils.iou_matrix([rle], kept_rles).max() > c.dedupe_iou:
            continue
        kept.append(cand)
        kept_rles.append(rle)
    points = np.full((len(kept), 2), np.nan, np.float32)
    hs, ws = heatmap_shape(height, width)
    heatmaps = np.zeros((len(kept), hs, ws), np.uint8)
    for i, cand in enumerate(kept):
        points[i] = inner_point(cand.mask)
        heatmaps[i] = soft_heatmap(cand.mask)
    return Proposals(
        height,
        width,
        kept_rles,
        np.array([cd.score for cd in kept], np.float32),
        np.ones(len(kept), np.float32),
        points,
        heatmaps,
    )
