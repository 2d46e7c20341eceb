"""OcidDataset against a small OCID-grasp tree built around a real OCID frame."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from sgcli.datasets.base import FrameRef
from sgcli.datasets.imageio import read_label, write_png
from sgcli.datasets.ocid import (
    ALL_CLASSES,
    GSMR_IGNORED_CLASSES,
    GSMR_TEST_CLASSES,
    GSMR_TRAIN_CLASSES,
    XTION_INTRINSICS,
    OcidDataset,
    default_intrinsics,
    parse_labels_text,
)
from sgcli.errors import ConfigError, DataError

from . import ocid_fixture as fx

if not fx.real_frame_available():  # a missing fixture must fail loudly, not skip silently
    raise RuntimeError(f"real OCID frame not found in {fx.real_ocid_dir()}: the tests need ../shared")

KEY_A1 = f"{fx.SEQ_A}/{fx.NAME_A1}"
KEY_A2 = f"{fx.SEQ_A}/{fx.NAME_A2}"
KEY_B1 = f"{fx.SEQ_B}/{fx.NAME_B1}"


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict:
    """A fixture tree shared by the tests that only read it."""
    return fx.build_ocid_fixture(tmp_path_factory.mktemp("ocid"))


@pytest.fixture(scope="module")
def ds(built) -> OcidDataset:
    return OcidDataset(built["root"])


@pytest.fixture
def fresh(tmp_path) -> dict:
    """A fixture tree of the test's own, to damage."""
    return fx.build_ocid_fixture(tmp_path / "ocid")


def test_real_frame_location() -> None:
    # tests/datasets/ -> tests -> repository -> the folder beside it that holds shared/
    if "SGCLI_SHARED" not in os.environ:
        expected = Path(__file__).resolve().parents[3] / "shared" / "realdata" / "ocid"
        assert fx.real_ocid_dir() == expected


# ---- listing and splits --------------------------------------------------------------
def test_listing_reads_data_split_in_order(ds, built) -> None:
    refs = ds.frame_refs()
    assert refs == [
        FrameRef(KEY_A1, fx.SEQ_A),
        FrameRef(KEY_B1, fx.SEQ_B),
        FrameRef(KEY_A2, fx.SEQ_A),
    ]
    assert [r.key for r in refs] == built["training"] + built["validation"]
    assert ds.sequences() == sorted(built["sequences"])


def test_listing_reads_no_image(fresh) -> None:
    for path in fresh["root"].rglob("*.png"):
        path.unlink()
    assert len(OcidDataset(fresh["root"]).frame_refs()) == 3


def test_split_membership_and_classes(ds) -> None:
    assert set(ds.split_names) >= {"object", "object-train", "image", "image-train"}
    assert ds.folded_splits == {}
    assert [r.key for r in ds.frame_refs("object")] == [KEY_A2]  # duplicate line listed once
    assert [r.key for r in ds.frame_refs("image")] == [KEY_A2]
    assert [r.key for r in ds.frame_refs("object-train")] == [KEY_A1, KEY_B1]
    assert [r.key for r in ds.frame_refs("image-train")] == [KEY_A1, KEY_B1]

    assert ds.split_spec("object").classes == (8, 2, 20, 3, 19, 26, 21, 10)
    assert ds.split_spec("object-train").classes == GSMR_TRAIN_CLASSES
    assert len(GSMR_TRAIN_CLASSES) == 17 and len(GSMR_TEST_CLASSES) == 8
    assert ds.split_spec("image").classes == tuple(range(1, 32)) == ALL_CLASSES
    assert ds.split_spec("image-train").classes == ALL_CLASSES
    object_classes = set(GSMR_TEST_CLASSES) | set(GSMR_TRAIN_CLASSES)
    assert not object_classes & set(GSMR_IGNORED_CLASSES)
    assert object_classes | set(GSMR_IGNORED_CLASSES) == set(ALL_CLASSES)
    assert ds.split_spec("object").frames == (KEY_A2,)


def test_unknown_split_and_fold(ds) -> None:
    with pytest.raises(ConfigError, match="unknown split"):
        ds.frame_refs("novel")
    with pytest.raises(ConfigError, match="takes no --fold"):
        ds.split_spec("object", fold=0)


def test_class_names(ds) -> None:
    names = ds.class_names()
    assert sorted(names) == list(range(1, 32))
    assert names[8] == "coffee_mug" and names[26] == "soda_can" and names[31] == "unknown"


