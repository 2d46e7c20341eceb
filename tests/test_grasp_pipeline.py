"""``sgcli grasp``, ``Pipeline.grasp`` and ``sgcli support add`` on synthetic scenes."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from sgcli import Pipeline, SupportPicture, load_supports
from sgcli.cli import app
from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.imageio import write_png
from sgcli.structures import rle as rle_utils

runner = CliRunner()
QUERY = "scene_0004/kinect/0000"


def invoke(*args):
    return runner.invoke(app, ["--quiet", *[str(a) for a in args]])


def support_of(dataset, class_id, not_scene):
    """The first instance of a class in a scene other than ``not_scene``."""
    for ref in dataset.frame_refs():
        if ref.scene != not_scene:
            frame = dataset.load(ref.key)
            if class_id in frame.instance_classes.values():
                return frame, frame.class_mask(class_id)
    raise AssertionError(f"no support of class {class_id}")


@pytest.fixture(scope="module")
def scene(synth_root, tmp_path_factory):
    """A query frame written as robot files, and support pairs for a present and an absent class."""
    dataset = GraspNetDataset(synth_root)
    query = dataset.load(QUERY)
    classes = sorted(query.instance_classes.values())
    # Targets the paper's filter can keep (at least 0.3 % of the frame).
    present = [c for c in classes if query.class_mask(c).mean() >= 0.003]
    absent = sorted(set(range(8)) - set(classes))
    folder = tmp_path_factory.mktemp("robot")
    write_png(folder / "rgb.png", query.rgb)
    cv2.imwrite(str(folder / "depth.png"), np.nan_to_num(query.depth * 1000).astype(np.uint16))
    (folder / "K.json").write_text(json.dumps({"K": query.intrinsics.tolist()}))
    supports = {}
    for c in present + absent:
        frame, mask = support_of(dataset, c, QUERY.split("/")[0])
        write_png(folder / f"s{c}.png", frame.rgb)
        write_png(folder / f"s{c}.mask.png", mask.astype(np.uint8) * 255)
        supports[c] = f"{folder / f's{c}.png'}:{folder / f's{c}.mask.png'}"
    return dataset, query, folder, supports, present, absent


def test_api_finds_each_present_target(scene):
    dataset, query, folder, supports, present, _ = scene
    pipeline = Pipeline()  # classic + handcrafted, no heads: the mask's minor axis
    hits = 0
    for c in present:
        result = pipeline.grasp(query.rgb, query.depth, query.intrinsics, load_supports(supports[c]))
        assert result.found and result.grasp_source == "mask-axis"
        x, y = (int(round(v)) for v in result.grasp_px[:2])
        hits += bool(query.class_mask(c)[y, x])
        # The camera-frame centre is the pinhole back-projection of the pixel centre.
        K = query.intrinsics
        z = result.position_m[2]
        assert result.position_m[0] == pytest.approx(z * (result.grasp_px[0] - K[0, 2]) / K[0, 0], abs=1e-6)
        assert 0.3 < z < 1.0 and result.opening_m > 0
        assert result.approach.tolist() == [0.0, 0.0, 1.0]
        assert len(result.candidates) >= 1
    print(f"grasp on the target for {hits} of {len(present)} classes")
    assert hits >= len(present) - 1


def test_cli_present_exit_0_absent_exit_3(scene, tmp_path):
    dataset, query, folder, supports, present, absent = scene
    base = ["grasp", "--rgb", folder / "rgb.png", "--depth", folder / "depth.png", "--intrinsics", folder / "K.json"]
    pipeline = Pipeline()
    sims = {
        c: pipeline.grasp(query.rgb, query.depth, query.intrinsics, load_supports(supports[c])).similarity
        for c in present + absent
    }
    print("similarity of the best candidate per support class:", {c: round(s, 3) for c, s in sims.items()})
    threshold = 0.85
    c_present = max(present, key=lambda c: sims[c])
    c_absent = min(absent, key=lambda c: sims[c])
    assert sims[c_present] >= threshold > sims[c_absent]
    out = tmp_path / "g.json"
    result = invoke(*base, "--support", supports[c_present], "--threshold", threshold, "--out", out, "--overlay", tmp_path / "o.png")
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["found"] and set(data["grasp_px"]) == {"x", "y", "theta", "w", "h"}
    mask = rle_utils.decode_one(rle_utils.from_json(data["mask_rle"]))
    assert (mask & query.class_mask(c_present)).sum() / mask.sum() > 0.8
    assert len(data["camera_frame"]["position_m"]) == 3
    assert cv2.imread(str(tmp_path / "o.png")).shape == query.rgb.shape
    result = invoke(*base, "--support", supports[c_absent], "--threshold", threshold, "--out", out)
    assert result.exit_code == 3, result.output
    assert json.loads(out.read_text())["found"] is False


def test_support_sets(scene, tmp_path):
    dataset, query, folder, supports, present, _ = scene
    c = present[0]
    image, mask = supports[c].split(":")
    result = invoke("support", "add", "thing", image, "--mask", mask, "--supports-dir", tmp_path)
    assert result.exit_code == 0, result.output
    ys, xs = np.nonzero(cv2.imread(mask, cv2.IMREAD_GRAYSCALE))
    box = f"{xs.min()},{ys.min()},{xs.max() - xs.min() + 1},{ys.max() - ys.min() + 1}"
    result = invoke("support", "add", "thing", image, "--box", box, "--supports-dir", tmp_path)
    assert result.exit_code == 0 and "2 picture(s)" in result.output
    loaded = load_supports("thing", tmp_path)
    assert len(loaded) == 2 and loaded[0].mask.sum() == (cv2.imread(mask, 0) > 0).sum()
    assert loaded[1].mask.sum() == (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)  # the box as mask
    base = ["grasp", "--rgb", folder / "rgb.png", "--depth", folder / "depth.png", "--intrinsics", folder / "K.json"]
    result = invoke(*base, "--support", "thing", "--supports-dir", tmp_path, "--out", tmp_path / "g.json")
    assert result.exit_code == 0, result.output


def test_sam_box_prompt_uses_sam(scene):
    from sgcli.segment.sam import segment_box
    from tests.segment.test_sam import tiny_sam  # a tiny randomly initialised SAM

    _, query, *_ = scene
    mask = segment_box(tiny_sam(), query.rgb, (10, 10, 40, 30))
    assert mask.shape == query.rgb.shape[:2] and mask.dtype == bool


def test_bad_input(scene, tmp_path):
    dataset, query, folder, supports, present, _ = scene
    small = tmp_path / "small.png"
    write_png(small, query.rgb[:50, :50])
    small_mask = tmp_path / "small_mask.png"
    write_png(small_mask, np.full((50, 50), 255, np.uint8))
    K_bad = tmp_path / "K.json"
    K_bad.write_text("[[1, 0], [0, 1]]")
    empty = tmp_path / "empty.png"
    write_png(empty, np.zeros(query.rgb.shape[:2], np.uint8))
    image = supports[present[0]].split(":")[0]
    base = ["grasp", "--depth", folder / "depth.png", "--support", supports[present[0]], "--out", tmp_path / "g.json"]
    cases = [
        ([*base, "--rgb", small, "--intrinsics", folder / "K.json"], "pass the registered depth"),
        ([*base, "--rgb", folder / "rgb.png", "--intrinsics", K_bad], "expected a 3x3 matrix"),
        (["grasp", "--rgb", folder / "rgb.png", "--depth", folder / "depth.png", "--intrinsics", folder / "K.json",
          "--support", f"{image}:{empty}"], "support mask is empty"),
        (["grasp", "--rgb", folder / "rgb.png", "--depth", folder / "depth.png", "--intrinsics", folder / "K.json",
          "--support", f"{image}:{small_mask}"], "give the mask of that image"),
        (["support", "add", "x", image, "--supports-dir", tmp_path], "exactly one of --mask"),
    ]  # fmt: skip
    for args, needle in cases:
        result = invoke(*args)
        assert result.exit_code == 2, (args, result.output)
        assert needle in result.output.replace("\n", ""), result.output
        assert "Traceback" not in result.output
    with pytest.raises(Exception, match="empty"):
        SupportPicture(query.rgb, np.zeros(query.rgb.shape[:2], bool))
