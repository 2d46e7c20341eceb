"""The grasp search over the whole mask (sgcli.grasp.search) on scenes of known geometry.

A camera 0.6 m above a table, looking straight down (fx = fy = 600: a pixel is
a millimetre on the table); objects are height maps above it. Each test has
one answer that geometry decides: the handle of a mug too wide to grasp
whole, the rim of a bowl (a finger inside it), a box pressed against a
taller neighbour, a disc wider than the stroke.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgcli.geometry.camera import Plane, reproject
from sgcli.grasp.decode import mask_axis_grasps
from sgcli.grasp.search import SearchConfig, search_grasps

H, W = 240, 320
K = np.array([[600.0, 0, W / 2], [0, 600.0, H / 2], [0, 0, 1.0]])
TABLE = Plane(np.array([0.0, 0.0, -1.0]), 0.6)
YS, XS = np.mgrid[0:H, 0:W].astype(np.float64)


def depth_of(height: np.ndarray) -> np.ndarray:
    """Depth (metres) of a height map above the table (pixels near the image centre: the
    small off-axis error of a flat map is far below the tolerances)."""
    return (0.6 - height).astype(np.float32)


def disc(cx: float, cy: float, r: float) -> np.ndarray:
    return (XS - cx) ** 2 + (YS - cy) ** 2 <= r * r


def bar(x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
    return (XS >= x0) & (XS < x1) & (YS >= y0) & (YS < y1)


def test_a_mug_too_wide_to_grasp_whole_is_taken_by_its_handle():
    body = disc(140, 120, 50)  # 10 cm across: wider than an 8 cm stroke
    handle = bar(188, 112, 222, 128) & ~body  # 16 mm thick, 3.4 cm out
    mask = body | handle
    height = np.where(body, 0.10, 0.0) + np.where(handle, 0.07, 0.0)
    depth = depth_of(height)
    found = search_grasps(mask, depth, K, TABLE, 0.08)
    assert len(found) >= 1
    x, y, theta = found.rects[0, :3]
    assert handle[int(round(y)), int(round(x))], found.rects[0]  # on the handle
    # across the handle (vertical closing), opening its 16 mm plus the 1 cm clearance
    assert abs(math.remainder(theta - math.pi / 2, math.pi)) <= math.radians(15) + 1e-9
    assert found.openings[0] == pytest.approx(0.016 + 0.01, abs=0.004)
    # the pixel rectangle reprojects to that opening at the grasp level
    again = reproject(found.rects[0], depth, K, plane=TABLE, heights=found.levels[0])
    assert again.width[0] == pytest.approx(found.openings[0], rel=1e-6)
    assert found.levels[0] == pytest.approx(found.tops[0] - min(found.tops[0] / 2, 0.03))
    # the mask-axis rule tries the centre only: every direction there is wider than the stroke
    rule = reproject(mask_axis_grasps(mask), depth, K, plane=TABLE, heights=0.07)
    assert (rule.width > 0.08).all()


def test_a_bowl_is_taken_by_its_rim_with_a_finger_inside():
    outer, inner = disc(160, 120, 60), disc(160, 120, 52)  # 12 cm across, an 8 mm rim
    mask = outer
    height = np.where(outer & ~inner, 0.05, np.where(inner, 0.006, 0.0))  # its floor 6 mm up
    found = search_grasps(mask, depth_of(height), K, TABLE, 0.08)
    assert len(found) >= 1
    x, y = found.rects[0, :2]
    r = math.hypot(x - 160, y - 120)
    assert 50 <= r <= 62, found.rects[0]  # on the rim
    assert found.openings[0] == pytest.approx(0.008 + 0.01, abs=0.004)
    # closing across the rim: radially
    radial = math.atan2(-(y - 120), x - 160)
    assert abs(math.remainder(found.rects[0, 2] - radial, math.pi)) <= math.radians(16)


def test_no_jaw_lands_on_a_taller_neighbour():
    box = bar(130, 100, 170, 124)  # 4 cm x 2.4 cm, 5 cm high
    wall = bar(110, 124, 190, 150)  # a 12 cm high neighbour pressed against its long side
    height = np.where(box, 0.05, 0.0) + np.where(wall, 0.12, 0.0)
    depth = depth_of(height)
    alone = search_grasps(box, depth_of(np.where(box, 0.05, 0.0)), K, TABLE, 0.08)
    assert abs(math.remainder(alone.rects[0, 2] - math.pi / 2, math.pi)) < 1e-6  # across its short side
    found = search_grasps(box, depth, K, TABLE, 0.08)
    assert found.blocked > 0 and len(found) >= 1
    # the short side is against the wall: the jaws close along the long side instead
    assert abs(math.remainder(found.rects[0, 2], math.pi)) <= math.radians(30) + 1e-9
    assert found.openings[0] == pytest.approx(0.04 + 0.01, abs=0.004)


def test_nothing_fits_only_when_no_part_fits():
    mask = disc(160, 120, 60)  # 12 cm: no closing line fits an 8 cm stroke
    depth = depth_of(np.where(mask, 0.04, 0.0))
    found = search_grasps(mask, depth, K, TABLE, 0.08)
    assert len(found) == 0 and found.lines > 0
    # the chords near its edge are narrow enough but slip: off the contacts' friction cones
    assert found.slipping > 0 and found.too_wide + found.slipping + found.blocked == found.lines
    # the narrowest that holds: no narrower than the chord at the friction cone's edge,
    # 2 R cos(atan mu), + clearance; no wider than the diameter + clearance
    edge = 0.12 * math.cos(math.atan(SearchConfig().friction)) + 0.01
    assert edge - 0.004 <= found.narrowest_m <= 0.13 + 0.004, found.narrowest_m
    wider = search_grasps(mask, depth, K, TABLE, 0.15)
    assert len(wider) >= 1 and wider.openings[0] <= 0.15


def test_a_bump_shorter_than_a_pad_is_not_a_grasp():
    box = bar(120, 90, 200, 150)  # 8 cm x 6 cm
    sliver = bar(200, 118, 204, 121)  # a 4 x 3 mm bump: shorter than a 1 cm pad, no face for it
    mask = box | sliver
    depth = depth_of(np.where(mask, 0.04, 0.0))
    found = search_grasps(mask, depth, K, TABLE, 0.08)
    assert len(found) >= 1
    assert not any(sliver[int(round(r[1])), int(round(r[0]))] for r in found.rects)
    # without pads (and with a friction cone wide enough for its blurred corners) the bump is
    # the narrowest grasp of all
    bare = search_grasps(mask, depth, K, TABLE, 0.08, config=SearchConfig(pad_width_m=0.0, friction=10.0))
    assert sliver[int(round(bare.rects[0, 1])), int(round(bare.rects[0, 0]))]


def test_the_same_input_gives_the_same_grasps():
    mask = disc(150, 110, 20) | bar(150, 100, 220, 118)
    depth = depth_of(np.where(mask, 0.06, 0.0))
    a, b = (search_grasps(mask, depth, K, TABLE, 0.08) for _ in range(2))
    np.testing.assert_array_equal(a.rects, b.rects)
    np.testing.assert_array_equal(a.scores, b.scores)
    assert list(a.scores) == sorted(a.scores)  # best first