# ---- loading ------------------------------------------------------------------------------
def test_load_shapes_and_types(ds, built) -> None:
    for key in built["frames"]:
        frame = ds.load(key)
        assert frame.key == key
        assert frame.rgb.shape == (480, 640, 3) and frame.rgb.dtype == np.uint8
        assert frame.depth.shape == (480, 640) and frame.depth.dtype == np.float32
        assert frame.instances.shape == (480, 640) and frame.instances.dtype == np.int32
        assert (frame.width, frame.height) == (640, 480)
        np.testing.assert_allclose(frame.intrinsics, XTION_INTRINSICS)
        assert frame.grasps.rects.dtype == np.float32 and frame.grasps.rects.shape[1] == 5
        assert np.all(frame.grasps.scores == 1.0)


def test_load_depth_metres_nan_where_zero(ds) -> None:
    frame = ds.load(KEY_A1)
    corner = frame.depth[: fx.INVALID_CORNER, : fx.INVALID_CORNER]
    assert np.isnan(corner).all()
    assert np.isnan(frame.depth).sum() == fx.INVALID_CORNER**2
    background = (frame.instances == 0) & ~np.isnan(frame.depth)
    np.testing.assert_allclose(frame.depth[background], 1.0)
    on_3 = frame.instances == 3
    np.testing.assert_allclose(frame.depth[on_3], 0.92, rtol=1e-6)


def test_load_instance_classes_match_labels(ds, built) -> None:
    for key, info in built["frames"].items():
        frame = ds.load(key)
        assert frame.instance_classes == info["classes"]
        labels = fx.LABELS[info["seq"]]
        assert all(labels[i - 1] == c for i, c in frame.instance_classes.items())
    frame = ds.load(KEY_A1)
    assert len(frame.instance_classes) == 13
    # two instances share class 8: the class mask is their union
    np.testing.assert_array_equal(frame.class_mask(8), np.isin(frame.instances, [1, 11]))


def test_grasp_assignment_counts(ds, built) -> None:
    for key, info in built["frames"].items():
        frame = ds.load(key)
        ids, counts = np.unique(frame.grasps.instance_ids, return_counts=True)
        got = dict(zip(ids.tolist(), counts.tolist()))
        expected = {i: n for i, n in info["n_grasps"].items() if n}
        assert got == expected, key
        for instance_id, (x, y) in info["centres"].items():
            rects = frame.grasps.of_instance(instance_id).rects
            np.testing.assert_array_equal(np.rint(rects[:, 0]), x)
            np.testing.assert_array_equal(np.rint(rects[:, 1]), y)


def test_grasp_special_cases(ds, built) -> None:
    info = built["frames"][KEY_A1]
    grasps = ds.load(KEY_A1).grasps
    # class 8: instance 1's rects, a NaN rect (skipped alone), then instance 11's rects
    assert len(grasps.of_instance(1)) == 1 % 3 + 2
    assert len(grasps.of_instance(11)) == 11 % 3 + 2
    assert info["n_grasps"][8] == 0 and len(grasps.of_instance(8)) == 0  # empty file (class 5)
    assert len(grasps.of_instance(13)) == 0  # no file (class 1)
    # class 2's file has 2 + 2 stray rects: only instance 2's own are kept
    path = (
        built["root"]
        / fx.SEQ_A
        / "Annotations_per_class"
        / Path(fx.NAME_A1).stem
        / "2"
        / f"{Path(fx.NAME_A1).stem}.txt"
    )
    n_lines = len(path.read_text().splitlines())
    assert n_lines == 4 * (2 % 3 + 2 + 2)
    assert len(grasps.of_instance(2)) == 2 % 3 + 2
    # every grasp's angle is wrapped and its sizes positive
    assert np.all(grasps.rects[:, 2] >= -math.pi / 2) and np.all(grasps.rects[:, 2] < math.pi / 2)
    assert np.all(grasps.rects[:, 3:] > 0)


def test_grasp_rectangle_values_round_trip(ds) -> None:
    rects = ds.load(KEY_A1).grasps.of_instance(4).rects
    x, y = fx._interior_pixel(ds.load(KEY_A1).instances == 4)
    np.testing.assert_allclose(rects, fx._rects_at(x, y, 4 % 3 + 2, 4), atol=1e-4)


def test_read_instances_agrees_with_load(ds, built) -> None:
    for key, info in built["frames"].items():
        frame = ds.load(key)
        labels = ds.read_instances(key)
        assert (labels.height, labels.width) == (frame.height, frame.width)
        infos = labels.instances
        assert [i.instance_id for i in infos] == sorted(frame.instance_classes)
        for item in infos:
            assert item.class_id == frame.instance_classes[item.instance_id]
            assert item.area == int((frame.instances == item.instance_id).sum())
            assert item.area == info["areas"][item.instance_id]
            assert item.n_grasps == len(frame.grasps.of_instance(item.instance_id))
            assert item.n_grasps == info["n_grasps"][item.instance_id]


