"""Tests of sgcli.geometry.matching: angles, A_semGR's matches, A_sem's containment."""

import math

import numpy as np
import pytest
import shapely

from sgcli.geometry.exact_iou import rect_iou
from sgcli.geometry.matching import (
    angle_difference,
    any_match,
    grasp_matches,
    point_in_any,
    points_in_rects,
)
from sgcli.structures.rectangles import to_corners

from .rect_fixture import from_detectron2, random_rects, rects

# ------------------------------------------------------------------------------------------
# angles and matching


def test_angle_difference_cases():
    deg = math.radians
    assert angle_difference(deg(29), 0.0) == pytest.approx(deg(29))
    assert angle_difference(deg(89), deg(-89)) == pytest.approx(deg(2))
    assert angle_difference(0.0, deg(180)) == pytest.approx(0.0, abs=1e-15)
    assert angle_difference(deg(-90), deg(89.9)) == pytest.approx(deg(0.1))
    assert angle_difference(deg(10), deg(100)) == pytest.approx(deg(90))
    d = angle_difference(np.linspace(-10, 10, 101)[:, None], np.linspace(-7, 7, 51)[None])
    assert d.shape == (101, 51) and d.min() >= 0 and d.max() <= math.pi / 2


def test_matches_angle_boundary_is_strict():
    gt = rects([100, 100, 0, 60, 30])
    for pred_deg, gt_deg in ((0, 0), (30, 0), (0, -30), (-15, 15), (45, 15), (10, -20)):
        pred = np.array([100, 100, math.radians(pred_deg), 60, 30])
        gt_rot = gt.copy()
        gt_rot[0, 2] = math.radians(gt_deg)
        expected = abs(pred_deg - gt_deg) < 30
        assert any_match(pred, gt_rot) == expected, (pred_deg, gt_deg)
    square = rects([100, 100, 0, 40, 40])
    for degrees, expected in ((29, True), (30, False), (31, False)):
        pred = np.array([100, 100, math.radians(degrees), 40, 40])
        assert grasp_matches(pred, square).tolist() == [expected]
        assert grasp_matches(pred, square, mode="raster").tolist() == [expected]
    # +89 vs -89 is 2 degrees apart: a match (a square: same rectangle up to 2 degrees)
    assert any_match(
        np.array([100, 100, math.radians(89), 40, 40]), rects([100, 100, math.radians(-89), 40, 40])
    )
    # -90 vs 89.9 degrees: 0.1 apart
    assert any_match(
        np.array([100, 100, -math.pi / 2, 40, 20]), rects([100, 100, math.radians(89.9), 40, 20])
    )


def test_matches_iou_boundary_is_strict():
    # detectron2's quarter overlap: IoU 0.25 exactly -> no match; a hair more -> match.
    unit = from_detectron2([0.5, 0.5, 1.0, 1.0, 0.0])[0]
    quarter = from_detectron2([0.25, 0.25, 0.5, 0.5, 0.0])
    assert rect_iou(unit, quarter)[0] == pytest.approx(0.25)
    assert not any_match(unit, quarter)
    bigger = from_detectron2([0.255, 0.255, 0.51, 0.51, 0.0])
    assert any_match(unit, bigger)
    gt = np.concatenate([quarter, bigger, rects([5, 5, 0, 1, 1])])
    assert grasp_matches(unit, gt).tolist() == [False, True, False]
    assert grasp_matches(unit, gt, iou_threshold=0.2).tolist() == [True, True, False]
    assert grasp_matches(unit, np.zeros((0, 5))).shape == (0,)
    with pytest.raises(ValueError):
        grasp_matches(unit, gt, mode="shapely")


# ------------------------------------------------------------------------------------------
# containment (A_sem)


def test_points_in_rects_hand_cases():
    box = rects([[10, 10, 0, 4, 2], [10, 10, -math.pi / 2, 4, 2]])
    pts = np.array([[10, 10], [12, 11], [8, 9], [12.0001, 10], [11, 12], [12, 10.5]])
    got = points_in_rects(pts, box)
    assert got.shape == (6, 2)
    assert got[:, 0].tolist() == [True, True, True, False, False, True]
    assert got[:, 1].tolist() == [True, False, False, False, True, False]
    assert point_in_any([11, 12], box)
    assert not point_in_any([20, 20], box)
    assert not point_in_any([10, 10], np.zeros((0, 5)))
    assert not points_in_rects([[np.nan, 10]], box).any()
    assert not points_in_rects([[10, 10]], rects([np.nan, 10, 0, 4, 2])).any()
    with pytest.raises(ValueError):
        point_in_any([1, 2, 3], box)


def test_points_in_rects_rotated_against_shapely_and_corners():
    rng = np.random.default_rng(21)
    box = random_rects(rng, 40, size=(5, 40))
    pts = rng.uniform(-10, 110, (500, 2))
    polys = shapely.polygons(to_corners(box))
    expected = shapely.covers(polys[None, :], shapely.points(pts)[:, None])
    np.testing.assert_array_equal(points_in_rects(pts, box), expected)
    # every corner is on the boundary: included
    corners = to_corners(box)
    for k in range(4):
        assert points_in_rects(corners[:, k], box).diagonal().all()
