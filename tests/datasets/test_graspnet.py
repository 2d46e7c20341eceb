"""The GraspNet-1B reader on the real Kinect frame and on synthetic output."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from sgcli.datasets.graspnet import TEN_I_FOLDS, TRAIN_OBJECTS, GraspNetDataset
from sgcli.errors import ConfigError, DataError
from sgcli.structures import rectangles


def arrange_real_frame(realdata: Path, root: Path, scene: int = 100) -> Path:
    """Put the real frame of ../shared/realdata into the GraspNet layout as frame 0000."""
    src = realdata / "graspnet-kinect"
    cam = root / "scenes" / f"scene_{scene:04d}" / "kinect"
    for sub in ("rgb", "depth", "label", "meta", "rect"):
        (cam / sub).mkdir(parents=True, exist_ok=True)
    shutil.copy(src / "color.png", cam / "rgb" / "0000.png")
    shutil.copy(src / "depth.png", cam / "depth" / "0000.png")
    shutil.copy(src / "meta.mat", cam / "meta" / "0000.mat")
    # The frame ships no label: use the workspace mask as object 0 (label value 1).
    workspace = cv2.imread(str(src / "workspace_mask.png"), cv2.IMREAD_UNCHANGED)
    cv2.imwrite(str(cam / "label" / "0000.png"), (workspace > 0).astype(np.uint8))
    rects = np.array([[640, 360, 0.3, 60, 20], [500, 300, -1.2, 40, 20]], np.float64)
    np.save(cam / "rect" / "0000.npy", rectangles.to_graspnet(rects, [0.9, 0.4], [0, 0]))
    np.save(cam / "camK.npy", np.array([[631.55, 0, 638.43], [0, 631.21, 366.5], [0, 0, 1]]))
    (cam.parent / "object_id_list.txt").write_text("0\n")
    return cam


def test_real_kinect_frame_loads(realdata, tmp_path):
    cam = arrange_real_frame(realdata, tmp_path)
    dataset = GraspNetDataset(tmp_path)
    refs = dataset.frame_refs()
    assert [r.key for r in refs] == ["scene_0100/kinect/0000"]
    frame = dataset.load(refs[0].key)
    assert frame.rgb.shape == (720, 1280, 3) and frame.rgb.dtype == np.uint8
    assert frame.depth.shape == (720, 1280) and frame.depth.dtype == np.float32
    raw = cv2.imread(str(cam / "depth" / "0000.png"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(np.isnan(frame.depth), raw == 0) and (raw == 0).any()
    valid = raw > 0
    assert np.allclose(frame.depth[valid], raw[valid] / 1000.0)
    assert 0.2 < np.nanmedian(frame.depth) < 2.0  # a tabletop a few tens of cm away
    fx, fy, cx, cy = (
        frame.intrinsics[0, 0],
        frame.intrinsics[1, 1],
        frame.intrinsics[0, 2],
        frame.intrinsics[1, 2],
    )
    assert (fx, fy, cx, cy) == pytest.approx((631.55, 631.21, 638.43, 366.50), abs=0.01)
    assert frame.instance_classes == {1: 0}
    assert len(frame.grasps) == 2 and set(frame.grasps.instance_ids.tolist()) == {1}
    assert frame.grasps.rects[0] == pytest.approx([640, 360, 0.3, 60, 20], abs=1e-4)
    # Without meta the intrinsics come from camK.npy.
    (cam / "meta" / "0000.mat").unlink()
    assert dataset.load(refs[0].key).intrinsics[0, 0] == pytest.approx(631.55)


def test_default_splits():
    assert len(TRAIN_OBJECTS) == 40 and len(set(TRAIN_OBJECTS)) == 40
    assert [len(f) for f in TEN_I_FOLDS] == [10, 10, 10, 10]
    assert sorted(sum(TEN_I_FOLDS, ())) == sorted(TRAIN_OBJECTS)
    assert TEN_I_FOLDS[0] == (0, 2, 5, 7, 8, 9, 11, 14, 15, 17)


def make_skeleton(root: Path, scenes=range(190), frames=256) -> None:
    """An index-only GraspNet tree: empty files with the real names."""
    for s in scenes:
        rgb = root / "scenes" / f"scene_{s:04d}" / "kinect" / "rgb"
        rgb.mkdir(parents=True)
        for f in range(frames):
            (rgb / f"{f:04d}.png").touch()


def test_listing_reads_no_image_and_splits_by_scene(tmp_path):
    make_skeleton(tmp_path, scenes=[0, 99, 100, 129, 130, 160, 189], frames=3)
    dataset = GraspNetDataset(tmp_path)
    counts = {s: len(dataset.frame_refs(s, 0 if s == "10i" else None)) for s in dataset.split_names}
    assert counts == {"train": 6, "seen": 6, "similar": 3, "novel": 6, "10i": 12}
    assert dataset.split_spec("10i", 2).classes == TEN_I_FOLDS[2]
    with pytest.raises(ConfigError, match="--fold 0..3"):
        dataset.frame_refs("10i")
    with pytest.raises(ConfigError, match="unknown split"):
        dataset.frame_refs("val")


def test_full_size_listing(tmp_path):
    make_skeleton(tmp_path)
    start = time.perf_counter()
    refs = GraspNetDataset(tmp_path).frame_refs()
    elapsed = time.perf_counter() - start
    assert len(refs) == 190 * 256
    print(
        f"listed {len(refs)} frames in {elapsed:.3f} s"
    )  # a figure for the closing note; no assert on time


def test_split_file_overrides(tmp_path):
    make_skeleton(tmp_path, scenes=[0, 1, 2], frames=2)
    (tmp_path / "scenes" / "scene_0000" / "object_id_list.txt").write_text("3\n4\n")
    split_file = tmp_path / "mine.json"
    split_file.write_text(
        '{"splits": {"train": {"scenes": [0, 1]}, "tiny": {"scenes": [2], "classes": [3]}}}'
    )
    dataset = GraspNetDataset(tmp_path, split_file=split_file)
    assert len(dataset.frame_refs("train")) == 4 and len(dataset.frame_refs("tiny")) == 2
    assert dataset.split_spec("tiny").classes == (3,)
    split_file.write_text('{"splits": {"train": {"scenes": [0, 7]}}}')
    with pytest.raises(ConfigError, match=r"mine.json: split 'train' names unknown scenes \[7\]"):
        GraspNetDataset(tmp_path, split_file=split_file)
    split_file.write_text('{"splits": {"train": {"scenes": [0], "classes": [99]}}}')
    with pytest.raises(ConfigError, match="unknown class ids"):
        GraspNetDataset(tmp_path, split_file=split_file)


def test_bad_input_names_the_file(realdata, tmp_path):
    with pytest.raises(DataError, match="no scenes/ folder"):
        GraspNetDataset(tmp_path / "nowhere")
    cam = arrange_real_frame(realdata, tmp_path)
    dataset = GraspNetDataset(tmp_path)
    key = "scene_0100/kinect/0000"
    with pytest.raises(ConfigError, match="camera"):
        GraspNetDataset(tmp_path, camera="kinect2")
    with pytest.raises(DataError, match="realsense"):
        GraspNetDataset(tmp_path, camera="realsense").frame_refs()
    np.save(cam / "rect" / "0000.npy", np.zeros((4, 6), np.float32))
    with pytest.raises(DataError, match=r"rect/0000.npy: rect array of shape \(4, 6\)"):
        dataset.load(key)
    (cam / "rect" / "0000.npy").unlink()
    cv2.imwrite(str(cam / "depth" / "0000.png"), np.zeros((720, 1280), np.uint8))
    with pytest.raises(DataError, match="depth/0000.png: depth must be a single-channel uint16"):
        dataset.load(key)
    (cam / "depth" / "0000.png").write_bytes(b"not a png")
    with pytest.raises(DataError, match="depth/0000.png: not a readable image"):
        dataset.load(key)
    (cam / "depth" / "0000.png").unlink()
    with pytest.raises(DataError, match="depth/0000.png: file not found"):
        dataset.load(key)
