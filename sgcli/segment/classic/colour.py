"""The colour-only path: proposals from the RGB image alone (no depth, or depth mostly invalid).

Used for frames without depth (e.g. OCID), at a working resolution of
``work_side`` px (:func:`colour_candidates`): watershed superpixels (a seed
grid flooded over colour edges, :func:`superpixels`) and their adjacency graph
(:func:`adjacency_graph`); the table is the largest set of superpixels linked
by similar mean colour and a weak boundary (single linkage, so the colour may
drift slowly with the light across the table) and is the plane proposal. The
superpixels off it are merged bottom-up (average linkage on mean Lab colour,
the closest adjacent pair first, :func:`merge_hierarchy`) at two superpixel
sizes; every region of these hierarchies of a plausible size is a candidate,
ranked by its persistence (the colour distance between the merge that formed
it and the one that absorbed it), plus the blobs the table region encloses
(object clusters standing on it). Regions mostly inside the table's convex
hull come first, so that the proposal budget (``max_proposals``) is not spent
on the wall and the floor, which the paper's filter drops anyway. The merge
loop runs once per superpixel over small arrays.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from sgcli.segment.classic.candidates import Candidate
from sgcli.segment.classic.config import ClassicConfig
from sgcli.segment.classic.regions import (
    colour_gradient,
    convex_hull,
    fill_holes,
    kernel,
    largest_blob,
    solidity,
    to_lab,
    touching_pairs,
)


def colour_candidates(c: ClassicConfig, rgb: np.ndarray) -> list[Candidate]:
    """Colour-only proposals: the table region, then hierarchy regions off it (best first)."""
    h, w = rgb.shape[:2]
    s = min(1.0, c.work_side / max(h, w))
    ws, hs = max(8, int(round(w * s))), max(8, int(round(h * s)))
    small = cv2.resize(rgb, (ws, hs), interpolation=cv2.INTER_AREA) if s < 1 else rgb
    small = cv2.bilateralFilter(small, 5, 20, 5)
    lab = to_lab(small, c.lightness_weight)
    grad = colour_gradient(lab)
    total = float(hs * ws)
    min_px = c.min_region * total

    # the plane: the largest region of superpixels linked by similar colour and weak edges
    # (single linkage: the table's colour may drift slowly with the light across it)
    sp = superpixels(small, c.superpixel_px)
    means, sizes, pairs, lengths, gsum = adjacency_graph(sp, lab, grad)
    n_sp = len(means)
    dist = np.linalg.norm(means[pairs[:, 0]] - means[pairs[:, 1]], axis=1)
    dist += c.plane_edge_weight * gsum / np.maximum(lengths, 1.0)
    link = pairs[dist <= c.plane_link_delta]
    graph = coo_matrix((np.ones(len(link)), (link[:, 0], link[:, 1])), shape=(n_sp, n_sp))
    _, comp = connected_components(graph, directed=False)
    comp_size = np.bincount(comp, sizes)
    plane_small = (comp == int(np.argmax(comp_size)))[sp]
    plane_small = cv2.morphologyEx(plane_small.astype(np.uint8), cv2.MORPH_OPEN, kernel(3))
    plane_small = largest_blob(plane_small.astype(bool))
    plane = cv2.resize(plane_small.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
    plane = plane.astype(bool)
    plane_area = int(plane.sum())

    # objects: regions of a hierarchy over the superpixels off the plane, at several scales
    # scored: (score, superpixel map, member ids) or (score, mask, None)
    # (a tuple's last item: whether most of it lies in the table's convex hull)
    scored: list[tuple[float, np.ndarray, np.ndarray | None, bool]] = []
    table_hull = convex_hull(plane_small)
    for step in c.superpixel_scales:
        sp = superpixels(small, step)
        means, sizes, pairs, lengths, gsum = adjacency_graph(sp, lab, grad)
        on_plane = np.bincount(sp.ravel(), plane_small.ravel(), len(means)) > 0.5 * sizes
        in_hull = np.bincount(sp.ravel(), table_hull.ravel(), len(means))
        off = ~on_plane[pairs].any(axis=1)
        nodes = merge_hierarchy(means, sizes, pairs[off], lengths[off], gsum[off], c.edge_weight)
        for nd in nodes:
            members = nd["members"]
            if not min_px <= nd["size"] <= c.max_region * total or on_plane[members].any():
                continue
            life = min(nd["death"], c.persistence_cap) - nd["birth"]
            inside = 2 * in_hull[members].sum() >= nd["size"]
            scored.append((1.0 - math.exp(-max(life, 0.0) / 10.0), sp, members, inside))
    # object clusters: blobs the plane region encloses
    blobs = convex_hull(plane_small) & ~plane_small
    blobs = cv2.morphologyEx(blobs.astype(np.uint8), cv2.MORPH_OPEN, kernel(3))
    n, labels, stats, _ = cv2.connectedComponentsWithStats(blobs, connectivity=8)
    for i in range(1, n):
        if stats[i, cv2.CC_STAT_AREA] >= min_px:
            mask = labels == i
            scored.append((0.5 * math.sqrt(solidity(mask)), mask, None, True))
    candidates = [Candidate(plane, 1.0)]
    # the budget goes to regions on the table first: the filter drops the others anyway
    # and to regions of at least ``budget_region`` (the filter's default minimum area)
    def big(t) -> bool:
        size = t[1].sum() if t[2] is None else np.isin(t[1], t[2]).sum()
        return size >= c.budget_region * total

    ranked = sorted(scored, key=lambda t: (not t[3], -t[0]))
    ranked = [t for t in ranked if big(t)] + [t for t in ranked if not big(t)]
    regions: list[tuple[float, np.ndarray, bool]] = []  # (score, working-size mask, on the table)
    for score, mask, members, inside in ranked[: c.max_proposals + 20]:
        if members is not None:
            lut = np.zeros(int(mask.max()) + 1, bool)
            lut[members] = True
            mask = lut[mask]
        regions.append((score, fill_holes(largest_blob(mask)), inside))
    if c.group_faces:
        unions = face_unions(c, [r for r in regions if r[2]])
        big = [r[1].sum() >= c.budget_region * total for r in regions]
        big_first = [r for r, b in zip(regions, big) if b]
        rest = [r for r, b in zip(regions, big) if not b]
        regions = sorted(big_first + unions, key=lambda r: (not r[2], -r[0])) + rest
    for score, mask, _ in regions:
        full = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST)
        if 0 < full.sum() < plane_area:
            candidates.append(Candidate(full.astype(bool), max(0.01, score)))
    return candidates


def face_unions(
    c: ClassicConfig, regions: list[tuple[float, np.ndarray, bool]]
) -> list[tuple[float, np.ndarray, bool]]:
    """Unions of two regions that look like two faces (or two printed parts) of one object.

    A printed box comes out of the colour hierarchy as its faces or its print's
    colour patches: they do not merge by colour before the box merges with its
    neighbours. Two regions are joined when they barely overlap (under a tenth
    of the smaller), share a boundary of at least ``group_shared`` of the
    smaller one's outline, and their union is compact: solidity at least
    ``group_solidity`` and no less than the less compact part's (two faces of
    a box make a box; an object and the one beside it make an L or a
    notch). Each union is scored as the mean of its parts (the lower of the two put
    the unions past the proposal budget).

    Args:
        regions: (score, (h, w) bool working-size mask, on the table).
    """
    k3 = kernel(3)
    masks = [m for _, m, _ in regions]
    areas = [int(m.sum()) for m in masks]
    rings = [cv2.dilate(m.astype(np.uint8), k3).astype(bool) & ~m for m in masks]
    boxes = [cv2.boundingRect(r.astype(np.uint8)) for r in rings]
    outlines = [int(r.sum()) for r in rings]
    compact = [solidity(m) for m in masks]
    out = []
    for i, j in touching_pairs(boxes):
        (xi, yi, wi, hi), (xj, yj, wj, hj) = boxes[i], boxes[j]
        # the work on the two boxes' joint extent only
        x0, y0 = min(xi, xj), min(yi, yj)
        win = (slice(y0, max(yi + hi, yj + hj)), slice(x0, max(xi + wi, xj + wj)))
        a, b = masks[i][win], masks[j][win]
        if (a & b).sum() > 0.1 * min(areas[i], areas[j]):
            continue
        outline = outlines[i] if areas[i] <= areas[j] else outlines[j]
        if (rings[i][win] & b).sum() < c.group_shared * outline:
            continue
        s = solidity(a | b)
        if s < c.group_solidity or s < min(compact[i], compact[j]):
            continue
        out.append((0.5 * (regions[i][0] + regions[j][0]), masks[i] | masks[j], True))
    return out


def adjacency_graph(
    sp: np.ndarray, lab: np.ndarray, grad: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The region adjacency graph of superpixels.

    Args:
        sp: (h, w) int32 superpixel ids 0..n-1; lab: (h, w, 3); grad: (h, w).

    Returns:
        means (n, 3) Lab, sizes (n,) px, pairs (E, 2) adjacent ids (a < b),
        boundary lengths (E,) px and boundary gradient sums (E,).
    """
    n = int(sp.max()) + 1
    flat = sp.ravel()
    sizes = np.bincount(flat, minlength=n).astype(np.float64)
    means = (
        np.stack([np.bincount(flat, lab[..., k].ravel(), n) for k in range(3)], axis=1)
        / np.maximum(sizes, 1)[:, None]
    )
    a = np.concatenate([sp[:, :-1].ravel(), sp[:-1].ravel()]).astype(np.int64)
    b = np.concatenate([sp[:, 1:].ravel(), sp[1:].ravel()]).astype(np.int64)
    g = np.concatenate(
        [
            np.maximum(grad[:, :-1], grad[:, 1:]).ravel(),
            np.maximum(grad[:-1], grad[1:]).ravel(),
        ]
    )
    cross = a != b
    lo, hi = np.minimum(a[cross], b[cross]), np.maximum(a[cross], b[cross])
    keys, inverse = np.unique(lo * n + hi, return_inverse=True)
    lengths = np.bincount(inverse).astype(np.float64)
    gsum = np.bincount(inverse, g[cross]).astype(np.float64)
    pairs = np.stack([keys // n, keys % n], axis=1)
    return means, sizes, pairs, lengths, gsum


def superpixels(image: np.ndarray, step: int) -> np.ndarray:
    """Watershed superpixels: a grid of seeds ``step`` px apart flooded over colour edges.

    Args:
        image: (h, w, 3) uint8 (smoothed) colour image; step: seed spacing (px).

    Returns:
        (h, w) int32 superpixel ids 0..n-1 (compact: every id used).
    """
    h, w = image.shape[:2]
    gy, gx = max(1, round(h / step)), max(1, round(w / step))
    markers = np.zeros((h, w), np.int32)
    yc = ((np.arange(gy) + 0.5) * h / gy).astype(int)
    xc = ((np.arange(gx) + 0.5) * w / gx).astype(int)
    markers[np.ix_(yc, xc)] = np.arange(1, gy * gx + 1).reshape(gy, gx)
    cv2.watershed(np.ascontiguousarray(image), markers)
    labels = markers.astype(np.float32)
    for _ in range(3):  # the -1 watershed lines join a neighbouring superpixel
        line = labels <= 0
        if not line.any():
            break
        grown = cv2.dilate(np.where(line, 0, labels).astype(np.float32), kernel(3))
        labels = np.where(line, grown, labels)
    labels = np.maximum(labels, 1).astype(np.int32)
    _, compact = np.unique(labels, return_inverse=True)
    return compact.reshape(h, w).astype(np.int32)


def merge_hierarchy(
    means: np.ndarray,
    sizes: np.ndarray,
    pairs: np.ndarray,
    lengths: np.ndarray,
    gsum: np.ndarray,
    edge_weight: float,
) -> list[dict]:
    """Average-linkage merging of adjacent regions, the most similar pair first.

    The distance of two regions is the distance of their mean colours plus
    ``edge_weight`` times the mean colour gradient along their shared boundary.

    Args:
        means: (n, 3) mean weighted Lab of each superpixel; sizes: (n,) pixels;
        pairs: (E, 2) adjacent superpixel ids; lengths, gsum: (E,) boundary
        length and gradient sum of each pair.

    Returns:
        every node of the merge tree (leaves first): dict with ``members``
        (superpixel ids), ``size``, ``birth`` (distance of the merge that
        formed it, 0 for leaves) and ``death`` (of the merge that absorbed it,
        inf for the roots).
    """
    n = len(means)
    cap = 2 * n
    mean = np.zeros((cap, 3))
    mean[:n] = means
    size = np.zeros(cap)
    size[:n] = sizes
    nodes = [
        {"members": np.array([i]), "size": float(sizes[i]), "birth": 0.0, "death": math.inf}
        for i in range(n)
    ]
    edges = pairs.astype(np.int64).reshape(-1, 2).copy()
    length = np.asarray(lengths, np.float64).copy()
    grad_sum = np.asarray(gsum, np.float64).copy()

    def distance(e: np.ndarray, ln: np.ndarray, gs: np.ndarray) -> np.ndarray:
        colour = np.linalg.norm(mean[e[:, 0]] - mean[e[:, 1]], axis=1)
        return colour + edge_weight * gs / np.maximum(ln, 1.0)

    weights = distance(edges, length, grad_sum)
    while len(edges):
        k = int(np.argmin(weights))
        a, b, wgt = int(edges[k, 0]), int(edges[k, 1]), float(weights[k])
        new = len(nodes)
        size[new] = size[a] + size[b]
        mean[new] = (mean[a] * size[a] + mean[b] * size[b]) / size[new]
        nodes[a]["death"] = nodes[b]["death"] = wgt
        nodes.append(
            {
                "members": np.concatenate([nodes[a]["members"], nodes[b]["members"]]),
                "size": float(size[new]),
                "birth": wgt,
                "death": math.inf,
            }
        )
        hit = (edges == a) | (edges == b)
        touch = hit.any(axis=1)
        edges[hit] = new
        keep = edges[:, 0] != edges[:, 1]
        edges, touch = edges[keep], touch[keep]
        length, grad_sum, weights = length[keep], grad_sum[keep], weights[keep]
        if not touch.any():
            continue
        # the merged node's edges to one neighbour are summed into one
        t_edges = np.sort(edges[touch], axis=1)
        keys, inverse = np.unique(t_edges[:, 0] * cap + t_edges[:, 1], return_inverse=True)
        merged = np.stack([keys // cap, keys % cap], axis=1)
        m_len = np.bincount(inverse, length[touch])
        m_grad = np.bincount(inverse, grad_sum[touch])
        edges = np.concatenate([edges[~touch], merged])
        length = np.concatenate([length[~touch], m_len])
        grad_sum = np.concatenate([grad_sum[~touch], m_grad])
        weights = np.concatenate([weights[~touch], distance(merged, m_len, m_grad)])
    return nodes