def test_read_instances_reads_no_rgb_or_depth(fresh) -> None:
    root = fresh["root"]
    for folder in ("rgb", "depth"):
        for path in (root / fx.SEQ_A / folder).glob("*.png"):
            path.unlink()
    labels = OcidDataset(root).read_instances(KEY_A1)
    assert len(labels.instances) == 13 and (labels.width, labels.height) == (640, 480)


def test_intrinsics_scale_with_size() -> None:
    k = default_intrinsics(320, 240)
    np.testing.assert_allclose(k, [[285.15, 0, 159.5], [0, 285.15, 119.5], [0, 0, 1]])
    np.testing.assert_allclose(default_intrinsics(640, 480), XTION_INTRINSICS)


def test_semantic_file_is_optional(fresh) -> None:
    root = fresh["root"]
    (root / fx.SEQ_A / "seg_mask_labeled_combi" / fx.NAME_A1).unlink()
    assert len(OcidDataset(root).load(KEY_A1).instance_classes) == 13


def test_parse_labels_text() -> None:
    assert parse_labels_text(" 8, 2 ,20,\n") == (8, 2, 20)
    assert parse_labels_text("8,2,\n20\n") == (8, 2, 20)
    with pytest.raises(DataError, match="entry 2"):
        parse_labels_text("8,,2")
    with pytest.raises(DataError, match="empty"):
        parse_labels_text(" \n")


# ---- split files ------------------------------------------------------------------------
def _split_file(path: Path, splits: dict) -> Path:
    path.write_text(json.dumps({"dataset": "ocid", "splits": splits}))
    return path


def test_split_file_overrides_and_extends(built, tmp_path) -> None:
    path = _split_file(
        tmp_path / "splits.json",
        {
            "object": {"frames": [KEY_A1, KEY_A2], "classes": [8, 2]},
            "ycb": {"scenes": [fx.SEQ_B], "classes": [21]},
            "folded": {"frames": [KEY_A1], "folds": [[8], [2]]},
        },
    )
    ds = OcidDataset(built["root"], split_file=path)
    assert {"object", "object-train", "image", "image-train", "ycb"} <= set(ds.split_names)
    assert ds.split_spec("object").classes == (8, 2)
    assert [r.key for r in ds.frame_refs("object")] == [KEY_A1, KEY_A2]
    assert [r.key for r in ds.frame_refs("ycb")] == [KEY_B1]
    assert ds.split_spec("ycb").classes == (21,)
    assert ds.folded_splits == {"folded": 2}
    assert ds.split_spec("folded", fold=1).classes == (2,)
    # untouched built-ins keep their definition
    assert ds.split_spec("object-train").classes == GSMR_TRAIN_CLASSES


def test_split_file_unknown_frame(built, tmp_path) -> None:
    path = _split_file(
        tmp_path / "bad.json", {"object": {"frames": [f"{fx.SEQ_A}/result_nope.png"]}}
    )
    with pytest.raises(ConfigError, match="bad.json.*not in data_split"):
        OcidDataset(built["root"], split_file=path)


def test_split_file_unknown_class(built, tmp_path) -> None:
    path = _split_file(tmp_path / "bad.json", {"object": {"frames": [KEY_A1], "classes": [8, 99]}})
    with pytest.raises(ConfigError, match=r"bad.json.*99"):
        OcidDataset(built["root"], split_file=path)


def test_split_file_unknown_scene(built, tmp_path) -> None:
    path = _split_file(tmp_path / "bad.json", {"x": {"scenes": ["ARID10/floor/top/seq99"]}})
    with pytest.raises(ConfigError, match="bad.json.*unknown scenes"):
        OcidDataset(built["root"], split_file=path)


# ---- bad inputs -----------------------------------------------------------------------------
def test_missing_root(tmp_path) -> None:
    with pytest.raises(DataError, match="not an OCID-grasp root.*OCID_ROOT"):
        OcidDataset(tmp_path / "nowhere")
    with pytest.raises(DataError, match="no data_split"):
        OcidDataset(tmp_path)


def test_missing_list_file(fresh) -> None:
    path = fresh["root"] / "data_split" / "validation_0.txt"
    path.unlink()
    with pytest.raises(DataError, match=r"validation_0\.txt: missing"):
        OcidDataset(fresh["root"])


