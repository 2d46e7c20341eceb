"""Ground-truth heatmaps and the decoder: a target map decodes back to its grasp."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from sgcli.geometry.matching import any_match, point_in_any
from sgcli.grasp.bins import Bins
from sgcli.grasp.decode import decode_grasp
from sgcli.grasp.targets import WorkGrid, grasp_targets, grasp_widths


def one_hot_logits(classes: np.ndarray, n: int) -> np.ndarray:
    """(H, W) class map -> (n, H, W) logits that argmax to it."""
    logits = np.full((n, *classes.shape), -10.0, np.float32)
    np.put_along_axis(logits, classes[None], 10.0, axis=0)
    return logits


@pytest.mark.parametrize("unit", ["mm", "px"])
@pytest.mark.parametrize("theta", [0.0, 0.4, -1.2, 1.5])
def test_target_decodes_to_its_rectangle(unit, theta):
    h, w = 480, 640
    depth = np.full((h, w), 0.6, np.float32)
    fx = 600.0
    bins = Bins() if unit == "mm" else Bins(width_max=90.0, width_unit="px")
    rect = np.array([[300.0, 200.0, theta, 60.0, 30.0]])
    grid = WorkGrid.for_frame(h, w, 256)
    widths = grasp_widths(rect, depth, fx, bins)
    if unit == "mm":
        assert widths[0] == pytest.approx(60 * 0.6 / 600 * 1000)  # 60 mm
    quality, angle, width, _ = grasp_targets(rect, np.ones(1), widths, grid, bins)
    assert quality.sum() > 0 and set(np.unique(width)) <= {0, int(bins.width_class(widths)[0])}
    decoded = decode_grasp(
        one_hot_logits(quality, 2), one_hot_logits(angle, bins.n_angle), one_hot_logits(width, bins.n_width_classes),
        grid, bins, depth, fx, np.random.default_rng(0),
    )  # fmt: skip
    assert point_in_any(decoded.rect[:2], rect)
    assert any_match(decoded.rect, rect)
    assert abs(decoded.rect[0] - 300) < 3 and abs(decoded.rect[1] - 200) < 3
    assert abs(math.remainder(decoded.rect[2] - theta, math.pi)) <= math.radians(5) + 1e-9
    assert abs(decoded.rect[3] - 60) <= 60 * 0.1 + 1


def test_largest_region_wins_and_ties_are_seeded():
    h, w = 120, 160
    grid = WorkGrid.for_frame(h, w, 160)
    bins = Bins(width_max=90.0, width_unit="px")
    rects = np.array([[40.0, 40.0, 0.0, 30.0, 15.0], [120.0, 80.0, 0.0, 30.0, 15.0]])
    quality, angle, width, _ = grasp_targets(rects, np.ones(2), rects[:, 3], grid, bins)
    q_logits = one_hot_logits(quality, 2)
    picks = {
        tuple(np.round(decode_grasp(q_logits, one_hot_logits(angle, 18), one_hot_logits(width, 16), grid, bins,
                                    None, None, np.random.default_rng(s)).rect[:2]))
        for s in range(20)
    }  # fmt: skip
    assert len(picks) == 2  # equal regions: either, by the seed
    bigger = rects.copy()
    bigger[1, 3] = 60.0
    quality, angle, width, _ = grasp_targets(bigger, np.ones(2), bigger[:, 3], grid, bins)
    rect = decode_grasp(one_hot_logits(quality, 2), one_hot_logits(angle, 18), one_hot_logits(width, 16), grid, bins,
                        None, None, np.random.default_rng(0)).rect  # fmt: skip
    assert abs(rect[0] - 120) < 3


def test_best_grasps_kept_and_drawn_last():
    h, w = 120, 160
    grid = WorkGrid.for_frame(h, w, 160)
    bins = Bins(width_max=90.0, width_unit="px")
    # Two overlapping grasps of different angles; the better one must own the overlap.
    rects = np.array([[80.0, 60.0, 0.0, 60.0, 30.0], [80.0, 60.0, 1.2, 60.0, 30.0]])
    _, angle, _, _ = grasp_targets(rects, np.array([0.2, 0.9]), rects[:, 3], grid, bins)
    assert angle[60, 80] == bins.angle_class(np.array(1.2))
    _, angle, _, _ = grasp_targets(rects, np.array([0.9, 0.2]), rects[:, 3], grid, bins, max_grasps=1)
    assert angle[60, 80] == bins.angle_class(np.array(0.0))
    assert (angle == bins.angle_class(np.array(1.2))).sum() == 0  # the worse one was not drawn


def test_missing_depth_is_inpainted_not_a_false_edge():
    # issue 26: GG-CNN inpaints missing depth (DepthImage.inpaint, Navier-Stokes) before its
    # network; filling holes with the frame's median draws a step around each of them
    from sgcli.grasp.targets import DEPTH_SCALE_M, WorkGrid, head_inputs

    h, w = 120, 160
    ys, xs = np.mgrid[0:h, 0:w]
    depth = (0.5 + 0.002 * xs + 0.001 * ys).astype(np.float32)  # a tilted table, 0.5-0.94 m
    truth = depth.copy()
    holes = np.zeros((h, w), bool)
    holes[20:40, 110:150] = True  # far from the median depth
    holes[80:90, 10:30] = True
    depth[holes] = np.nan
    grid = WorkGrid.for_frame(h, w, 80)
    heat = np.zeros((h, w), np.uint8)
    # the true table centred as the holed frame is (its median taken over the valid pixels)
    whole = grid.resize(np.clip((truth - np.nanmedian(depth)) / DEPTH_SCALE_M, -5, 5).astype(np.float32), cv2.INTER_AREA)
    filled = {fill: head_inputs(depth, heat, grid, fill)[0] for fill in ("inpaint", "median")}
    cells = grid.resize(holes.astype(np.float32), cv2.INTER_AREA) > 0.99
    error = {fill: float(np.abs(v - whole)[cells].max()) for fill, v in filled.items()}
    # in the input's units (DEPTH_SCALE_M): the median fill is off by the table's tilt, the
    # inpainted one by a fraction of it
    assert error["median"] > 1.0 and error["inpaint"] < 0.25 * error["median"], error
    valid_cells = grid.resize((~holes).astype(np.float32), cv2.INTER_AREA) > 0.99
    np.testing.assert_allclose(filled["inpaint"][valid_cells], whole[valid_cells], atol=1e-5)  # valid depth kept
    with pytest.raises(ValueError):
        head_inputs(depth, heat, grid, "zero")
