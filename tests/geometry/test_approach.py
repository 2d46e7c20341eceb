"""The table plane in the camera frame, the approach along its normal, grasp depth and openings.

Synthetic frames: a tilted table of known normal seen by a known pinhole, with boxes of known
height standing on it (their top faces are planes parallel to the table).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sgcli.geometry.camera import (
    Plane,
    back_project,
    band_extent,
    fit_plane,
    grasp_depth,
    lower_to_grasp_depth,
    object_height,
    reproject,
    table_plane,
)

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
H, W = 240, 320
#: the table's upward normal (toward the camera) and offset: tilted 20 degrees about X, 5 about Y
TILT_X, TILT_Y = math.radians(20.0), math.radians(5.0)
NORMAL = np.array([math.sin(TILT_Y) * math.cos(TILT_X), -math.sin(TILT_X), -math.cos(TILT_Y) * math.cos(TILT_X)])
OFFSET = 0.6


def plane_depth(normal: np.ndarray, offset: float, k: np.ndarray = K, shape=(H, W)) -> np.ndarray:
    """(H, W) depth Z of the plane ``normal . X + offset = 0`` along every pixel's ray."""
    ys, xs = np.mgrid[: shape[0], : shape[1]]
    rays = np.stack([xs, ys, np.ones_like(xs)], axis=-1).astype(np.float64) @ np.linalg.inv(k).T
    return (-offset / (rays @ normal)).astype(np.float32)  # rays have Z = 1: t is the depth


