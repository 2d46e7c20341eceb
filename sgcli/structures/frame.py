"""Records every stage passes around: :class:`Frame` and :class:`Grasps`.

Conventions (all datasets, after reading):
- pixels: x = column, y = row, origin at the top-left pixel centre;
- grasp rectangles are ``(x, y, theta, w, h)``: centre, rotation in radians in
  [-pi/2, pi/2) counter-clockwise on screen (image y points down), opening
  width ``w`` along the jaw-closing direction and jaw size ``h`` across it
  (``sgcli.structures.rectangles`` owns every conversion);
- depth in metres, float32, NaN where the sensor gave nothing;
- instance ids are the values of the dataset's instance map (0 = background).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np


@dataclass
class Grasps:
    """Planar grasps of one frame.

    Attributes:
        rects: (N, 5) float32 ``[x, y, theta, w, h]``, pixels and radians.
        instance_ids: (N,) int32, the instance each grasp belongs to.
        scores: (N,) float32, higher is better (GraspNet: 1.1 - friction
            coefficient; OCID has no score and stores 1).
        polygons: (N, 4, 2) float32 ``(x, y)`` corners as annotated, p0-p1 the
            opening edge, for datasets whose annotations are quadrilaterals
            rather than exact rectangles (OCID-grasp); ``rects`` are then their
            refit rectangles. ``None`` where the rectangles are exact (GraspNet).
            A_semGR's IoU uses the polygon where there is one
            (:func:`sgcli.geometry.matching.grasp_matches`).
    """

    rects: np.ndarray
    instance_ids: np.ndarray
    scores: np.ndarray
    polygons: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.rects = np.asarray(self.rects, dtype=np.float32).reshape(-1, 5)
        self.instance_ids = np.asarray(self.instance_ids, dtype=np.int32).reshape(-1)
        self.scores = np.asarray(self.scores, dtype=np.float32).reshape(-1)
        n = len(self.rects)
        if len(self.instance_ids) != n or len(self.scores) != n:
            raise ValueError(
                f"Grasps: {n} rects but {len(self.instance_ids)} instance ids "
                f"and {len(self.scores)} scores"
            )
        if self.polygons is not None:
            self.polygons = np.asarray(self.polygons, dtype=np.float32).reshape(-1, 4, 2)
            if len(self.polygons) != n:
                raise ValueError(f"Grasps: {n} rects but {len(self.polygons)} polygons")

    def select(self, keep: np.ndarray) -> Grasps:
        """The grasps picked by a boolean mask or index array, polygons included."""
        return Grasps(
            self.rects[keep],
            self.instance_ids[keep],
            self.scores[keep],
            None if self.polygons is None else self.polygons[keep],
        )

    @classmethod
    def empty(cls) -> Grasps:
        return cls(np.zeros((0, 5), np.float32), np.zeros(0, np.int32), np.zeros(0, np.float32))

    def __len__(self) -> int:
        return len(self.rects)

    def of_instance(self, instance_id: int) -> Grasps:
        """The grasps of one instance, in their stored order."""
        return self.select(self.instance_ids == instance_id)

    @classmethod
    def concatenate(cls, parts: list[Grasps]) -> Grasps:
        """The grasps of ``parts`` in order; polygons kept only when every part has them."""
        if not parts:
            return cls.empty()
        with_polygons = all(p.polygons is not None for p in parts)
        return cls(
            np.concatenate([p.rects for p in parts]),
            np.concatenate([p.instance_ids for p in parts]),
            np.concatenate([p.scores for p in parts]),
            np.concatenate([p.polygons for p in parts]) if with_polygons else None,
        )


@dataclass
class Frame:
    """One RGB-D frame with its labels.

    Attributes:
        key: unique key within its dataset, e.g. ``scene_0100/kinect/0000``.
        rgb: (H, W, 3) uint8, RGB order.
        depth: (H, W) float32 metres, NaN = invalid; ``None`` when the frame
            has no depth image.
        instances: (H, W) int32 instance ids, 0 = background.
        instance_classes: instance id -> class id of every labelled instance.
        intrinsics: (3, 3) float64 pinhole camera matrix, or ``None`` if unknown.
        grasps: the frame's grasp rectangles.
    """

    key: str
    rgb: np.ndarray
    depth: np.ndarray | None
    instances: np.ndarray
    instance_classes: dict[int, int]
    intrinsics: np.ndarray | None
    grasps: Grasps = field(default_factory=Grasps.empty)

    @property
    def height(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def width(self) -> int:
        return int(self.rgb.shape[1])

    def instance_mask(self, instance_id: int) -> np.ndarray:
        """(H, W) bool mask of one instance."""
        return self.instances == instance_id

    def class_mask(self, class_id: int) -> np.ndarray:
        """(H, W) bool mask of every instance of a class (the semantic mask)."""
        ids = [i for i, c in self.instance_classes.items() if c == class_id]
        return np.isin(self.instances, ids)


class FrameSource(Protocol):
    """Anything that reads frames by key: a dataset reader (``sgcli.datasets.base.Dataset``)."""

    def load(self, key: str) -> Frame: ...


class FrameFiles(Protocol):
    """A dataset's frame files, for backends that match frames by file name (``coco-json``):
    ``sgcli.datasets.base.Dataset`` is one."""

    root: Path

    def frame_refs(self, split: str | None = None, fold: int | None = None) -> list: ...

    def rgb_path(self, key: str) -> Path: ...