def test_malformed_list_line(fresh) -> None:
    path = fresh["root"] / "data_split" / "training_0.txt"
    path.write_text(path.read_text() + "ARID20/table/top/seq08 result_x.png\n")
    with pytest.raises(DataError, match=r"training_0\.txt:4:"):
        OcidDataset(fresh["root"])


def test_unknown_key(ds) -> None:
    with pytest.raises(DataError, match="not an OCID-grasp frame"):
        ds.load(f"{fx.SEQ_A}/result_1999.png")
    with pytest.raises(DataError, match="not an OCID-grasp frame"):
        ds.read_instances("nonsense")


def test_unreadable_png(fresh) -> None:
    path = fresh["root"] / fx.SEQ_A / "rgb" / fx.NAME_A1
    path.write_bytes(b"\x89PNG garbage, not an image")
    with pytest.raises(DataError, match=f"{fx.NAME_A1}: not a readable image"):
        OcidDataset(fresh["root"]).load(KEY_A1)


def test_missing_depth(fresh) -> None:
    (fresh["root"] / fx.SEQ_A / "depth" / fx.NAME_A1).unlink()
    with pytest.raises(DataError, match=r"depth/result_.*file not found"):
        OcidDataset(fresh["root"]).load(KEY_A1)


def test_depth_wrong_dtype(fresh) -> None:
    path = fresh["root"] / fx.SEQ_A / "depth" / fx.NAME_A1
    write_png(path, np.full((480, 640), 100, np.uint8))
    with pytest.raises(DataError, match=f"depth/{fx.NAME_A1}.*uint16"):
        OcidDataset(fresh["root"]).load(KEY_A1)


def test_labels_missing_an_instance(fresh) -> None:
    path = fresh["root"] / fx.SEQ_A / "labels.txt"
    path.write_text(",".join(map(str, fx.LABELS[fx.SEQ_A][:12])))
    ds = OcidDataset(fresh["root"])
    with pytest.raises(DataError, match=r"labels\.txt: lists 12 instances.*\[13\]"):
        ds.load(KEY_A1)
    with pytest.raises(DataError, match=r"labels\.txt"):
        ds.read_instances(KEY_A2)


def test_labels_not_integers(fresh) -> None:
    (fresh["root"] / fx.SEQ_A / "labels.txt").write_text("8, 2, mug, 18")
    with pytest.raises(DataError, match=r"labels\.txt: entry 3 \('mug'\)"):
        OcidDataset(fresh["root"]).read_instances(KEY_A1)


def test_labels_missing_file(fresh) -> None:
    (fresh["root"] / fx.SEQ_B / "labels.txt").unlink()
    with pytest.raises(DataError, match=r"labels\.txt: missing"):
        OcidDataset(fresh["root"]).load(KEY_B1)


def test_labels_class_out_of_range(fresh) -> None:
    (fresh["root"] / fx.SEQ_B / "labels.txt").write_text(",".join(["40"] * 13))
    with pytest.raises(DataError, match=r"labels\.txt: class ids \[40\]"):
        OcidDataset(fresh["root"]).load(KEY_B1)


def test_mis_sized_mask(fresh) -> None:
    path = fresh["root"] / fx.SEQ_A / "seg_mask_instances_combi" / fx.NAME_A1
    write_png(path, np.ones((240, 320), np.uint8))
    with pytest.raises(DataError, match=f"seg_mask_instances_combi/{fx.NAME_A1}: size 320x240"):
        OcidDataset(fresh["root"]).load(KEY_A1)


def test_semantic_disagrees_with_labels(fresh) -> None:
    root = fresh["root"]
    ds = OcidDataset(root)
    instances = ds.read_instances(KEY_A1).instances
    assert instances
    path = root / fx.SEQ_A / "seg_mask_labeled_combi" / fx.NAME_A1
    semantic = read_label(path)
    mask = read_label(root / fx.SEQ_A / "seg_mask_instances_combi" / fx.NAME_A1)
    semantic[mask == 3] = 7
    write_png(path, semantic.astype(np.uint8))
    with pytest.raises(DataError, match=r"labels\.txt: instance 3 has class 20.*seg_mask_labeled"):
        ds.load(KEY_A1)


def test_bad_grasp_file(fresh) -> None:
    stem = Path(fx.NAME_A1).stem
    path = fresh["root"] / fx.SEQ_A / "Annotations_per_class" / stem / "20" / f"{stem}.txt"
    path.write_text("1 2\n3 4\n5 6\n")
    with pytest.raises(DataError, match="not a multiple of 4"):
        OcidDataset(fresh["root"]).read_instances(KEY_A1)
