"""The paper's candidate filter on hand-made masks."""

from __future__ import annotations

import numpy as np
import pytest

from sgcli.errors import ConfigError
from sgcli.segment.candidate_filter import FilterConfig, fill_plane, filter_candidates
from sgcli.structures import rle as rle_utils
from sgcli.structures.proposals import Proposals, heatmap_shape, soft_heatmap


def proposals(masks: list[np.ndarray]) -> Proposals:
    h, w = masks[0].shape
    n = len(masks)
    return Proposals(h, w, rle_utils.encode(np.stack(masks)), np.ones(n), np.ones(n), np.zeros((n, 2)))


def scene():
    """A 100x200 frame: a table (rows 20-99) with two object holes, a floor above it."""
    h, w = 100, 200
    table = np.zeros((h, w), bool)
    table[20:, :] = True
    on_table = np.zeros((h, w), bool)
    on_table[40:60, 50:80] = True  # 600 px, inside the table's outline
    table &= ~on_table
    edge_object = np.zeros((h, w), bool)
    edge_object[10:30, 100:120] = True  # 400 px, half above the table edge
    table &= ~edge_object
    off_table = np.zeros((h, w), bool)
    off_table[0:15, 0:40] = True  # 600 px on the floor
    tiny = np.zeros((h, w), bool)
    tiny[70:74, 150:154] = True  # 16 px < 0.3 % of 20,000
    return [on_table, table, edge_object, off_table, tiny]


def test_rule_of_the_paper():
    result = filter_candidates(proposals(scene()))
    assert result.plane_index == 1  # the largest mask is the plane, never a candidate
    # on_table stays; edge_object has exactly half inside -> stays; off_table and tiny go.
    assert result.keep.tolist() == [0, 2]
    plane = rle_utils.decode_one(result.plane_rle)
    assert plane[50, 60]  # the object's hole is filled


def test_thresholds_are_options():
    masks = scene()
    assert filter_candidates(proposals(masks), FilterConfig(min_inside=0.6)).keep.tolist() == [0]
    assert filter_candidates(proposals(masks), FilterConfig(min_area=0.0)).keep.tolist() == [0, 2, 4]
    assert filter_candidates(proposals(masks), FilterConfig(enabled=False)).keep.tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(ConfigError):
        FilterConfig(plane_fill="blur")


def test_plane_fill_modes():
    plane = np.ones((50, 50), bool)
    plane[20:30, 20:30] = False  # a hole
    plane[0:10, 20:30] = False  # a notch at the border
    holes = fill_plane(plane, "holes")
    hull = fill_plane(plane, "convex-hull")
    assert holes[25, 25] and hull[25, 25]
    assert not holes[5, 25] and hull[5, 25]


def test_soft_heatmap_matches_the_mask():
    mask = np.zeros((120, 160), bool)
    mask[30:90, 40:100] = True
    heat = soft_heatmap(mask)
    assert heat.shape == heatmap_shape(120, 160) == (192, 256) and heat.dtype == np.uint8
    assert heat[96, 112] == 255 and heat[5, 5] == 0
    binary = heat >= 128
    assert abs(binary.mean() - mask.mean()) < 0.01


def flat_scene():
    """The scene plus three small candidates (40 px: under 0.3 % of the frame, over 0.1 %) and a depth map:
    the table 1 m from the camera, facing it; ``raised`` stands 10 mm above it, ``level`` lies on it
    (a patch of other colour), ``split`` is raised but in two pieces."""
    masks = scene()
    raised, level, split = (np.zeros((100, 200), bool) for _ in range(3))
    raised[80:84, 20:30] = True
    level[80:84, 60:70] = True
    split[80:82, 100:110] = True
    split[90:92, 100:110] = True
    depth = np.full((100, 200), 1.0, np.float32)
    depth[raised | split] = 0.99
    for m in masks[:1] + masks[2:]:  # the objects stand above the table too
        depth[m] = 0.95
    K = np.array([[200.0, 0, 100], [0, 200.0, 50], [0, 0, 1]])
    return masks + [raised, level, split], depth, K


def test_flat_objects_rule():
    """With depth, a small candidate standing above the plane, in one piece, is kept; a patch at the
    table's height or in two pieces is not; without depth, or with the rule at 0, the paper's rule alone."""
    masks, depth, K = flat_scene()
    p = proposals(masks)
    config = FilterConfig(flat_min_area=0.001)
    assert filter_candidates(p, config, depth, K).keep.tolist() == [0, 2, 5]
    assert filter_candidates(p, config).keep.tolist() == [0, 2]
    assert filter_candidates(p, FilterConfig(flat_min_area=0.0), depth, K).keep.tolist() == [0, 2]
    assert filter_candidates(p, FilterConfig(flat_min_area=0.004), depth, K).keep.tolist() == [0, 2]
    depth_low = depth.copy()
    depth_low[masks[5]] = 0.998  # 2 mm: within the table's noise
    assert filter_candidates(p, config, depth_low, K).keep.tolist() == [0, 2]
    with pytest.raises(ConfigError, match="flat-min-area"):
        FilterConfig(flat_min_area=1.5)


def test_flat_objects_default_is_the_segmentators():
    """None takes the segmentator's floor: classic's 0.001, the paper's rule (0) for SAM and coco-json."""
    from sgcli.segment.classic import ClassicSegmentator
    from sgcli.segment.coco_json import CocoJsonSegmentator
    from sgcli.segment.sam import SamSegmentator

    assert FilterConfig().flat_min_area is None
    assert FilterConfig().for_segmentator(ClassicSegmentator.flat_min_area).flat_min_area == 0.001
    assert FilterConfig().for_segmentator(SamSegmentator.flat_min_area).flat_min_area == 0.0
    assert FilterConfig().for_segmentator(CocoJsonSegmentator.flat_min_area).flat_min_area == 0.0
    assert FilterConfig(flat_min_area=0.0).for_segmentator(0.001).flat_min_area == 0.0
    masks, depth, K = flat_scene()
    assert filter_candidates(proposals(masks), FilterConfig(), depth, K).keep.tolist() == [0, 2]


def test_flat_objects_rule_skips_parts_of_kept_candidates():
    """A small raised candidate inside a candidate the area rule kept (a tall object's top face) is a
    part of that object, not a flat object of its own."""
    masks, depth, K = flat_scene()
    top = np.zeros((100, 200), bool)
    top[42:46, 52:62] = True  # 40 px inside ``on_table`` (0), which stands 50 mm up
    p = proposals(masks + [top])
    assert filter_candidates(p, FilterConfig(flat_min_area=0.001), depth, K).keep.tolist() == [0, 2, 5]
    assert filter_candidates(p, FilterConfig(flat_min_area=0.001, flat_overlap=1.0), depth, K).keep.tolist() == [0, 2, 5, 8]
