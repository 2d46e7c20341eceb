"""Tests of sgcli.grasp.geometry: IoU (exact and GG-CNN raster), angles, matching, reprojection."""

import math

import cv2
import numpy as np
import pytest
import shapely

from sgcli.grasp import geometry as geo
from sgcli.structures.rectangles import to_corners, wrap_angle

# ------------------------------------------------------------------------------------------
# helpers


def rects(rows):
    return np.asarray(rows, dtype=np.float64).reshape(-1, 5)


def from_detectron2(boxes):
    """detectron2 RotatedBoxes (xc, yc, w, h, angle_deg) -> ours (x, y, theta, w, h).

    detectron2's angle is counter-clockwise on screen with image y down: its
    vertices are ``c +- (w/2)(cos a, -sin a) +- (h/2)(sin a, cos a)``
    (box_iou_rotated_utils.h), exactly our u and v. So theta = radians(angle)
    and w, h stay; wrapping by pi keeps the same rectangle.
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    return np.stack([b[:, 0], b[:, 1], wrap_angle(np.radians(b[:, 4])), b[:, 2], b[:, 3]], axis=1)


def from_mmcv(boxes, clockwise=True):
    """mmcv box_iou_rotated (x, y, w, h, theta_rad) -> ours.

    With ``clockwise=True`` (mmcv's default) the w side points along
    ``(cos t, sin t)`` in image coordinates (y down), i.e. clockwise on
    screen; ours points along ``(cos theta, -sin theta)``: theta = -t. With
    ``clockwise=False`` the angle is already counter-clockwise: theta = t.
    """
    b = np.asarray(boxes, dtype=np.float64).reshape(-1, 5)
    theta = -b[:, 4] if clockwise else b[:, 4]
    return np.stack([b[:, 0], b[:, 1], wrap_angle(theta), b[:, 2], b[:, 3]], axis=1)


def shapely_paired_iou(a, b):
    pa = shapely.polygons(to_corners(a))
    pb = shapely.polygons(to_corners(b))
    inter = shapely.area(shapely.intersection(pa, pb))
    union = shapely.area(pa) + shapely.area(pb) - inter
    return inter / union


def random_rects(rng, n, lo=0.0, hi=100.0, size=(1.0, 60.0)):
    return np.stack(
        [
            rng.uniform(lo, hi, n),
            rng.uniform(lo, hi, n),
            rng.uniform(-math.pi / 2, math.pi / 2, n),
            rng.uniform(*size, n),
            rng.uniform(*size, n),
        ],
        axis=1,
    )


def graspnet_like(rng, n):
    """Rectangles of GraspNet size on a 1280 x 720 frame: openings 10-150 px."""
    w = rng.uniform(10, 150, n)
    return np.stack(
        [
            rng.uniform(0, 1280, n),
            rng.uniform(0, 720, n),
            rng.uniform(-math.pi / 2, math.pi / 2, n),
            w,
            rng.uniform(0.3, 0.7, n) * w,
        ],
        axis=1,
    )


def near_pairs(rng, n):
    """Prediction / ground-truth pairs that overlap, as in A_semGR evaluation."""
    a = graspnet_like(rng, n)
    b = a.copy()
    b[:, 0] += rng.uniform(-0.6, 0.6, n) * a[:, 3]
    b[:, 1] += rng.uniform(-0.6, 0.6, n) * a[:, 4]
    b[:, 2] = wrap_angle(a[:, 2] + rng.uniform(-0.6, 0.6, n))
    b[:, 3] *= rng.uniform(0.5, 1.6, n)
    b[:, 4] *= rng.uniform(0.5, 1.6, n)
    return a, b


def skimage_rule_pixels(corners):
    """Pixels (set of (row, col)) skimage.draw.polygon(r, c) keeps for one polygon.

    An independent, per-pixel transcription of the rule (not the row-span
    counting of the module): every integer pixel of the bounding box
    ``[int(max(0, min)), ceil(max)]`` goes through O'Rourke's crossing test
    (skimage/_shared/geometry.pyx), kept unless OUTSIDE.
    """
    xp, yp = corners[:, 0], corners[:, 1]
    r0, r1 = int(max(0, yp.min())), int(math.ceil(yp.max()))
    c0, c1 = int(max(0, xp.min())), int(math.ceil(xp.max()))
    rr, cc = np.meshgrid(np.arange(r0, r1 + 1), np.arange(c0, c1 + 1), indexing="ij")
    y, x = rr.ravel().astype(float), cc.ravel().astype(float)
    r_cross = np.zeros(len(x), int)
    l_cross = np.zeros(len(x), int)
    vertex = np.zeros(len(x), bool)
    x1, y1 = xp[-1] - x, yp[-1] - y
    for i in range(len(xp)):
        x0, y0 = xp[i] - x, yp[i] - y
        vertex |= (np.abs(x0) < 1e-12) & (np.abs(y0) < 1e-12)
        with np.errstate(all="ignore"):
            cross = (x0 * y1 - x1 * y0) / (y1 - y0)
        r_cross += ((y0 > 0) != (y1 > 0)) & (cross > 0)
        l_cross += ((y0 < 0) != (y1 < 0)) & (cross < 0)
        x1, y1 = x0, y0
    keep = vertex | ((r_cross % 2) != (l_cross % 2)) | (r_cross % 2 == 1)
    return set(zip(rr.ravel()[keep].tolist(), cc.ravel()[keep].tolist()))


def ggcnn_iou(rect_a, rect_b):
    """GG-CNN's GraspRectangle.iou without its angle gate: two polygons on a canvas."""
    pa = skimage_rule_pixels(to_corners(rect_a[None])[0])
    pb = skimage_rule_pixels(to_corners(rect_b[None])[0])
    if not pa or not pb:
        return 0.0
    r_max = max(r for r, _ in pa | pb) + 1
    c_max = max(c for _, c in pa | pb) + 1
    canvas = np.zeros((r_max, c_max))
    for pixels in (pa, pb):
        rr, cc = np.array(sorted(pixels)).T
        canvas[rr, cc] += 1
    union = np.sum(canvas > 0)
    return float(np.sum(canvas == 2) / union) if union else 0.0


def boundary_cases(rng, n):
    """Rectangles whose edges and corners fall on pixel centres, and random ones."""
    out = []
    for k in range(n):
        kind = k % 4
        if kind == 0:
            row = [*rng.uniform(-5, 60, 2), rng.uniform(-1.5, 1.5), *rng.uniform(0.5, 40, 2)]
        elif kind == 1:  # axis-aligned, integer / half-integer corners
            row = [*(rng.integers(0, 40, 2) / 2), rng.choice([0.0, -math.pi / 2])]
            row += list(rng.integers(0, 30, 2).astype(float))
        elif kind == 2:  # 45 / 30 / 60 degrees with corners on the grid
            angle = rng.choice([-math.pi / 4, math.pi / 4, math.pi / 6, -math.pi / 3])
            row = [*(rng.integers(0, 40, 2) / 2), angle, *(rng.integers(1, 30, 2) * math.sqrt(2))]
        else:  # tiny
            row = [*rng.uniform(0, 20, 2), rng.uniform(-1.5, 1.5), *rng.uniform(0, 2, 2)]
        out.append(row)
    return np.array(out, dtype=np.float64)


# ------------------------------------------------------------------------------------------
# exact IoU: published fixtures


def test_detectron2_half_overlap_and_precision():
    # test_iou_half_overlap_cpu
    got = geo.pairwise_iou(
        from_detectron2([0.5, 0.5, 1.0, 1.0, 0.0]), from_detectron2([0.25, 0.5, 0.5, 1.0, 0.0])
    )
    assert got == pytest.approx(np.array([[0.5]]), abs=1e-12)
    # test_iou_precision
    got = geo.pairwise_iou(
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
    np.testing.assert_allclose(geo.pairwise_iou(boxes1, boxes2), expected, atol=1e-12)


def test_detectron2_45_degrees_and_orthogonal():
    boxes1 = from_detectron2(
        [[1, 1, math.sqrt(2), math.sqrt(2), 45], [1, 1, 2 * math.sqrt(2), 2 * math.sqrt(2), -45]]
    )
    boxes2 = from_detectron2([[1, 1, 2, 2, 0]])
    np.testing.assert_allclose(geo.pairwise_iou(boxes1, boxes2), [[0.5], [0.5]], atol=1e-12)
    got = geo.pairwise_iou(from_detectron2([5, 5, 10, 6, 55]), from_detectron2([5, 5, 10, 6, -35]))
    assert got[0, 0] == pytest.approx(36.0 / (36.0 + 24.0 + 24.0), abs=1e-12)


def test_detectron2_large_close_boxes():
    a = from_detectron2([299.500000, 417.370422, 600.000000, 364.259186, 27.1828])
    b = from_detectron2([299.500000, 417.370422, 600.000000, 364.259155, 27.1828])
    assert geo.pairwise_iou(a, b)[0, 0] == pytest.approx(364.259155 / 364.259186, rel=1e-9)


def test_detectron2_many_boxes():
    n1, n2 = 100, 200
    boxes1 = from_detectron2([[5 + 20 * i, 5 + 20 * i, 10, 10, 0] for i in range(n1)])
    boxes2 = from_detectron2([[5 + 20 * i, 5 + 20 * i, 10, 1 + 9 * i / n2, 0] for i in range(n2)])
    expected = np.zeros((n1, n2))
    for i in range(n1):
        expected[i, i] = (1 + 9 * i / n2) / 10.0
    np.testing.assert_allclose(geo.pairwise_iou(boxes1, boxes2), expected, atol=1e-12)


def test_detectron2_issue1207_and_extreme():
    simplified = geo.pairwise_iou(
        from_detectron2([3, 3, 8, 2, -45.0]), from_detectron2([6, 0, 8, 2, -45.0])
    )
    assert simplified[0, 0] == pytest.approx(0.0, abs=1e-12)
    original = geo.pairwise_iou(
        from_detectron2([160.0, 153.0, 230.0, 23.0, -37.0]),
        from_detectron2([190.0, 127.0, 80.0, 21.0, -46.0]),
    )
    assert original[0, 0] == pytest.approx(0.0, abs=1e-12)
    extreme = geo.pairwise_iou(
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
    assert geo.pairwise_iou(np.zeros((0, 5)), np.ones((10, 5))).shape == (0, 10)
    assert geo.pairwise_iou(np.ones((10, 5)), np.zeros((0, 5))).shape == (10, 0)
    assert geo.rect_iou(np.ones(5), np.zeros((0, 5))).shape == (0,)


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
    np.testing.assert_allclose(geo.pairwise_iou(a, b), MMCV_IOUS, atol=1e-4)
    # aligned=True: the diagonal, pair by pair
    np.testing.assert_allclose(geo.paired_iou(a, b), [0.3708, 0.4487, 0.3622], atol=1e-4)


def test_mmcv_angle_sign_matters():
    # Reading mmcv's angle as counter-clockwise (the wrong sign) gives other IoUs:
    # the fixture checks the conversion, not just the polygon code.
    wrong = geo.pairwise_iou(from_mmcv(MMCV_BOXES1, False), from_mmcv(MMCV_BOXES2, False))
    assert np.abs(wrong - np.array(MMCV_IOUS)).max() > 1e-2


# ------------------------------------------------------------------------------------------
# exact IoU: against shapely, degenerate cases


def test_random_pairs_against_shapely():
    rng = np.random.default_rng(0)
    near_a, near_b = near_pairs(rng, 2000)
    a = np.concatenate([random_rects(rng, 2000), near_a])
    b = np.concatenate([random_rects(rng, 2000), near_b])
    ref = shapely_paired_iou(a, b)
    got = geo.paired_iou(a, b)
    assert (ref > 0).mean() > 0.4  # most pairs really overlap
    np.testing.assert_allclose(got, ref, atol=1e-6, rtol=0)
    # pairwise / one-vs-many are the same numbers
    pw = geo.pairwise_iou(a[:50], b[:300])
    ref_pw = shapely_paired_iou(np.repeat(a[:50], 300, axis=0), np.tile(b[:300], (50, 1)))
    np.testing.assert_allclose(pw.ravel(), ref_pw, atol=1e-6, rtol=0)
    np.testing.assert_allclose(geo.rect_iou(a[7], b[:300]), pw[7], atol=0)
    np.testing.assert_allclose(geo.pairwise_iou(b[:300], a[:50]), pw.T, atol=1e-12)


def test_degenerate_and_special_cases():
    base = np.array([50.0, 40.0, 0.3, 30.0, 12.0])
    # identical, and identical after a half turn
    assert geo.rect_iou(base, base[None])[0] == pytest.approx(1.0, abs=1e-12)
    turned = base.copy()
    turned[2] += math.pi
    assert geo.rect_iou(base, turned[None])[0] == pytest.approx(1.0, abs=1e-12)
    # zero size -> 0, also against itself; negative size -> 0
    for bad in (
        [50, 40, 0.3, 0, 12],
        [50, 40, 0.3, 30, 0],
        [50, 40, 0.3, 0, 0],
        [50, 40, 0.3, -3, 5],
    ):
        assert geo.rect_iou(base, rects(bad))[0] == 0.0
        assert geo.rect_iou(np.array(bad, float), rects(bad))[0] == 0.0
    # containment: the small one's area over the big one's
    small = np.array([52.0, 41.0, 0.3, 10.0, 4.0])
    assert geo.rect_iou(base, small[None])[0] == pytest.approx(40.0 / 360.0, abs=1e-12)
    # touching edges (shared edge, shared corner) -> 0
    a = np.array([0.0, 0.0, 0.0, 10.0, 10.0])
    assert geo.rect_iou(a, rects([10, 0, 0, 10, 10]))[0] == pytest.approx(0.0, abs=1e-12)
    assert geo.rect_iou(a, rects([10, 10, 0, 10, 10]))[0] == pytest.approx(0.0, abs=1e-12)
    # nearly parallel edges
    assert geo.rect_iou(a, rects([0, 0, 1e-12, 10, 10]))[0] == pytest.approx(1.0, abs=1e-9)
    assert geo.rect_iou(a, rects([10, 0, 1e-13, 10, 10]))[0] == pytest.approx(0.0, abs=1e-9)
    assert geo.rect_iou(a, rects([5, 0, 1e-9, 10, 10]))[0] == pytest.approx(1 / 3, abs=1e-8)
    # non-finite -> NaN (never a match)
    got = geo.rect_iou(a, rects([[np.nan, 0, 0, 10, 10], [0, 0, 0, 10, 10]]))
    assert np.isnan(got[0]) and got[1] == pytest.approx(1.0)
    assert np.isnan(geo.rect_iou(rects([0, 0, np.inf, 1, 1])[0], a[None])).all()
    assert not geo.any_match(a, rects([np.nan, 0, 0, 10, 10]))
    with pytest.raises(ValueError):
        geo.rect_iou(np.zeros(4), a[None])


def test_iou_in_unit_interval_for_large_batches():
    rng = np.random.default_rng(5)
    pred = graspnet_like(rng, 1)[0]
    gt = graspnet_like(rng, 20000)
    got = geo.rect_iou(pred, gt)
    assert got.shape == (20000,) and (got >= 0).all() and (got <= 1).all()
    near = got > 0
    np.testing.assert_allclose(
        got[near], shapely_paired_iou(np.repeat(pred[None], near.sum(), 0), gt[near]), atol=1e-9
    )


# ------------------------------------------------------------------------------------------
# angles and matching


def test_angle_difference_cases():
    deg = math.radians
    assert geo.angle_difference(deg(29), 0.0) == pytest.approx(deg(29))
    assert geo.angle_difference(deg(89), deg(-89)) == pytest.approx(deg(2))
    assert geo.angle_difference(0.0, deg(180)) == pytest.approx(0.0, abs=1e-15)
    assert geo.angle_difference(deg(-90), deg(89.9)) == pytest.approx(deg(0.1))
    assert geo.angle_difference(deg(10), deg(100)) == pytest.approx(deg(90))
    d = geo.angle_difference(np.linspace(-10, 10, 101)[:, None], np.linspace(-7, 7, 51)[None])
    assert d.shape == (101, 51) and d.min() >= 0 and d.max() <= math.pi / 2


def test_matches_angle_boundary_is_strict():
    gt = rects([100, 100, 0, 60, 30])
    for pred_deg, gt_deg in ((0, 0), (30, 0), (0, -30), (-15, 15), (45, 15), (10, -20)):
        pred = np.array([100, 100, math.radians(pred_deg), 60, 30])
        gt_rot = gt.copy()
        gt_rot[0, 2] = math.radians(gt_deg)
        expected = abs(pred_deg - gt_deg) < 30
        assert geo.any_match(pred, gt_rot) == expected, (pred_deg, gt_deg)
    square = rects([100, 100, 0, 40, 40])
    for degrees, expected in ((29, True), (30, False), (31, False)):
        pred = np.array([100, 100, math.radians(degrees), 40, 40])
        assert geo.grasp_matches(pred, square).tolist() == [expected]
        assert geo.grasp_matches(pred, square, mode="raster").tolist() == [expected]
    # +89 vs -89 is 2 degrees apart: a match (a square: same rectangle up to 2 degrees)
    assert geo.any_match(
        np.array([100, 100, math.radians(89), 40, 40]), rects([100, 100, math.radians(-89), 40, 40])
    )
    # -90 vs 89.9 degrees: 0.1 apart
    assert geo.any_match(
        np.array([100, 100, -math.pi / 2, 40, 20]), rects([100, 100, math.radians(89.9), 40, 20])
    )


def test_matches_iou_boundary_is_strict():
    # detectron2's quarter overlap: IoU 0.25 exactly -> no match; a hair more -> match.
    unit = from_detectron2([0.5, 0.5, 1.0, 1.0, 0.0])[0]
    quarter = from_detectron2([0.25, 0.25, 0.5, 0.5, 0.0])
    assert geo.rect_iou(unit, quarter)[0] == pytest.approx(0.25)
    assert not geo.any_match(unit, quarter)
    bigger = from_detectron2([0.255, 0.255, 0.51, 0.51, 0.0])
    assert geo.any_match(unit, bigger)
    gt = np.concatenate([quarter, bigger, rects([5, 5, 0, 1, 1])])
    assert geo.grasp_matches(unit, gt).tolist() == [False, True, False]
    assert geo.grasp_matches(unit, gt, iou_threshold=0.2).tolist() == [True, True, False]
    assert geo.grasp_matches(unit, np.zeros((0, 5))).shape == (0,)
    with pytest.raises(ValueError):
        geo.grasp_matches(unit, gt, mode="shapely")


# ------------------------------------------------------------------------------------------
# GG-CNN raster IoU


def test_raster_hand_counts():
    # Integer corners x 8..12, y 9..11: the closed rule keeps 5 x 3 pixel centres.
    assert geo.raster_area(rects([10, 10, 0, 4, 2])).tolist() == [15]
    # Half-integer corners x 8.5..12.5, y 9.5..11.5: 4 x 2 centres.
    assert geo.raster_area(rects([10.5, 10.5, 0, 4, 2])).tolist() == [8]
    # The same rectangle turned a quarter: x 9..11, y 8..12.
    assert geo.raster_area(rects([10, 10, -math.pi / 2, 4, 2])).tolist() == [15]
    # A diamond |dx| + |dy| <= 2 around (10, 10): 1 + 3 + 5 + 3 + 1.
    assert geo.raster_area(
        rects([10, 10, math.pi / 4, 2 * math.sqrt(2), 2 * math.sqrt(2)])
    ).tolist() == [13]
    # Negative pixels are dropped (skimage's max(0, min)); shape clips the far side.
    assert geo.raster_area(rects([0, 0, 0, 4, 2])).tolist() == [3 * 2]
    assert geo.raster_area(rects([10, 10, 0, 4, 2]), shape=(11, 11)).tolist() == [3 * 2]
    # Zero size: a point on a pixel centre is one pixel (skimage's vertex test), else none.
    assert geo.raster_area(rects([[3, 4, 0, 0, 0], [3.5, 4, 0, 0, 0]])).tolist() == [1, 0]


def test_raster_iou_hand_cases():
    # Two 5 x 3 pixel blocks sharing 3 columns: 9 / 21 (exact IoU 4 / 12).
    a = np.array([10.0, 10, 0, 4, 2])
    b = rects([12, 10, 0, 4, 2])
    assert geo.raster_iou(a, b)[0] == pytest.approx(9 / 21)
    assert geo.rect_iou(a, b)[0] == pytest.approx(4 / 12)
    # A decision the two rules take differently: exact IoU 8 / 32 = 0.25 (no match),
    # pixels 15 / 51 = 0.294 (match) as GG-CNN counts them.
    a = np.array([10.0, 10, 0, 10, 2])
    b = rects([16, 10, 0, 10, 2])
    assert geo.rect_iou(a, b)[0] == pytest.approx(0.25)
    assert geo.raster_iou(a, b)[0] == pytest.approx(15 / 51)
    assert geo.grasp_matches(a, b).tolist() == [False]
    assert geo.grasp_matches(a, b, mode="raster").tolist() == [True]
    # disjoint, identical, degenerate, NaN
    assert geo.raster_iou(a, rects([100, 100, 0, 4, 4]))[0] == 0.0
    assert geo.raster_iou(a, a[None])[0] == 1.0
    assert geo.raster_iou(a, rects([10.5, 10, 0, 0, 0]))[0] == 0.0
    assert np.isnan(geo.raster_iou(a, rects([np.nan, 10, 0, 4, 4]))[0])
    assert geo.raster_iou(a, np.zeros((0, 5))).shape == (0,)


def test_raster_matches_ggcnn_reference_on_boundary_cases():
    rng = np.random.default_rng(11)
    a = boundary_cases(rng, 400)
    b = boundary_cases(rng, 400)
    # pixel counts
    expected_area = [len(skimage_rule_pixels(c)) for c in to_corners(a)]
    assert geo.raster_area(a).tolist() == expected_area
    # GG-CNN's IoU pair by pair, and one against many
    expected = np.array([ggcnn_iou(a[i], b[i]) for i in range(len(a))])
    np.testing.assert_array_equal(geo.paired_raster_iou(a, b), expected)
    one_vs_many = np.array([ggcnn_iou(a[3], b[i]) for i in range(len(b))])
    np.testing.assert_array_equal(geo.raster_iou(a[3], b), one_vs_many)
    # a quarter turn of an axis-aligned box tilts its edges by 1e-16: on-edge pixels
    # fall as skimage's rounding makes them fall (164, not 9 x 19 = 171).
    tilted = rects([13, 5, -math.pi / 2, 8, 18])
    assert geo.raster_area(tilted).tolist() == [len(skimage_rule_pixels(to_corners(tilted)[0]))]
    assert geo.raster_area(tilted).tolist() == [164]


def test_raster_against_skimage_itself():
    """Where scikit-image is installed (it is not a dependency): its own pixels and IoU."""
    draw = pytest.importorskip("skimage.draw")
    rng = np.random.default_rng(12)
    a, b = boundary_cases(rng, 1000), boundary_cases(rng, 1000)
    for shape in (None, (30, 25)):
        expected = [len(draw.polygon(c[:, 1], c[:, 0], shape)[0]) for c in to_corners(a)]
        assert geo.raster_area(a, shape).tolist() == expected
    expected_iou = []
    for ca, cb in zip(to_corners(a), to_corners(b)):  # GraspRectangle.iou, canvas and all
        rr1, cc1 = draw.polygon(ca[:, 1], ca[:, 0])
        rr2, cc2 = draw.polygon(cb[:, 1], cb[:, 0])
        if len(rr1) == 0 or len(rr2) == 0:
            expected_iou.append(0.0)
            continue
        canvas = np.zeros((max(rr1.max(), rr2.max()) + 1, max(cc1.max(), cc2.max()) + 1))
        canvas[rr1, cc1] += 1
        canvas[rr2, cc2] += 1
        union = np.sum(canvas > 0)
        expected_iou.append(np.sum(canvas == 2) / union if union else 0.0)
    np.testing.assert_array_equal(geo.paired_raster_iou(a, b), expected_iou)


def test_cv2_fillpoly_is_not_the_same_rule():
    # Why the module counts pixels itself: a 3 x 3 square with half-integer corners
    # has 9 pixel centres inside (skimage's rule); cv2.fillPoly fills 16.
    corners = to_corners(rects([3, 4, 0, 3, 3]))[0]
    canvas = np.zeros((10, 10), np.uint8)
    cv2.fillPoly(canvas, [np.rint(corners * 256).astype(np.int32)], 1, shift=8)
    assert int(canvas.sum()) == 16
    assert geo.raster_area(rects([3, 4, 0, 3, 3])).tolist() == [9]


def test_raster_decisions_agree_with_exact_on_graspnet_sizes():
    rng = np.random.default_rng(13)
    a, b = near_pairs(rng, 3000)
    exact = geo.paired_iou(a, b) > 0.25
    raster = geo.paired_raster_iou(a, b) > 0.25
    agreement = float((exact == raster).mean())
    assert 0.2 < exact.mean() < 0.8  # the pairs straddle the threshold
    assert agreement > 0.95, agreement
    # and the values themselves are close for rectangles this size
    assert np.abs(geo.paired_iou(a, b) - geo.paired_raster_iou(a, b)).mean() < 0.02


# ------------------------------------------------------------------------------------------
# containment (A_sem)


def test_points_in_rects_hand_cases():
    box = rects([[10, 10, 0, 4, 2], [10, 10, -math.pi / 2, 4, 2]])
    pts = np.array([[10, 10], [12, 11], [8, 9], [12.0001, 10], [11, 12], [12, 10.5]])
    got = geo.points_in_rects(pts, box)
    assert got.shape == (6, 2)
    assert got[:, 0].tolist() == [True, True, True, False, False, True]
    assert got[:, 1].tolist() == [True, False, False, False, True, False]
    assert geo.point_in_any([11, 12], box)
    assert not geo.point_in_any([20, 20], box)
    assert not geo.point_in_any([10, 10], np.zeros((0, 5)))
    assert not geo.points_in_rects([[np.nan, 10]], box).any()
    assert not geo.points_in_rects([[10, 10]], rects([np.nan, 10, 0, 4, 2])).any()
    with pytest.raises(ValueError):
        geo.point_in_any([1, 2, 3], box)


def test_points_in_rects_rotated_against_shapely_and_corners():
    rng = np.random.default_rng(21)
    box = random_rects(rng, 40, size=(5, 40))
    pts = rng.uniform(-10, 110, (500, 2))
    polys = shapely.polygons(to_corners(box))
    expected = shapely.covers(polys[None, :], shapely.points(pts)[:, None])
    np.testing.assert_array_equal(geo.points_in_rects(pts, box), expected)
    # every corner is on the boundary: included
    corners = to_corners(box)
    for k in range(4):
        assert geo.points_in_rects(corners[:, k], box).diagonal().all()


# ------------------------------------------------------------------------------------------
# camera frame


K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def test_reproject_pinhole_hand_case():
    depth = np.full((480, 640), 0.5, np.float32)
    cam = geo.reproject(np.array([420, 240, 0, 60, 30]), depth, K)
    assert len(cam) == 1 and cam.valid.tolist() == [True]
    np.testing.assert_allclose(cam.position[0], [0.5 * (420 - 320) / 600, 0.0, 0.5], atol=1e-12)
    assert cam.width[0] == pytest.approx(0.05)
    np.testing.assert_allclose(cam.closing[0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cam.approach[0], [0, 0, 1])
    # below the principal point, vertical opening, anisotropic focal lengths
    K2 = np.array([[600.0, 0, 320], [0, 300.0, 240], [0, 0, 1]])
    theta = math.pi / 4
    cam = geo.reproject(
        rects([[320, 300, -math.pi / 2, 60, 30], [100, 100, theta, 60, 30]]), depth, K2
    )
    np.testing.assert_allclose(cam.position[0], [0.0, 0.5 * 60 / 300, 0.5], atol=1e-12)
    assert cam.width[0] == pytest.approx(0.5 * 60 / 300)
    np.testing.assert_allclose(cam.closing[0], [0, 1, 0], atol=1e-12)
    w_expected = 0.5 * math.hypot(60 * math.cos(theta) / 600, 60 * math.sin(theta) / 300)
    assert cam.width[1] == pytest.approx(w_expected)
    direction = np.array([math.cos(theta) / 600, -math.sin(theta) / 300, 0])
    np.testing.assert_allclose(cam.closing[1], direction / np.linalg.norm(direction), atol=1e-12)
    np.testing.assert_allclose(cam.position[1], [0.5 * -220 / 600, 0.5 * -140 / 300, 0.5])
    rot = cam.rotation
    np.testing.assert_allclose(
        rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (2, 3, 3)), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(rot), 1.0)


def test_reproject_depth_holes():
    depth = np.full((480, 640), 0.5, np.float32)
    depth[240, 420] = np.nan  # hole right at the centre
    depth[238:240, 418:423] = 0.9  # a minority of outliers in the 5 x 5 window
    depth[100:120, 100:120] = np.nan  # a large hole
    depth[300, 300] = 0.0  # zero = invalid too
    cam = geo.reproject(
        rects([[420, 240, 0, 60, 30], [110, 110, 0, 60, 30], [300, 300, 0, 6, 3]]), depth, K
    )
    assert cam.valid.tolist() == [True, False, True]
    assert cam.depth[0] == pytest.approx(0.5) and cam.depth[2] == pytest.approx(0.5)
    assert np.isnan(cam.position[1]).all() and np.isnan(cam.width[1])
    with pytest.raises(ValueError, match="no valid depth"):
        geo.reproject(rects([110, 110, 0, 60, 30]), depth, K, strict=True)
    # a larger window reaches valid depth across the hole
    assert geo.reproject(rects([110, 110, 0, 60, 30]), depth, K, window=12).valid.all()
    # outside the image: no depth
    assert not geo.reproject(rects([-50, 10, 0, 6, 3]), depth, K).valid.any()
    with pytest.raises(ValueError):
        geo.reproject(rects([1, 1, 0, 6, 3]), depth, np.eye(2))
    np.testing.assert_allclose(
        geo.sample_depth(depth, [[420, 240], [110, 110]], 0), [np.nan, np.nan]
    )


def test_width_conversions():
    assert geo.pixels_to_mm(60, 0.5, 600) == pytest.approx(50.0)
    assert geo.mm_to_pixels(50, 0.5, 600) == pytest.approx(60.0)
    widths = np.array([10.0, 75.0, 150.0])
    np.testing.assert_allclose(
        geo.mm_to_pixels(geo.pixels_to_mm(widths, 0.7, 631.5), 0.7, 631.5), widths
    )
    assert np.isnan(geo.pixels_to_mm(60, 0.0, 600)) and np.isnan(geo.mm_to_pixels(5, np.nan, 600))
