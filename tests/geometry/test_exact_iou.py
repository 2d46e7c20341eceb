"""Tests of sgcli.geometry.exact_iou: detectron2's and mmcv's fixtures, shapely, degenerate cases."""

import math

import numpy as np
import pytest
import shapely

from sgcli.geometry.exact_iou import paired_iou, pairwise_iou, rect_iou
from sgcli.geometry.matching import any_match
from sgcli.structures.rectangles import to_corners

from .rect_fixture import from_detectron2, from_mmcv, graspnet_like, near_pairs, random_rects, rects

# ------------------------------------------------------------------------------------------
# helpers


def shapely_paired_iou(a, b):
    pa = shapely.polygons(to_corners(a))
    pb = shapely.polygons(to_corners(b))
    inter = shapely.area(shapely.intersection(pa, pb))
    union = shapely.area(pa) + shapely.area(pb) - inter
    return inter / union


# ------------------------------------------------------------------------------------------
# exact IoU: published fixtures


def test_detectron2_half_overlap_and_precision():
    # test_iou_half_overlap_cpu
    got = pairwise_iou(
        from_detectron2([0.5, 0.5, 1.0, 1.0, 0.0]), from_detectron2([0.25, 0.5, 0.5, 1.0, 0.0])
    )
    assert got == pytest.approx(np.array([[0.5]]), abs=1e-12)
    # test_iou_precision
    got = pairwise_iou(
        from_detectron2([565, 565, 10, 10.0, 0]), from_detectron2([565, 565, 10, 8.3, 0])
    )
    assert got[0, 0] == pytest.approx(8.3 / 10.0, abs=1e-12)


def test_detectron2_pairwise_0_degree():
    boxes1 = from_detectron2([[0.5, 0.5, 1.0, 1.0, 0.0], [0.5, 0.5, 1.0, 1.0, 0.0]])
    boxes2 = from_detectron2(
        [
            [0.5, 0.5, 1.0, 1.0, 0.0],
            [0.25, 0.5, 0.5, 1.0, 0.0],
            [0.5, 0.25, 1.0, 0.5, 0.0],
            [0.25, 0.25, 0.5, 0.5, 0.0],
            [0.75, 0.75, 0.5, 0.5, 0.0],
            [1.0, 1.0, 1.0, 1.0, 0.0],
        ]
    )
    expected = np.array([[1.0, 0.5, 0.5, 0.25, 0.25, 0.25 / (2 - 0.25)]] * 2)
    np.testing.assert_allclose(pairwise_iou(boxes1, boxes2), expected, atol=1e-12)


def test_detectron2_45_degrees_and_orthogonal():
    boxes1 = from_detectron2(
        [[1, 1, math.sqrt(2), math.sqrt(2), 45], [1, 1, 2 * math.sqrt(2), 2 * math.sqrt(2), -45]]
    )
    boxes2 = from_detectron2([[1, 1, 2, 2, 0]])
    np.testing.assert_allclose(pairwise_iou(boxes1, boxes2), [[0.5], [0.5]], atol=1e-12)
    got = pairwise_iou(from_detectron2([5, 5, 10, 6, 55]), from_detectron2([5, 5, 10, 6, -35]))
    assert got[0, 0] == pytest.approx(36.0 / (36.0 + 24.0 + 24.0), abs=1e-12)


def test_detectron2_large_close_boxes():
    a = from_detectron2([299.500000, 417.370422, 600.000000, 364.259186, 27.1828])
    b = from_detectron2([299.500000, 417.370422, 600.000000, 364.259155, 27.1828])
    assert pairwise_iou(a, b)[0, 0] == pytest.approx(364.259155 / 364.259186, rel=1e-9)


def test_detectron2_many_boxes():
    n1, n2 = 100, 200
    boxes1 = from_detectron2([[5 + 20 * i, 5 + 20 * i, 10, 10, 0] for i in range(n1)])
    boxes2 = from_detectron2([[5 + 20 * i, 5 + 20 * i, 10, 1 + 9 * i / n2, 0] for i in range(n2)])
    expected = np.zeros((n1, n2))
    for i in range(n1):
        expected[i, i] = (1 + 9 * i / n2) / 10.0
    np.testing.assert_allclose(pairwise_iou(boxes1, boxes2), expected, atol=1e-12)


def test_detectron2_issue1207_and_extreme():
    simplified = pairwise_iou(
        from_detectron2([3, 3, 8, 2, -45.0]), from_detectron2([6, 0, 8, 2, -45.0])
    )
    assert simplified[0, 0] == pytest.approx(0.0, abs=1e-12)
    original = pairwise_iou(
        from_detectron2([160.0, 153.0, 230.0, 23.0, -37.0]),
        from_detectron2([190.0, 127.0, 80.0, 21.0, -46.0]),
    )
    assert original[0, 0] == pytest.approx(0.0, abs=1e-12)
    extreme = pairwise_iou(
        from_detectron2([160.0, 153.0, 230.0, 23.0, -37.0]),
        from_detectron2(
            [
                -1.117407639806935e17,
                1.3858420478349148e18,
                1000.0000610351562,
                1000.0000610351562,
                1612.0,
            ]
        ),
    )
    assert np.isfinite(extreme).all() and extreme.min() >= 0


def test_detectron2_empty_inputs():
    assert pairwise_iou(np.zeros((0, 5)), np.ones((10, 5))).shape == (0, 10)
    assert pairwise_iou(np.ones((10, 5)), np.zeros((0, 5))).shape == (10, 0)
    assert rect_iou(np.ones(5), np.zeros((0, 5))).shape == (0,)


