"""Tests of sgcli.geometry.raster: GG-CNN's pixel-counting IoU against skimage's rule."""

import math

import cv2
import numpy as np
import pytest

from sgcli.geometry.exact_iou import paired_iou, rect_iou
from sgcli.geometry.matching import grasp_matches
from sgcli.geometry.raster import paired_raster_iou, raster_area, raster_iou
from sgcli.structures.rectangles import to_corners

from .rect_fixture import near_pairs, rects

# ------------------------------------------------------------------------------------------
# helpers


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
# GG-CNN raster IoU


def test_raster_hand_counts():
    # Integer corners x 8..12, y 9..11: the closed rule keeps 5 x 3 pixel centres.
    assert raster_area(rects([10, 10, 0, 4, 2])).tolist() == [15]
    # Half-integer corners x 8.5..12.5, y 9.5..11.5: 4 x 2 centres.
    assert raster_area(rects([10.5, 10.5, 0, 4, 2])).tolist() == [8]
    # The same rectangle turned a quarter: x 9..11, y 8..12.
    assert raster_area(rects([10, 10, -math.pi / 2, 4, 2])).tolist() == [15]
    # A diamond |dx| + |dy| <= 2 around (10, 10): 1 + 3 + 5 + 3 + 1.
    assert raster_area(
        rects([10, 10, math.pi / 4, 2 * math.sqrt(2), 2 * math.sqrt(2)])
    ).tolist() == [13]
    # Negative pixels are dropped (skimage's max(0, min)); shape clips the far side.
    assert raster_area(rects([0, 0, 0, 4, 2])).tolist() == [3 * 2]
    assert raster_area(rects([10, 10, 0, 4, 2]), shape=(11, 11)).tolist() == [3 * 2]
    # Zero size: a point on a pixel centre is one pixel (skimage's vertex test), else none.
    assert raster_area(rects([[3, 4, 0, 0, 0], [3.5, 4, 0, 0, 0]])).tolist() == [1, 0]


def test_raster_iou_hand_cases():
    # Two 5 x 3 pixel blocks sharing 3 columns: 9 / 21 (exact IoU 4 / 12).
    a = np.array([10.0, 10, 0, 4, 2])
    b = rects([12, 10, 0, 4, 2])
    assert raster_iou(a, b)[0] == pytest.approx(9 / 21)
    assert rect_iou(a, b)[0] == pytest.approx(4 / 12)
    # A decision the two rules take differently: exact IoU 8 / 32 = 0.25 (no match),
    # pixels 15 / 51 = 0.294 (match) as GG-CNN counts them.
    a = np.array([10.0, 10, 0, 10, 2])
    b = rects([16, 10, 0, 10, 2])
    assert rect_iou(a, b)[0] == pytest.approx(0.25)
    assert raster_iou(a, b)[0] == pytest.approx(15 / 51)
    assert grasp_matches(a, b).tolist() == [False]
    assert grasp_matches(a, b, mode="raster").tolist() == [True]
    # disjoint, identical, degenerate, NaN
    assert raster_iou(a, rects([100, 100, 0, 4, 4]))[0] == 0.0
    assert raster_iou(a, a[None])[0] == 1.0
    assert raster_iou(a, rects([10.5, 10, 0, 0, 0]))[0] == 0.0
    assert np.isnan(raster_iou(a, rects([np.nan, 10, 0, 4, 4]))[0])
    assert raster_iou(a, np.zeros((0, 5))).shape == (0,)


def test_raster_matches_ggcnn_reference_on_boundary_cases():
    rng = np.random.default_rng(11)
    a = boundary_cases(rng, 400)
    b = boundary_cases(rng, 400)
    # pixel counts
    expected_area = [len(skimage_rule_pixels(c)) for c in to_corners(a)]
    assert raster_area(a).tolist() == expected_area
    # GG-CNN's IoU pair by pair, and one against many
    expected = np.array([ggcnn_iou(a[i], b[i]) for i in range(len(a))])
    np.testing.assert_array_equal(paired_raster_iou(a, b), expected)
    one_vs_many = np.array([ggcnn_iou(a[3], b[i]) for i in range(len(b))])
    np.testing.assert_array_equal(raster_iou(a[3], b), one_vs_many)
    # a quarter turn of an axis-aligned box tilts its edges by 1e-16: on-edge pixels
    # fall as skimage's rounding makes them fall (164, not 9 x 19 = 171).
    tilted = rects([13, 5, -math.pi / 2, 8, 18])
    assert raster_area(tilted).tolist() == [len(skimage_rule_pixels(to_corners(tilted)[0]))]
    assert raster_area(tilted).tolist() == [164]


