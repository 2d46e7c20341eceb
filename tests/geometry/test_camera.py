"""Tests of sgcli.geometry.camera: reprojection to the camera frame, widths in mm."""

import math

import numpy as np
import pytest

from sgcli.geometry.camera import mm_to_pixels, pixels_to_mm, reproject, sample_depth

from .rect_fixture import rects

# ------------------------------------------------------------------------------------------
# camera frame


K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])


def test_reproject_pinhole_hand_case():
    depth = np.full((480, 640), 0.5, np.float32)
    cam = reproject(np.array([420, 240, 0, 60, 30]), depth, K)
    assert len(cam) == 1 and cam.valid.tolist() == [True]
    np.testing.assert_allclose(cam.position[0], [0.5 * (420 - 320) / 600, 0.0, 0.5], atol=1e-12)
    assert cam.width[0] == pytest.approx(0.05)
    np.testing.assert_allclose(cam.closing[0], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cam.approach[0], [0, 0, 1])
    # below the principal point, vertical opening, anisotropic focal lengths
    K2 = np.array([[600.0, 0, 320], [0, 300.0, 240], [0, 0, 1]])
    theta = math.pi / 4
    cam = reproject(rects([[320, 300, -math.pi / 2, 60, 30], [100, 100, theta, 60, 30]]), depth, K2)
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
    cam = reproject(
        rects([[420, 240, 0, 60, 30], [110, 110, 0, 60, 30], [300, 300, 0, 6, 3]]), depth, K
    )
    assert cam.valid.tolist() == [True, False, True]
    assert cam.depth[0] == pytest.approx(0.5) and cam.depth[2] == pytest.approx(0.5)
    assert np.isnan(cam.position[1]).all() and np.isnan(cam.width[1])
    with pytest.raises(ValueError, match="no valid depth"):
        reproject(rects([110, 110, 0, 60, 30]), depth, K, strict=True)
    # a larger window reaches valid depth across the hole
    assert reproject(rects([110, 110, 0, 60, 30]), depth, K, window=12).valid.all()
    # outside the image: no depth
    assert not reproject(rects([-50, 10, 0, 6, 3]), depth, K).valid.any()
    with pytest.raises(ValueError):
        reproject(rects([1, 1, 0, 6, 3]), depth, np.eye(2))
    np.testing.assert_allclose(sample_depth(depth, [[420, 240], [110, 110]], 0), [np.nan, np.nan])


def test_width_conversions():
    assert pixels_to_mm(60, 0.5, 600) == pytest.approx(50.0)
    assert mm_to_pixels(50, 0.5, 600) == pytest.approx(60.0)
    widths = np.array([10.0, 75.0, 150.0])
    np.testing.assert_allclose(mm_to_pixels(pixels_to_mm(widths, 0.7, 631.5), 0.7, 631.5), widths)
    assert np.isnan(pixels_to_mm(60, 0.0, 600)) and np.isnan(mm_to_pixels(5, np.nan, 600))
