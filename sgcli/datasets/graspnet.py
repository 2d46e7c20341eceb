"""GraspNet-1Billion reader (Fang et al., CVPR 2020).

Layout read (``<root>`` is the folder holding ``scenes/``)::

    scenes/scene_%04d/object_id_list.txt          one 0-based object id per line
    scenes/scene_%04d/{kinect,realsense}/
        camK.npy                                  (3, 3) intrinsics (fallback)
        rgb/%04d.png                              8-bit RGB
        depth/%04d.png                            uint16, millimetres, 0 = invalid
        label/%04d.png                            object id + 1 per pixel, 0 = background
        meta/%04d.mat                             intrinsic_matrix, cls_indexes, factor_depth
        rect/%04d.npy                             (N, 7) float32 planar grasps

Frame keys are ``scene_%04d/<camera>/%04d``; the instance id of an object is
its label value (object id + 1) and its class is the object id. Rect files
are a separate download: a frame without one has no grasps (segmentation
needs none; ``train-heads`` refuses a split without grasps).

Splits by scene range (train 0-99, seen 100-129, similar 130-159, novel
160-189) and Graspnet-10i, whose folds are not published: the default is the
40 train objects sorted, fold i = ids[10i : 10i+10], frames of scenes 0-129
(docs/datasets.md). A JSON split file replaces any of these; a split file at
``<root>/splits.json`` (as ``sgcli synth`` writes) is read when no
``--split-file`` is given.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import scipy.io

from sgcli.datasets.base import Dataset, FrameLabels, FrameRef, InstanceInfo, SplitSpec
from sgcli.datasets.camera import check_intrinsics, load_npy
from sgcli.datasets.imageio import check_depth_factor, read_depth_mm, read_label, read_rgb
from sgcli.datasets.splits import SplitDef, check_split_ids, load_split_file
from sgcli.errors import ConfigError, DataError
from sgcli.structures import rectangles
from sgcli.structures.frame import Frame, Grasps

CAMERAS = ("kinect", "realsense")
FRAMES_PER_SCENE = 256

#: GraspNet-1B's 40 training objects (0-based ids), from a public script.
TRAIN_OBJECTS = (
    0, 2, 5, 7, 8, 9, 11, 14, 15, 17, 18, 20, 21, 22, 26, 27, 29, 30, 34, 36,
    37, 38, 40, 41, 43, 44, 46, 48, 51, 52, 56, 57, 58, 60, 61, 62, 63, 66, 69, 70,
)  # fmt: skip

#: Assumption (Graspnet-10i's folds are unpublished): PFENet-style consecutive folds.
TEN_I_FOLDS = tuple(tuple(sorted(TRAIN_OBJECTS)[10 * i : 10 * i + 10]) for i in range(4))

DEFAULT_SPLITS: dict[str, SplitDef] = {
    "train": SplitDef(scenes=tuple(range(0, 100))),
    "seen": SplitDef(scenes=tuple(range(100, 130))),
    "similar": SplitDef(scenes=tuple(range(130, 160))),
    "novel": SplitDef(scenes=tuple(range(160, 190))),
    "10i": SplitDef(scenes=tuple(range(0, 130)), folds=TEN_I_FOLDS),
}

_SCENE_DIR = re.compile(r"scene_(\d{4})$")
_KEY = re.compile(r"scene_(\d{4})/(kinect|realsense)/(\d{4})$")


class GraspNetDataset(Dataset):
    """GraspNet-1B frames of one camera."""

    name = "graspnet"
    cameras = CAMERAS

    def __init__(self, root: Path, camera: str = "kinect", split_file: Path | None = None) -> None:
        super().__init__(root)
        if camera not in CAMERAS:
            raise ConfigError(f"unknown camera {camera!r}; choose kinect or realsense")
        self.camera = camera
        if not (self.root / "scenes").is_dir():
            raise DataError(
                f"{self.root}: not a GraspNet-1B root (no scenes/ folder); "
                "pass --root or set GRASPNET_ROOT"
            )
        self._scene_ids = self._list_scenes()
        if not self._scene_ids:
            raise DataError(
                f"{self.root / 'scenes'}: no scene_NNNN folders; check the dataset root"
            )
        self._frames: dict[int, list[int]] = {}
        self.splits = dict(DEFAULT_SPLITS)
        if split_file is None and (self.root / "splits.json").is_file():
            split_file = self.root / "splits.json"
        self.split_file = Path(split_file) if split_file is not None else None
        if self.split_file is not None:
            overrides = load_split_file(self.split_file, scene_type=int)
            framed = [name for name, split in overrides.items() if split.frames is not None]
            if framed:
                raise ConfigError(
                    f"{self.split_file}: split {framed[0]!r} lists \"frames\", which GraspNet splits do not "
                    "take (they cover whole scenes); give its \"scenes\" instead"
                )
            check_split_ids(overrides, self.split_file, set(self._scene_ids), self._known_objects())
            self.splits.update(overrides)
        self.split_names = tuple(self.splits)
        self.folded_splits = {n: len(s.folds) for n, s in self.splits.items() if s.folds}

    # ---- listing (reads no image) -------------------------------------------------
    def _list_scenes(self) -> list[int]:
        ids = []
        with os.scandir(self.root / "scenes") as entries:
            for entry in entries:
                match = _SCENE_DIR.match(entry.name)
                if match and entry.is_dir():
                    ids.append(int(match.group(1)))
        return sorted(ids)

    def _camera_dir(self, scene: int) -> Path:
        return self.root / "scenes" / f"scene_{scene:04d}" / self.camera

    def _scene_frames(self, scene: int) -> list[int]:
        """Frame ids of a scene, from the names in its rgb/ folder."""
        if scene not in self._frames:
            rgb_dir = self._camera_dir(scene) / "rgb"
            if not rgb_dir.is_dir():
                raise DataError(
                    f"{rgb_dir}: missing; scene_{scene:04d} has no {self.camera} images "
                    "(download that camera, or pass --camera)"
                )
            with os.scandir(rgb_dir) as entries:
                ids = [
                    int(e.name[:4])
                    for e in entries
                    if e.name.endswith(".png") and e.name[:4].isdigit()
                ]
            self._frames[scene] = sorted(ids)
        return self._frames[scene]

    def _known_objects(self) -> set[int]:
        objects: set[int] = set()
        for scene in self._scene_ids:
            path = self.root / "scenes" / f"scene_{scene:04d}" / "object_id_list.txt"
            if path.is_file():
                try:
                    objects |= {int(v) for v in path.read_text().split()}
                except (ValueError, UnicodeDecodeError) as exc:
                    raise DataError(
                        f"{path}: not a list of integer object ids ({exc}); re-extract the scene"
                    ) from None
        return objects

    def scene_ids(self) -> list[int]:
        return list(self._scene_ids)

    def split_spec(self, split: str, fold: int | None = None) -> SplitSpec:
        self.check_split(split, fold)
        spec = self.splits[split].spec(split, fold)
        scenes = None if spec.scenes is None else tuple(f"scene_{s:04d}" for s in spec.scenes)
        return SplitSpec(scenes=scenes, classes=spec.classes, frames=spec.frames)

    def frame_refs(self, split: str | None = None, fold: int | None = None) -> list[FrameRef]:
        if split is None:
            scenes = self._scene_ids
        else:
            self.check_split(split, fold)
            wanted = self.splits[split].scenes
            present = set(self._scene_ids)
            scenes = self._scene_ids if wanted is None else [s for s in wanted if s in present]
            if not scenes:
                raise DataError(
                    f"{self.root / 'scenes'}: none of the scenes of split {split!r} is present; "
                    "download them or pass a --split-file"
                )
        refs = []
        for scene in scenes:
            scene_name = f"scene_{scene:04d}"
            prefix = f"{scene_name}/{self.camera}/"
            refs.extend(FrameRef(f"{prefix}{i:04d}", scene_name) for i in self._scene_frames(scene))
        return refs

    # ---- reading one frame -----------------------------------------------------------
    def _paths(self, key: str) -> tuple[Path, str]:
        match = _KEY.match(key)
        if not match or match.group(2) != self.camera:
            raise DataError(
                f"{key!r}: not a {self.camera} frame key of the form scene_NNNN/{self.camera}/NNNN"
            )
        return self._camera_dir(int(match.group(1))), match.group(3)

    def _read_meta(self, camera_dir: Path, frame: str) -> tuple[np.ndarray, float]:
        """Intrinsics (3, 3) and depth factor from meta .mat, falling back to camK.npy."""
        path = camera_dir / "meta" / f"{frame}.mat"
        intrinsics, factor = None, 1000.0
        if path.is_file():
            try:
                meta = scipy.io.loadmat(str(path))
            except Exception as exc:  # scipy raises several types for a bad file
                raise DataError(
                    f"{path}: not a readable .mat file ({exc}); re-extract it"
                ) from None
            if "intrinsic_matrix" in meta:
                intrinsics = np.asarray(meta["intrinsic_matrix"], dtype=np.float64)
            if "factor_depth" in meta:
                try:
                    factor = float(np.asarray(meta["factor_depth"], np.float64).reshape(-1)[0])
                except (TypeError, ValueError, IndexError):
                    factor = float("nan")
                check_depth_factor(factor, f"{path}: factor_depth")
        if intrinsics is None:
            cam_k = camera_dir / "camK.npy"
            if not cam_k.is_file():
                raise DataError(
                    f"{path}: no intrinsic_matrix and no {cam_k.name} beside it; re-extract the scene"
                )
            intrinsics = load_npy(cam_k, np.float64, "re-extract the scene")
            path = cam_k
        if intrinsics.shape != (3, 3):
            raise DataError(f"{path}: intrinsics of shape {intrinsics.shape}, expected 3x3; re-extract the scene")
        check_intrinsics(intrinsics, path)
        return intrinsics, factor

    def _read_grasps(self, camera_dir: Path, frame: str) -> Grasps:
        path = camera_dir / "rect" / f"{frame}.npy"
        if not path.is_file():
            return Grasps.empty()
        try:
            rows = np.load(path)
        except (OSError, ValueError) as exc:
            raise DataError(
                f"{path}: not a readable .npy file ({exc}); re-extract the rect labels"
            ) from None
        if rows.ndim != 2 or rows.shape[1] != rectangles.GRASPNET_RECT_COLUMNS:
            raise DataError(
                f"{path}: rect array of shape {rows.shape}, expected (N, 7) rows "
                "[cx, cy, open_x, open_y, height, score, object_id]; re-extract the rect labels"
            )
        # Rows with NaN or inf are no grasps (OCID's reader drops them too).
        rows = rows[np.isfinite(rows).all(axis=1)]
        rects, scores, object_ids = rectangles.from_graspnet(rows)
        return Grasps(rects, object_ids + 1, scores)

    def rgb_path(self, key: str) -> Path:
        camera_dir, frame = self._paths(key)
        return camera_dir / "rgb" / f"{frame}.png"

    def frame_files(self, key: str, parts: tuple[str, ...] = ("image",)) -> list[Path]:
        camera_dir, frame = self._paths(key)
        files = []
        if "image" in parts:
            files += [camera_dir / "rgb" / f"{frame}.png", camera_dir / "depth" / f"{frame}.png"]
            files += [camera_dir / "meta" / f"{frame}.mat", camera_dir / "camK.npy"]
        if "masks" in parts:
            files.append(camera_dir / "label" / f"{frame}.png")
        if "grasps" in parts:
            files.append(camera_dir / "rect" / f"{frame}.npy")
        return files

    def load(self, key: str) -> Frame:
        camera_dir, frame = self._paths(key)
        rgb = read_rgb(camera_dir / "rgb" / f"{frame}.png")
        intrinsics, factor = self._read_meta(camera_dir, frame)
        depth = read_depth_mm(camera_dir / "depth" / f"{frame}.png", factor)
        label_path = camera_dir / "label" / f"{frame}.png"
        instances = read_label(label_path)
        for name, image in (("depth", depth), ("label", instances)):
            if image.shape != rgb.shape[:2]:
                raise DataError(
                    f"{camera_dir / name / frame}.png: size {image.shape[::-1]} differs from the "
                    f"rgb image's {rgb.shape[1::-1]}; re-extract the frame"
                )
        ids = np.unique(instances)
        classes = {int(i): int(i) - 1 for i in ids if i > 0}
        return Frame(
            key, rgb, depth, instances, classes, intrinsics, self._read_grasps(camera_dir, frame)
        )

    def read_instances(self, key: str) -> FrameLabels:
        camera_dir, frame = self._paths(key)
        instances = read_label(camera_dir / "label" / f"{frame}.png")
        ids, areas = np.unique(instances, return_counts=True)
        grasps = self._read_grasps(camera_dir, frame)
        grasp_ids, grasp_counts = np.unique(grasps.instance_ids, return_counts=True)
        n_grasps = dict(zip(grasp_ids.tolist(), grasp_counts.tolist()))
        infos = tuple(
            InstanceInfo(int(i), int(i) - 1, int(a), int(n_grasps.get(int(i), 0)))
            for i, a in zip(ids, areas)
            if i > 0
        )
        return FrameLabels(instances.shape[0], instances.shape[1], infos)