def tilted_scene(
    boxes: list[tuple[np.ndarray, float]],
    normal: np.ndarray = NORMAL,
    offset: float = OFFSET,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rgb, depth, table mask) of a tilted table with boxes: (image mask of the top face, height).

    Every pixel of a box's mask sees its top face, the plane parallel to the table at the
    box's height; the rest sees the table. Colours: a textured green table, one plain
    colour per box.
    """
    rng = np.random.default_rng(seed)
    depth = plane_depth(normal, offset)
    rgb = np.empty((H, W, 3), np.uint8)
    rgb[:] = (40, 120, 90)
    rgb = np.clip(rgb + rng.integers(-6, 7, rgb.shape), 0, 255).astype(np.uint8)
    table = np.ones((H, W), bool)
    colours = [(200, 40, 40), (230, 200, 40), (40, 60, 200)]
    for i, (mask, height) in enumerate(boxes):
        depth[mask] = plane_depth(normal, offset - height)[mask]
        rgb[mask] = colours[i % len(colours)]
        table &= ~mask
    return rgb, depth, table


def box_mask(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
    mask = np.zeros((H, W), bool)
    mask[y0:y1, x0:x1] = True
    return mask


def cross_mask(cx: int = 160, cy: int = 120, long: int = 120, short: int = 80, bar: int = 16) -> np.ndarray:
    """A plus sign: a horizontal bar ``long`` x ``bar`` and a vertical one ``bar`` x ``short``."""
    mask = np.zeros((H, W), bool)
    mask[cy - bar // 2 : cy + bar // 2, cx - long // 2 : cx + long // 2] = True
    mask[cy - short // 2 : cy + short // 2, cx - bar // 2 : cx + bar // 2] = True
    return mask


def test_table_plane_is_the_hand_computed_normal():
    box = box_mask(130, 90, 190, 150)
    _, depth, table = tilted_scene([(box, 0.05)])
    plane = table_plane(depth, K, table, seed=0)
    assert plane is not None
    np.testing.assert_allclose(plane.normal, NORMAL, atol=1e-6)  # toward the camera
    assert plane.offset == pytest.approx(OFFSET, abs=1e-6)
    assert plane.tilt_deg == pytest.approx(math.degrees(math.acos(math.cos(TILT_Y) * math.cos(TILT_X))), abs=1e-4)
    np.testing.assert_allclose(plane.approach, -NORMAL)
    assert plane.approach[2] > 0  # down onto the table, away from the camera
    assert plane.height(np.zeros(3)) == pytest.approx(OFFSET)  # the camera is OFFSET above it
    # the fit is seeded: the same plane every time, also from the whole frame (box = outliers)
    again = table_plane(depth, K, np.ones((H, W), bool), seed=0)
    np.testing.assert_allclose(again.normal, NORMAL, atol=1e-6)
    assert again.inliers == pytest.approx(table.mean(), abs=0.02)
    assert plane.to_json()["offset_m"] == pytest.approx(OFFSET, abs=1e-6)


def test_no_plane_without_depth_or_when_not_a_table():
    _, depth, table = tilted_scene([])
    assert table_plane(depth, K, np.zeros((H, W), bool)) is None  # empty region
    holes = depth.copy()
    holes[:] = np.nan
    assert table_plane(holes, K, table) is None  # no valid depth
    # a wall seen edge-on (normal 80 degrees from the optical axis) is no table
    wall = np.array([math.sin(math.radians(80)), 0.0, -math.cos(math.radians(80))])
    wall_depth = plane_depth(wall, 0.3)
    right = np.isfinite(wall_depth) & (wall_depth > 0)
    assert table_plane(wall_depth, K, right) is None
    assert table_plane(wall_depth, K, right, max_tilt_deg=90) is not None
    # nor is a jumble of depths (few inliers)
    noise = np.random.default_rng(0).uniform(0.4, 1.0, (H, W)).astype(np.float32)
    assert table_plane(noise, K, table) is None


def test_reproject_on_the_table_plane():
    plane = Plane(NORMAL, OFFSET)
    _, depth, _ = tilted_scene([])
    rects = np.array([[160.0, 120.0, 0.0, 60.0, 30.0], [60.0, 200.0, 0.7, 40.0, 20.0], [250.0, 50.0, -1.3, 80.0, 40.0]])
    cam = reproject(rects, depth, K, plane=plane)
    assert cam.valid.all()
    np.testing.assert_allclose(cam.approach, np.tile(-NORMAL, (3, 1)))
    np.testing.assert_allclose(np.einsum("ij,ij->i", cam.closing, cam.approach), 0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(cam.closing, axis=1), 1)
    rot = cam.rotation
    np.testing.assert_allclose(np.linalg.det(rot), 1.0)
    # the opening is the distance of the jaw ends' rays met with the table (here: the centre's plane)
    for rect, width, closing in zip(rects, cam.width, cam.closing):
        x, y, theta, w, _ = rect
        u = np.array([math.cos(theta), -math.sin(theta)]) * w / 2
        ends = []
        for p in ((x, y) + u, (x, y) - u):
            ray = np.linalg.inv(K) @ np.array([p[0], p[1], 1.0])
            ends.append(ray * -OFFSET / (ray @ NORMAL))
        assert width == pytest.approx(np.linalg.norm(ends[0] - ends[1]), rel=1e-6)  # float32 depth
        np.testing.assert_allclose(closing, (ends[0] - ends[1]) / width, atol=1e-6)
        # the closing direction points to +u in the image
        assert closing @ (np.linalg.inv(K) @ np.array([u[0], u[1], 0.0])) > 0
    # a plane facing the camera gives the optical-axis formulas
    flat = np.full((H, W), 0.5, np.float32)
    facing = reproject(rects, flat, K, plane=Plane(np.array([0.0, 0.0, -1.0]), 0.5))
    axis = reproject(rects, flat, K)
    np.testing.assert_allclose(facing.width, axis.width, rtol=1e-12)
    np.testing.assert_allclose(facing.closing, axis.closing, atol=1e-12)
    np.testing.assert_allclose(facing.approach, axis.approach)
    np.testing.assert_allclose(facing.position, axis.position)


def test_grasp_depth_rule_on_boxes_of_known_height():
    assert grasp_depth(0.04, 0.03) == pytest.approx(0.02)  # half the height
    assert grasp_depth(0.10, 0.03) == pytest.approx(0.03)  # capped by the fingers
    assert grasp_depth(float("nan"), 0.03) == 0.0 and grasp_depth(-0.01, 0.03) == 0.0
    plane = Plane(NORMAL, OFFSET)
    for height in (0.04, 0.10):
        box = box_mask(130, 90, 190, 150)
        _, depth, _ = tilted_scene([(box, height)])
        top = object_height(depth, K, box, plane)
        assert top == pytest.approx(height, abs=1e-5)
        surface = reproject(np.array([160.0, 120.0, 0.0, 30.0, 15.0]), depth, K, plane=plane).position[0]
        below = grasp_depth(top, 0.03)
        point = lower_to_grasp_depth(surface, plane, top, below)
        assert plane.height(point) == pytest.approx(height - below, abs=1e-5)
        np.testing.assert_allclose(np.cross(point - surface, plane.approach), 0, atol=1e-12)
        assert (point - surface) @ plane.approach == pytest.approx(below, abs=1e-5)  # down, by the grasp depth


def test_band_extent_is_the_metric_width():
    plane = Plane(NORMAL, OFFSET)
    box = box_mask(130, 90, 190, 150)
    _, depth, table = tilted_scene([(box, 0.05)])
    rect = np.array([160.0, 120.0, 0.0, 60.0, 30.0])
    cam = reproject(rect, depth, K, plane=plane, heights=0.05)
    extent = band_extent(depth, K, box, rect, cam.closing[0], plane=plane)
    # 60 px of top face: 59 px between the first and the last pixel centre
    assert extent == pytest.approx(cam.width[0] * 59 / 60, rel=0.02)
    # every top-face point is at the box's height
    np.testing.assert_allclose(plane.height(back_project(depth, K, box)), 0.05, atol=1e-5)
    # table pixels (height ~ 0) are left out with a plane
    assert band_extent(depth, K, table, rect, cam.closing[0], plane=plane) != band_extent(
        depth, K, table, rect, cam.closing[0]
    )


def test_fit_plane_orientation():
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.2, 0.2, (500, 3))
    pts[:, 2] = 0.7
    normal, offset, fraction = fit_plane(pts, rng, 50, 0.005)
    np.testing.assert_allclose(normal, [0, 0, -1], atol=1e-9)
    assert offset == pytest.approx(0.7) and fraction == 1.0
