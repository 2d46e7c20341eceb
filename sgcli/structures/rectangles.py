"""Grasp rectangle conventions: the one place that converts between them.

The internal form is ``(x, y, theta, w, h)`` as float arrays of shape (N, 5):

- ``x, y``: centre in pixels (x = column, y = row; image y points down);
- ``theta``: angle of the opening direction in radians, counter-clockwise on
  screen, wrapped to [-pi/2, pi/2) (a rectangle and its 180-degree turn are
  the same grasp);
- ``w``: opening width in pixels (distance between the two jaws);
- ``h``: jaw size in pixels (extent across the opening direction).

The opening direction as an image vector is ``u = (cos theta, -sin theta)``
and the jaw direction ``v = (sin theta, cos theta)``.

External forms converted here:

- GraspNet-1B ``rect/%04d.npy`` rows ``[cx, cy, open_x, open_y, height, score,
  object_id]``: ``open`` is one jaw, half the opening away from the centre, so
  ``w = 2 |open - c|`` and ``theta = atan2(-(open_y - cy), open_x - cx)``.
- Four corners ``(N, 4, 2)`` in the order of OCID-grasp / grasp_det_seg_cnn:
  edge p0-p1 is the opening (width), p1-p2 the jaw (height).
- OCID-grasp annotation text: one ``x y`` pair per line, four lines a
  rectangle; a rectangle with any NaN is skipped on its own.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sgcli.errors import DataError

GRASPNET_RECT_COLUMNS = 7


def wrap_angle(theta: np.ndarray | float) -> np.ndarray:
    """Wrap angles in radians to [-pi/2, pi/2) (the period of a grasp is pi)."""
    wrapped = np.mod(np.asarray(theta, dtype=np.float64) + math.pi / 2, math.pi) - math.pi / 2
    # mod can return exactly pi for values a hair below a multiple of pi.
    return np.where(wrapped >= math.pi / 2, wrapped - math.pi, wrapped)


def from_graspnet(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """GraspNet rect rows -> rectangles, scores and 0-based object ids.

    Args:
        rows: (N, 7) ``[cx, cy, open_x, open_y, height, score, object_id]``.

    Returns:
        rects (N, 5) float32 ``(x, y, theta, w, h)``, scores (N,) float32 and
        object ids (N,) int32 (stored as floats in the file: rounded).
    """
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, GRASPNET_RECT_COLUMNS)
    centre = rows[:, 0:2]
    delta = rows[:, 2:4] - centre
    theta = wrap_angle(np.arctan2(-delta[:, 1], delta[:, 0]))
    width = 2.0 * np.hypot(delta[:, 0], delta[:, 1])
    rects = np.stack([centre[:, 0], centre[:, 1], theta, width, rows[:, 4]], axis=1)
    return (
        rects.astype(np.float32),
        rows[:, 5].astype(np.float32),
        np.rint(rows[:, 6]).astype(np.int32),
    )


def to_graspnet(rects: np.ndarray, scores: np.ndarray, object_ids: np.ndarray) -> np.ndarray:
    """Rectangles -> GraspNet rect rows (N, 7) float32.

    The ``open`` point is put at ``centre + w/2 * u``; the other jaw would
    describe the same grasp.
    """
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    x, y, theta, w, h = rects.T
    half = w / 2.0
    open_x = x + half * np.cos(theta)
    open_y = y - half * np.sin(theta)
    rows = np.stack(
        [
            x,
            y,
            open_x,
            open_y,
            h,
            np.asarray(scores, np.float64),
            np.asarray(object_ids, np.float64),
        ],
        axis=1,
    )
    return rows.astype(np.float32)


def to_corners(rects: np.ndarray) -> np.ndarray:
    """Rectangles (N, 5) -> corners (N, 4, 2) float64, p0-p1 the opening edge."""
    rects = np.asarray(rects, dtype=np.float64).reshape(-1, 5)
    x, y, theta, w, h = rects.T
    u = np.stack([np.cos(theta), -np.sin(theta)], axis=1) * (w / 2.0)[:, None]
    v = np.stack([np.sin(theta), np.cos(theta)], axis=1) * (h / 2.0)[:, None]
    c = np.stack([x, y], axis=1)
    return np.stack([c - u - v, c + u - v, c + u + v, c - u + v], axis=1)


def from_corners(corners: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2), p0-p1 the opening edge -> rectangles (N, 5) float64.

    The centre is the mean of the four corners, ``w = |p1 - p0|``,
    ``h = |p2 - p1|`` and theta the direction of p0 -> p1.
    """
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    centre = corners.mean(axis=1)
    opening = corners[:, 1] - corners[:, 0]
    jaw = corners[:, 2] - corners[:, 1]
    theta = wrap_angle(np.arctan2(-opening[:, 1], opening[:, 0]))
    w = np.hypot(opening[:, 0], opening[:, 1])
    h = np.hypot(jaw[:, 0], jaw[:, 1])
    return np.stack([centre[:, 0], centre[:, 1], theta, w, h], axis=1)


def parse_ocid_text(text: str, source: str = "<text>") -> np.ndarray:
    """OCID-grasp annotation text -> corners (N, 4, 2) float64.

    A rectangle whose four lines hold any NaN is skipped, and only that one:
    the rectangles after it keep their alignment.

    Raises:
        DataError: a line is not two numbers, or the line count is not a
            multiple of four.
    """
    values = []
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2:
            raise DataError(
                f"{source}:{number}: expected 'x y', got {line!r}; fix or remove the line"
            )
        try:
            values.append((float(parts[0]), float(parts[1])))
        except ValueError:
            raise DataError(
                f"{source}:{number}: {line!r} is not two numbers; fix or remove the line"
            ) from None
    if len(values) % 4:
        raise DataError(
            f"{source}: {len(values)} corner lines is not a multiple of 4 (4 lines a rectangle); "
            "fix the file"
        )
    corners = np.asarray(values, dtype=np.float64).reshape(-1, 4, 2)
    valid = ~np.isnan(corners).any(axis=(1, 2))
    return corners[valid]


def read_ocid_file(path: Path) -> np.ndarray:
    """Read one OCID-grasp annotation file -> corners (N, 4, 2)."""
    try:
        text = Path(path).read_text()
    except OSError as exc:
        raise DataError(
            f"{path}: cannot read grasp annotations ({exc.strerror}); check the file"
        ) from None
    return parse_ocid_text(text, str(path))


def format_ocid_text(corners: np.ndarray) -> str:
    """Corners (N, 4, 2) -> OCID-grasp annotation text."""
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 2)
    return "".join(f"{x:.6f} {y:.6f}\n" for x, y in corners)
