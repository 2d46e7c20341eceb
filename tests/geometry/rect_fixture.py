"""Rectangles for the geometry tests: random and GraspNet-size ones, and converters from
detectron2's and mmcv's rotated-box conventions (their published fixtures)."""

import math

import numpy as np

from sgcli.structures.rectangles import wrap_angle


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
