import math

import numpy as np
import pytest

from sgcli.errors import DataError
from sgcli.structures import rectangles


def random_rects(n=500, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack(
        [
            rng.uniform(0, 1280, n),
            rng.uniform(0, 720, n),
            rng.uniform(-math.pi / 2, math.pi / 2, n),
            rng.uniform(2, 150, n),
            rng.uniform(2, 80, n),
        ],
        axis=1,
    )


def test_wrap_angle_range_and_period():
    theta = np.linspace(-10, 10, 2001)
    wrapped = rectangles.wrap_angle(theta)
    assert wrapped.min() >= -math.pi / 2 and wrapped.max() < math.pi / 2
    # Same line direction: the difference is a multiple of pi.
    k = (theta - wrapped) / math.pi
    assert np.allclose(k, np.round(k), atol=1e-9)
    assert rectangles.wrap_angle(math.pi / 2) == pytest.approx(-math.pi / 2)


def test_graspnet_formulas_on_hand_cases():
    # centre (100, 50), open point 10 px to the right: theta 0, w 20
    rows = np.array(
        [
            [100, 50, 110, 50, 8, 0.9, 3],
            # open point straight up on screen (y smaller): counter-clockwise 90 deg -> wraps to -pi/2
            [100, 50, 100, 40, 8, 0.5, 4],
            # up-right at 45 degrees on screen
            [0, 0, 3, -3, 5, 0.2, 7.0000001],
        ],
        dtype=np.float32,
    )
    rects, scores, ids = rectangles.from_graspnet(rows)
    assert rects[0] == pytest.approx([100, 50, 0, 20, 8])
    assert rects[1] == pytest.approx([100, 50, -math.pi / 2, 20, 8])
    assert rects[2] == pytest.approx([0, 0, math.pi / 4, 2 * math.hypot(3, 3), 5], abs=1e-5)
    assert scores == pytest.approx([0.9, 0.5, 0.2])
    assert ids.tolist() == [3, 4, 7]


def test_graspnet_round_trip_exact():
    rects = random_rects()
    scores = np.linspace(0.1, 1.0, len(rects))
    ids = np.arange(len(rects)) % 88
    rows = rectangles.to_graspnet(rects, scores, ids)
    assert rows.shape == (len(rects), 7) and rows.dtype == np.float32
    back, s, i = rectangles.from_graspnet(rows)
    assert np.abs(rectangles.to_corners(back) - rectangles.to_corners(rects)).max() < 1e-3
    # Centre, width and height to 1e-4 px (float32 storage of the file).
    assert np.abs(back[:, [0, 1, 3, 4]] - rects[:, [0, 1, 3, 4]]).max() < 1e-4 * 1280
    assert i.tolist() == ids.tolist()
    # From the file's rows: rows -> rects -> rows is exact up to which jaw is "open".
    again = rectangles.to_graspnet(back, s, i)
    assert np.abs(again[:, :2] - rows[:, :2]).max() < 1e-4
    jaw = again[:, 2:4] - again[:, :2]
    orig = rows[:, 2:4] - rows[:, :2]
    assert np.minimum(np.abs(jaw - orig), np.abs(jaw + orig)).max() < 1e-3


def test_corners_round_trip_and_convention():
    rects = random_rects(seed=1)
    corners = rectangles.to_corners(rects)
    opening = np.linalg.norm(corners[:, 1] - corners[:, 0], axis=1)
    jaw = np.linalg.norm(corners[:, 2] - corners[:, 1], axis=1)
    assert np.allclose(opening, rects[:, 3]) and np.allclose(jaw, rects[:, 4])
    back = rectangles.from_corners(corners)
    assert np.abs(back - rects).max() < 1e-4
    assert np.abs(rectangles.to_corners(back) - corners).max() < 1e-4


def test_corners_match_graspnet_open_point():
    rects = random_rects(50, seed=2)
    rows = rectangles.to_graspnet(rects, np.ones(50), np.zeros(50))
    corners = rectangles.to_corners(rects)
    # The open jaw is the midpoint of the p1-p2 edge.
    assert np.abs((corners[:, 1] + corners[:, 2]) / 2 - rows[:, 2:4]).max() < 1e-3


def test_ocid_text_skips_nan_rectangle_alone():
    good = rectangles.to_corners(random_rects(3, seed=3))
    text = (
        rectangles.format_ocid_text(good[:1])
        + "nan nan\n1 2\n3 4\n5 6\n"
        + rectangles.format_ocid_text(good[1:])
    )
    corners = rectangles.parse_ocid_text(text)
    assert corners.shape == (3, 4, 2)
    assert np.abs(corners - good).max() < 1e-5


@pytest.mark.parametrize("text", ["1 2\n3 4\n5 6\n", "1 2 3\n", "a b\n1 2\n3 4\n5 6\n"])
def test_ocid_text_malformed(text):
    with pytest.raises(DataError, match="grasps.txt"):
        rectangles.parse_ocid_text(text, "grasps.txt")