def test_raster_against_skimage_itself():
    """Where scikit-image is installed (it is not a dependency): its own pixels and IoU."""
    draw = pytest.importorskip("skimage.draw")
    rng = np.random.default_rng(12)
    a, b = boundary_cases(rng, 1000), boundary_cases(rng, 1000)
    for shape in (None, (30, 25)):
        expected = [len(draw.polygon(c[:, 1], c[:, 0], shape)[0]) for c in to_corners(a)]
        assert raster_area(a, shape).tolist() == expected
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
    np.testing.assert_array_equal(paired_raster_iou(a, b), expected_iou)


def test_cv2_fillpoly_is_not_the_same_rule():
    # Why the module counts pixels itself: a 3 x 3 square with half-integer corners
    # has 9 pixel centres inside (skimage's rule); cv2.fillPoly fills 16.
    corners = to_corners(rects([3, 4, 0, 3, 3]))[0]
    canvas = np.zeros((10, 10), np.uint8)
    cv2.fillPoly(canvas, [np.rint(corners * 256).astype(np.int32)], 1, shift=8)
    assert int(canvas.sum()) == 16
    assert raster_area(rects([3, 4, 0, 3, 3])).tolist() == [9]


def test_raster_decisions_agree_with_exact_on_graspnet_sizes():
    rng = np.random.default_rng(13)
    a, b = near_pairs(rng, 3000)
    exact = paired_iou(a, b) > 0.25
    raster = paired_raster_iou(a, b) > 0.25
    agreement = float((exact == raster).mean())
    assert 0.2 < exact.mean() < 0.8  # the pairs straddle the threshold
    assert agreement > 0.95, agreement
    # and the values themselves are close for rectangles this size
    assert np.abs(paired_iou(a, b) - paired_raster_iou(a, b)).mean() < 0.02


def test_raster_mode_does_not_clip_at_the_frame_border_as_ggcnn():
    """A pair crossing the far border of a 20 x 20 frame: GG-CNN (no ``shape``) counts the
    pixels beyond it, 5 / 17 (a match); clipped to the frame it would be 1 / 7 (no match)."""
    from sgcli.metrics.grasping import grasp_hits

    pred = np.array([18.0, 10, 0, 10, 10])  # columns 13..23
    gt = rects([24, 10, 0, 10, 10])  # columns 19..29
    frame = (20, 20)
    assert ggcnn_iou(pred, gt[0]) == pytest.approx(5 / 17)
    assert raster_iou(pred, gt)[0] == pytest.approx(5 / 17)
    assert raster_iou(pred, gt, shape=frame)[0] == pytest.approx(1 / 7)
    # evaluate's call path passes the frame shape: raster mode ignores it, as GG-CNN.
    assert grasp_matches(pred, gt, mode="raster", shape=frame).tolist() == [True]
    assert grasp_hits(pred, gt, "raster", frame)[1] is (ggcnn_iou(pred, gt[0]) > 0.25)
    # the clipped rule stays available
    assert grasp_matches(pred, gt, mode="raster-clip", shape=frame).tolist() == [False]
    assert grasp_hits(pred, gt, "raster-clip", frame)[1] is False


def test_raster_mode_agrees_with_ggcnn_on_border_crossing_pairs():
    rng = np.random.default_rng(12)
    frame = (40, 50)
    n, agree, differ_clipped = 0, 0, 0
    for _ in range(300):
        a = np.array([*rng.uniform(35, 55, 1), *rng.uniform(25, 45, 1), rng.uniform(-0.4, 0.4), *rng.uniform(6, 20, 2)])
        b = a + np.array([*rng.uniform(-4, 4, 2), rng.uniform(-0.2, 0.2), *rng.uniform(-3, 3, 2)])
        corners = to_corners(np.stack([a, b]))
        if not ((corners[..., 0] > frame[1] - 1).any() or (corners[..., 1] > frame[0] - 1).any()):
            continue
        n += 1
        reference = ggcnn_iou(a, b) > 0.25 + 1e-9
        agree += grasp_matches(a, b[None], mode="raster", shape=frame)[0] == reference
        differ_clipped += grasp_matches(a, b[None], mode="raster-clip", shape=frame)[0] != reference
    assert n > 100 and agree == n and differ_clipped > 0
