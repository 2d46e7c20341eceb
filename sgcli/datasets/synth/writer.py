"""Writing the GraspNet-1B layout to disk: :func:`generate_synthetic`.

A dataset is written to ``<root>.partial`` and renamed into place when complete
(``_prepare``, ``_publish``); each scene's and frame's files, the split file and the
``SYNTH.json`` marker whose ``summary`` is :class:`SynthSummary`.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import scipy.io

from sgcli.datasets.imageio import write_png
from sgcli.datasets.splits import SplitDef, write_split_file
from sgcli.datasets.synth.analytic import FRANKA
from sgcli.datasets.synth.classes import ClassDef, make_classes
from sgcli.datasets.synth.config import FRAME, LATER_OPTIONS, SCENE, SynthConfig, validate
from sgcli.datasets.synth.frame import frame as _frame  # _write's frame is the frame's arrays
from sgcli.datasets.synth.geometry import make_geometry
from sgcli.datasets.synth.objects import make_instance
from sgcli.datasets.synth.scenes import compose_scenes
from sgcli.errors import ConfigError
from sgcli.store.atomic import check_writable
from sgcli.structures.progress import Progress

MARKER = "SYNTH.json"
CAMERA = "kinect"


@dataclass
class SynthSummary:
    """What :func:`generate_synthetic` wrote."""

    root: Path
    scenes: int
    frames: int
    classes: int
    instances: int  # object instances summed over scenes
    grasps: int  # rect rows summed over frames
    bytes_written: int
    splits: dict[str, list[int]]  # split name -> scene ids


def _is_synth_output(root: Path) -> bool:
    try:
        data = json.loads((root / MARKER).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(data, dict) and data.get("generator") == "sgcli.datasets.synth"


def _prepare(root: Path) -> Path:
    if root.exists() or root.is_symlink():
        if not root.is_dir():
            raise ConfigError(
                f"{root}: exists and is not a folder; choose a new folder or remove it"
            )
        if any(root.iterdir()) and not _is_synth_output(root):
            raise ConfigError(f"{root}: exists and is not empty; choose a new folder or remove it")
    partial = root.with_name(root.name + ".partial")
    if partial.is_dir() and not partial.is_symlink():
        shutil.rmtree(partial)
    elif partial.exists() or partial.is_symlink():
        partial.unlink()
    partial.mkdir(parents=True)
    return partial


def _publish(partial: Path, root: Path) -> None:
    """Move the finished dataset to ``root``, replacing an earlier synthetic output."""
    if root.is_dir() and any(root.iterdir()):
        old = root.with_name(root.name + ".old")
        if old.exists():
            shutil.rmtree(old)
        root.rename(old)
        partial.rename(root)
        shutil.rmtree(old)
    else:
        if root.is_dir():
            root.rmdir()
        partial.rename(root)


#: the text of a MAT 5 header (116 bytes): scipy writes the creation time there, which would make
#: two runs of the same seed differ; a fixed text keeps the dataset byte-identical
_MAT_HEADER = b"MATLAB 5.0 MAT-file, written by sgcli synth".ljust(116, b" ")


def _savemat_fixed_header(path: Path, variables: dict) -> None:
    scipy.io.savemat(str(path), variables)
    with open(path, "r+b") as f:
        f.write(_MAT_HEADER)


def _config_json(config: SynthConfig) -> dict:
    """The config as SYNTH.json holds it: later options only when not at their default.

    A default dataset's marker so stays byte-identical to one written before those
    options existed.
    """
    return {k: v for k, v in asdict(config).items() if LATER_OPTIONS.get(k, object()) != v}


def _splits(config: SynthConfig, classes: list[ClassDef]) -> dict[str, SplitDef]:
    n_tr = (config.scenes + 1) // 2
    train_scenes = tuple(range(n_tr))
    test_scenes = tuple(range(n_tr, config.scenes))
    group = {
        g: tuple(c.class_id for c in classes if c.group == g) for g in ("train", "similar", "novel")
    }
    folds = tuple(
        tuple(int(c) for c in f) for f in np.array_split(np.array(sorted(group["train"])), 4)
    )
    return {
        "train": SplitDef(scenes=train_scenes, classes=group["train"]),
        "seen": SplitDef(scenes=test_scenes, classes=group["train"]),
        "similar": SplitDef(scenes=test_scenes, classes=group["similar"]),
        "novel": SplitDef(scenes=test_scenes, classes=group["novel"]),
        "10i": SplitDef(scenes=tuple(range(config.scenes)), folds=folds),
    }


def generate_synthetic(
    root: Path, config: SynthConfig, progress: Progress | None = None
) -> SynthSummary:
    """Write ``config.scenes`` x ``config.frames`` synthetic frames in the GraspNet-1B layout.

    The dataset is written to ``<root>.partial`` and renamed to ``root`` when
    complete. ``root`` may be new, empty or an earlier output of this
    generator (it is replaced).

    Args:
        root: the dataset folder to create.
        config: sizes, counts, seed and tunables.
        progress: called as ``progress(done_frames, total_frames)`` after each frame.

    Raises:
        ConfigError: an invalid config, or ``root`` holds something else.
    """
    validate(config)
    root = Path(root)
    check_writable(root, "ROOT")
    classes = make_classes(config)
    scenes = compose_scenes(config, classes)
    partial = _prepare(root)
    try:
        summary = _write(partial, root, config, classes, scenes, progress)
        _publish(partial, root)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return summary


def _write(
    out: Path,
    root: Path,
    config: SynthConfig,
    classes: list[ClassDef],
    scenes: list[list[int]],
    progress: Progress | None,
) -> SynthSummary:
    total = config.scenes * config.frames
    done = grasps = written = 0

    def track(path: Path) -> None:
        nonlocal written
        written += path.stat().st_size

    for scene_id, class_ids in enumerate(scenes):
        rng = np.random.default_rng([config.seed, SCENE, scene_id])
        geo = make_geometry(config, rng)
        instances = [make_instance(classes[c], config, rng) for c in class_ids]
        scene_dir = out / "scenes" / f"scene_{scene_id:04d}"
        cam = scene_dir / CAMERA
        for sub in ("rgb", "depth", "label", "meta", "rect"):
            (cam / sub).mkdir(parents=True, exist_ok=True)
        (scene_dir / "object_id_list.txt").write_text("".join(f"{c}\n" for c in class_ids))
        track(scene_dir / "object_id_list.txt")
        np.save(cam / "camK.npy", geo.K)
        np.save(cam / "camera_poses.npy", np.tile(np.eye(4), (config.frames, 1, 1)))
        table_in_cam = np.eye(4)
        table_in_cam[:3, :3], table_in_cam[:3, 3] = geo.R, geo.P0
        np.save(cam / "cam0_wrt_table.npy", np.linalg.inv(table_in_cam))
        for name in ("camK.npy", "camera_poses.npy", "cam0_wrt_table.npy"):
            track(cam / name)
        for frame_id in range(config.frames):
            frng = np.random.default_rng([config.seed, FRAME, scene_id, frame_id])
            frame = _frame(geo, instances, config, frng)
            name = f"{frame_id:04d}"
            write_png(cam / "rgb" / f"{name}.png", frame["rgb"])
            write_png(cam / "depth" / f"{name}.png", frame["depth"])
            write_png(cam / "label" / f"{name}.png", frame["label"])
            _savemat_fixed_header(
                cam / "meta" / f"{name}.mat",
                {
                    "cls_indexes": frame["cls_indexes"],
                    "poses": frame["poses"],
                    "intrinsic_matrix": geo.K,
                    "factor_depth": np.array([[1000.0]]),
                },
            )
            np.save(cam / "rect" / f"{name}.npy", frame["rect"])
            for path in (
                cam / "rgb" / f"{name}.png",
                cam / "depth" / f"{name}.png",
                cam / "label" / f"{name}.png",
                cam / "meta" / f"{name}.mat",
                cam / "rect" / f"{name}.npy",
            ):
                track(path)
            grasps += len(frame["rect"])
            done += 1
            if progress is not None:
                progress(done, total)

    splits = _splits(config, classes)
    write_split_file(out / "splits.json", "graspnet", splits)
    track(out / "splits.json")
    summary = SynthSummary(
        root=root,
        scenes=config.scenes,
        frames=config.frames,
        classes=config.classes,
        instances=sum(len(c) for c in scenes),
        grasps=grasps,
        bytes_written=written,
        splits={name: list(s.scenes) for name, s in splits.items()},
    )
    marker = {
        "generator": "sgcli.datasets.synth",
        "version": 1,
        "config": _config_json(config),
        "summary": {k: v for k, v in asdict(summary).items() if k != "root"},
        "scene_objects": scenes,
        "classes": [c.to_json() for c in classes],
    }
    if config.grasp_labels == "analytic":  # the gripper model the labels were made with
        marker["gripper"] = asdict(FRANKA)
    # bytes_written counts SYNTH.json too: iterate to the fixed point of its own size.
    for _ in range(8):
        size = len((json.dumps(marker, indent=2) + "\n").encode())
        if marker["summary"]["bytes_written"] == written + size:
            break
        marker["summary"]["bytes_written"] = written + size
    (out / MARKER).write_text(json.dumps(marker, indent=2) + "\n")
    summary.bytes_written = marker["summary"]["bytes_written"]
    return summary