MMCV_BOXES1 = [[1.0, 1.0, 3.0, 4.0, 0.5], [2.0, 2.0, 3.0, 4.0, 0.6], [7.0, 7.0, 8.0, 8.0, 0.4]]
MMCV_BOXES2 = [[0.0, 2.0, 2.0, 5.0, 0.3], [2.0, 1.0, 3.0, 3.0, 0.5], [5.0, 5.0, 6.0, 7.0, 0.4]]
MMCV_IOUS = [[0.3708, 0.4351, 0.0000], [0.1104, 0.4487, 0.0424], [0.0000, 0.0000, 0.3622]]


@pytest.mark.parametrize("clockwise", [True, False])
def test_mmcv_box_iou_rotated(clockwise):
    b1, b2 = np.array(MMCV_BOXES1), np.array(MMCV_BOXES2)
    if not clockwise:  # mmcv's test negates the angles and passes clockwise=False
        b1[:, 4] *= -1
        b2[:, 4] *= -1
    a, b = from_mmcv(b1, clockwise), from_mmcv(b2, clockwise)
    np.testing.assert_allclose(pairwise_iou(a, b), MMCV_IOUS, atol=1e-4)
    # aligned=True: the diagonal, pair by pair
    np.testing.assert_allclose(paired_iou(a, b), [0.3708, 0.4487, 0.3622], atol=1e-4)


def test_mmcv_angle_sign_matters():
    # Reading mmcv's angle as counter-clockwise (the wrong sign) gives other IoUs:
    # the fixture checks the conversion, not just the polygon code.
    wrong = pairwise_iou(from_mmcv(MMCV_BOXES1, False), from_mmcv(MMCV_BOXES2, False))
    assert np.abs(wrong - np.array(MMCV_IOUS)).max() > 1e-2


# ------------------------------------------------------------------------------------------
# exact IoU: against shapely, degenerate cases


def test_random_pairs_against_shapely():
    rng = np.random.default_rng(0)
    near_a, near_b = near_pairs(rng, 2000)
    a = np.concatenate([random_rects(rng, 2000), near_a])
    b = np.concatenate([random_rects(rng, 2000), near_b])
    ref = shapely_paired_iou(a, b)
    got = paired_iou(a, b)
    assert (ref > 0).mean() > 0.4  # most pairs really overlap
    np.testing.assert_allclose(got, ref, atol=1e-6, rtol=0)
    # pairwise / one-vs-many are the same numbers
    pw = pairwise_iou(a[:50], b[:300])
    ref_pw = shapely_paired_iou(np.repeat(a[:50], 300, axis=0), np.tile(b[:300], (50, 1)))
    np.testing.assert_allclose(pw.ravel(), ref_pw, atol=1e-6, rtol=0)
    np.testing.assert_allclose(rect_iou(a[7], b[:300]), pw[7], atol=0)
    np.testing.assert_allclose(pairwise_iou(b[:300], a[:50]), pw.T, atol=1e-12)


def test_degenerate_and_special_cases():
    base = np.array([50.0, 40.0, 0.3, 30.0, 12.0])
    # identical, and identical after a half turn
    assert rect_iou(base, base[None])[0] == pytest.approx(1.0, abs=1e-12)
    turned = base.copy()
    turned[2] += math.pi
    assert rect_iou(base, turned[None])[0] == pytest.approx(1.0, abs=1e-12)
    # zero size -> 0, also against itself; negative size -> 0
    for bad in (
        [50, 40, 0.3, 0, 12],
        [50, 40, 0.3, 30, 0],
        [50, 40, 0.3, 0, 0],
        [50, 40, 0.3, -3, 5],
    ):
        assert rect_iou(base, rects(bad))[0] == 0.0
        assert rect_iou(np.array(bad, float), rects(bad))[0] == 0.0
    # containment: the small one's area over the big one's
    small = np.array([52.0, 41.0, 0.3, 10.0, 4.0])
    assert rect_iou(base, small[None])[0] == pytest.approx(40.0 / 360.0, abs=1e-12)
    # touching edges (shared edge, shared corner) -> 0
    a = np.array([0.0, 0.0, 0.0, 10.0, 10.0])
    assert rect_iou(a, rects([10, 0, 0, 10, 10]))[0] == pytest.approx(0.0, abs=1e-12)
    assert rect_iou(a, rects([10, 10, 0, 10, 10]))[0] == pytest.approx(0.0, abs=1e-12)
    # nearly parallel edges
    assert rect_iou(a, rects([0, 0, 1e-12, 10, 10]))[0] == pytest.approx(1.0, abs=1e-9)
    assert rect_iou(a, rects([10, 0, 1e-13, 10, 10]))[0] == pytest.approx(0.0, abs=1e-9)
    assert rect_iou(a, rects([5, 0, 1e-9, 10, 10]))[0] == pytest.approx(1 / 3, abs=1e-8)
    # non-finite -> NaN (never a match)
    got = rect_iou(a, rects([[np.nan, 0, 0, 10, 10], [0, 0, 0, 10, 10]]))
    assert np.isnan(got[0]) and got[1] == pytest.approx(1.0)
    assert np.isnan(rect_iou(rects([0, 0, np.inf, 1, 1])[0], a[None])).all()
    assert not any_match(a, rects([np.nan, 0, 0, 10, 10]))
    with pytest.raises(ValueError):
        rect_iou(np.zeros(4), a[None])


def test_iou_in_unit_interval_for_large_batches():
    rng = np.random.default_rng(5)
    pred = graspnet_like(rng, 1)[0]
    gt = graspnet_like(rng, 20000)
    got = rect_iou(pred, gt)
    assert got.shape == (20000,) and (got >= 0).all() and (got <= 1).all()
    near = got > 0
    np.testing.assert_allclose(
        got[near], shapely_paired_iou(np.repeat(pred[None], near.sum(), 0), gt[near]), atol=1e-9
    )
