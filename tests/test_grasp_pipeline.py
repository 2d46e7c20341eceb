"""``sgcli grasp``, ``Pipeline.grasp`` and ``sgcli support add`` on synthetic scenes."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest
import torch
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


@pytest.mark.parametrize("rule", ["axis", "search"])
def test_api_finds_each_present_target(scene, rule):
    dataset, query, folder, supports, present, _ = scene
    pipeline = Pipeline(grasp_rule=rule)  # classic + handcrafted, no heads
    hits = 0
    for c in present:
        result = pipeline.grasp(query.rgb, query.depth, query.intrinsics, load_supports(supports[c]))
        assert result.found and result.grasp_source == f"mask-{rule}"
        x, y = (int(round(v)) for v in result.grasp_px[:2])
        hits += bool(query.class_mask(c)[y, x])
        # The surface point is the pinhole back-projection of the pixel centre.
        K = query.intrinsics
        z = result.surface_m[2]
        assert result.surface_m[0] == pytest.approx(z * (result.grasp_px[0] - K[0, 2]) / K[0, 0], abs=1e-6)
        assert 0.3 < z < 1.0 and 0 < result.opening_m <= 0.08
        # The approach is the table's normal, down onto it; the jaws close across it.
        assert result.approach_source == "table-normal" and result.table_plane is not None
        np.testing.assert_allclose(result.approach, -result.table_plane.normal)
        assert abs(result.approach @ result.closing) < 1e-9
        # The grasp point: grasp_depth_m below the object's top along the approach (the search:
        # below the top of the part it grasps, the surface at the centre within depth noise).
        plane = result.table_plane
        top = result.object_height_m if rule == "axis" else float(plane.height(result.surface_m))
        tolerance = 1e-6
        assert result.grasp_depth_m == pytest.approx(min(top / 2, 0.03), abs=tolerance)
        assert plane.height(result.position_m) == pytest.approx(top - result.grasp_depth_m, abs=tolerance)
        np.testing.assert_allclose(np.cross(result.position_m - result.surface_m, result.approach), 0, atol=1e-9)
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
    # the overlay: the frame enlarged by a whole factor (a small frame is drawn at least 640 wide)
    overlay = cv2.imread(str(tmp_path / "o.png")).shape
    factor = overlay[1] // query.rgb.shape[1]
    assert factor >= 1 and overlay == (query.rgb.shape[0] * factor, query.rgb.shape[1] * factor, 3)
    result = invoke(*base, "--support", supports[c_absent], "--threshold", threshold, "--out", out)
    assert result.exit_code == 3, result.output
    assert json.loads(out.read_text())["found"] is False


def test_support_sets(scene, tmp_path):
    dataset, query, folder, supports, present, _ = scene
    c = present[0]
    image, mask = supports[c].split(":")
    result = invoke("support", "add", "thing", image, "--mask", mask, "--supports-dir", tmp_path)
    assert result.exit_code == 0, result.output
    assert load_supports("thing", tmp_path)[0].mask.sum() == (cv2.imread(mask, 0) > 0).sum()
    # A second picture, boxed: the query frame's view of the class (the same picture and mask
    # again would add nothing: a rerun after a kill must not duplicate a support).
    instance = min(i for i, k in query.instance_classes.items() if k == c)
    truth = query.instance_mask(instance)
    ys, xs = np.nonzero(truth)
    box = f"{xs.min()},{ys.min()},{xs.max() - xs.min() + 1},{ys.max() - ys.min() + 1}"
    result = invoke("support", "add", "thing", folder / "rgb.png", "--box", box, "--supports-dir", tmp_path)
    assert result.exit_code == 0 and "2 picture(s)" in result.output
    loaded = load_supports("thing", tmp_path)
    assert len(loaded) == 2
    # without SAM the box becomes a GrabCut mask: the object, not the whole rectangle
    box_area = (xs.max() - xs.min() + 1) * (ys.max() - ys.min() + 1)
    iou = (loaded[1].mask & truth).sum() / (loaded[1].mask | truth).sum()
    assert iou >= 0.8 and (truth.sum() == box_area or loaded[1].mask.sum() < box_area), iou
    index = json.loads((tmp_path / "thing" / "support.json").read_text())
    assert index["pictures"][1]["source"].startswith("GrabCut in box")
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


# ---- a grasp a robot can execute: tilted table, stroke, grasp depth ---------------------------


@pytest.fixture(scope="module")
def tilted():
    """A table tilted ~21 degrees from facing the camera, a cross 5 cm high and a box 8 cm high."""
    from tests.geometry.test_approach import box_mask, cross_mask, tilted_scene

    cross, box = cross_mask(), box_mask(30, 30, 60, 54)
    rgb, depth, _ = tilted_scene([(cross, 0.05), (box, 0.08)])
    return rgb, depth, cross, box


@pytest.mark.parametrize("rule", ["axis", "search"])
def test_approach_along_the_table_normal_and_grasp_depth(tilted, rule):
    from tests.geometry.test_approach import NORMAL, K

    rgb, depth, _, box = tilted
    for finger_depth, below in ((0.03, 0.03), (0.05, 0.04)):  # min(height / 2, finger_depth)
        pipeline = Pipeline(finger_depth=finger_depth, grasp_rule=rule)
        result = pipeline.grasp(rgb, depth, K, [SupportPicture(rgb, box)])
        assert result.found and result.grasp_rank == 0 and result.reason is None
        assert result.approach_source == "table-normal"
        np.testing.assert_allclose(result.table_plane.normal, NORMAL, atol=1e-4)
        np.testing.assert_allclose(result.approach, -NORMAL, atol=1e-4)  # down onto the table
        assert abs(result.approach @ result.closing) < 1e-9
        assert result.object_height_m == pytest.approx(0.08, abs=1e-4)
        # the axis rule: below the object's top; the search: below the surface at its centre
        top = 0.08 if rule == "axis" else float(result.table_plane.height(result.surface_m))
        assert top == pytest.approx(0.08, abs=5e-4)
        assert result.grasp_depth_m == pytest.approx(below, abs=1e-4 if rule == "axis" else 5e-4)
        assert result.table_plane.height(result.position_m) == pytest.approx(top - result.grasp_depth_m, abs=1e-4)
        assert (result.position_m - result.surface_m) @ result.approach == pytest.approx(result.grasp_depth_m, abs=1e-4)
        data = result.to_json()["camera_frame"]
        assert data["approach_source"] == "table-normal" and data["grasp_depth_m"] == pytest.approx(result.grasp_depth_m)
    plane = result.to_json()["table_plane"]
    assert set(plane) == {"normal", "offset_m", "inliers", "tilt_deg"}
    print(f"\ntilted table: approach {math.degrees(math.acos(result.approach[2])):.2f} deg off the optical axis")


@pytest.mark.parametrize("rule", ["axis", "search"])
def test_no_plane_falls_back_to_the_optical_axis(tilted, rule):
    from sgcli.segment.candidate_filter import FilterConfig
    from tests.geometry.test_approach import K

    rgb, depth, _, box = tilted
    pipeline = Pipeline(filter_config=FilterConfig(enabled=False), grasp_rule=rule)
    result = pipeline.grasp(rgb, depth, K, [SupportPicture(rgb, box)])
    assert result.found and result.table_plane is None
    assert result.approach_source == "optical-axis" and result.approach.tolist() == [0.0, 0.0, 1.0]
    assert result.closing[2] == 0.0 and result.object_height_m is None
    if rule == "axis":  # no table: the height is unknown, the grasp point stays on the surface
        assert result.grasp_depth_m == 0.0
        np.testing.assert_array_equal(result.position_m, result.surface_m)
    else:  # the search measures the part's top above the local table around the mask
        assert result.grasp_depth_m == pytest.approx(0.03)
        np.testing.assert_allclose(result.position_m, result.surface_m + [0, 0, 0.03])
    data = result.to_json()
    assert data["table_plane"] is None and data["camera_frame"]["approach_source"] == "optical-axis"


def test_stroke_takes_the_next_best_mask_axis_grasp(tilted):
    from tests.geometry.test_approach import K

    rgb, depth, cross, _ = tilted
    support = [SupportPicture(rgb, cross)]
    wide = Pipeline(max_opening=0.25, grasp_rule="axis").grasp(rgb, depth, K, support)
    assert wide.found and wide.grasp_rank == 0 and wide.skipped == []  # across the minor axis: 19 cm
    narrow = Pipeline(grasp_rule="axis").grasp(rgb, depth, K, support)  # the Franka's 8 cm
    assert narrow.found and narrow.grasp_rank >= 1
    assert narrow.opening_m <= 0.08 < wide.opening_m
    assert [s["rank"] for s in narrow.skipped] == list(range(narrow.grasp_rank))
    assert all(s["opening_m"] > 0.08 and s["why"] == "wider than max_opening" for s in narrow.skipped)
    assert narrow.skipped[0]["opening_m"] == pytest.approx(wide.opening_m)
    # the pixel rectangle reprojects to the metric opening
    from sgcli.geometry.camera import reproject

    again = reproject(narrow.grasp_px, depth, K, plane=narrow.table_plane, heights=narrow.object_height_m)
    assert again.width[0] == pytest.approx(narrow.opening_m, rel=1e-9)
    none = Pipeline(max_opening=0.02, grasp_rule="axis").grasp(rgb, depth, K, support)
    assert not none.found and none.grasp_px is None and "--max-opening 0.020" in none.reason
    assert none.to_json()["reason"] == none.reason and len(none.skipped) == 12
    print(f"\ncross: minor axis opens {wide.opening_m:.3f} m; with an 8 cm stroke grasp {narrow.grasp_rank} "
          f"opens {narrow.opening_m:.3f} m")  # fmt: skip


def test_stroke_takes_the_next_best_heads_grasp(tilted, tmp_path):
    from sgcli.grasp.bins import Bins
    from sgcli.grasp.checkpoint import HeadsCheckpoint
    from sgcli.grasp.heads import get_preset
    from tests.geometry.test_approach import K

    rgb, depth, _, box = tilted
    heads = tmp_path / "heads.pt"  # real (untrained) heads: the decoder's ranked grasps of their maps
    torch.manual_seed(0)
    checkpoint = HeadsCheckpoint(get_preset("cpu"), Bins(), "graspnet", "candidate")
    checkpoint.state = {h: checkpoint.model(h).state_dict() for h in ("quality", "angle", "width")}
    checkpoint.save(heads)  # fixed random weights: every Pipeline below loads the same heads
    supports = [SupportPicture(rgb, box)]
    none_fit = Pipeline(heads=heads, max_opening=1e-6).grasp(rgb, depth, K, supports)
    assert not none_fit.found and "fits the gripper" in none_fit.reason
    openings = [s["opening_m"] for s in none_fit.skipped]  # every ranked grasp, best first
    assert len(openings) > 1
    # a stroke that the best grasp exceeds but a later one fits: the first of those is taken
    later = [i for i in range(1, len(openings)) if openings[i] < openings[0]]
    assert later, openings
    stroke = openings[later[0]]
    result = Pipeline(heads=heads, max_opening=stroke).grasp(rgb, depth, K, supports)
    expected = next(i for i, o in enumerate(openings) if o <= stroke)
    assert result.found and result.grasp_source == "heads" and result.grasp_rank == expected > 0
    assert result.opening_m == pytest.approx(openings[expected]) and result.opening_m <= stroke
    assert all(s["opening_m"] > stroke for s in result.skipped)


def test_decode_grasps_ranks_alternatives():
    from sgcli.grasp.bins import Bins
    from sgcli.grasp.decode import decode_grasp, decode_grasps
    from sgcli.grasp.targets import WorkGrid

    grid = WorkGrid.for_frame(120, 160, 160)
    bins = Bins(width_max=90.0, width_unit="px")
    q = np.full((2, grid.padded_height, grid.padded_width), 0.0, np.float32)
    yy, xx = np.mgrid[: grid.padded_height, : grid.padded_width]
    q[1] = 6 * np.exp(-((xx - 40) ** 2 + (yy - 40) ** 2) / 50) + 4 * np.exp(-((xx - 120) ** 2 + (yy - 80) ** 2) / 50)
    angle = np.zeros((18, *q.shape[1:]), np.float32)
    width = np.zeros((bins.n_width_classes, *q.shape[1:]), np.float32)
    width[3, :, :80] = 5.0  # the best peak's width class 3, the other's class 1
    width[1, :, 80:] = 5.0
    ranked = decode_grasps(q, angle, width, grid, bins, None, None, np.random.default_rng(0), k=5, spacing=4)
    first = decode_grasp(q, angle, width, grid, bins, None, None, np.random.default_rng(0))
    np.testing.assert_array_equal(ranked[0].rect, first.rect)
    assert len(ranked) == 5 and [r.quality for r in ranked[1:]] == sorted((r.quality for r in ranked[1:]), reverse=True)
    centres = np.array([r.rect[:2] for r in ranked])
    gaps = np.linalg.norm(centres[:, None] - centres[None], axis=2) + np.eye(5) * 99
    assert gaps.min() > 4  # suppression: no two within `spacing` grid pixels (scale 1 here)
    again = decode_grasps(q, angle, width, grid, bins, None, None, np.random.default_rng(0), k=5, spacing=4)
    assert [r.rect.tolist() for r in again] == [r.rect.tolist() for r in ranked]


def test_cli_stroke_exit_3_with_a_reason(tilted, tmp_path):
    from tests.geometry.test_approach import K

    rgb, depth, cross, _ = tilted
    write_png(tmp_path / "rgb.png", rgb)
    np.save(tmp_path / "depth.npy", depth)
    (tmp_path / "K.json").write_text(json.dumps({"K": K.tolist()}))
    write_png(tmp_path / "mask.png", cross.astype(np.uint8) * 255)
    out = tmp_path / "g.json"
    base = ["grasp", "--rgb", tmp_path / "rgb.png", "--depth", tmp_path / "depth.npy", "--intrinsics",
            tmp_path / "K.json", "--support", f"{tmp_path / 'rgb.png'}:{tmp_path / 'mask.png'}", "--out", out]  # fmt: skip
    result = invoke(*base, "--max-opening", 0.02)
    assert result.exit_code == 3, result.output
    data = json.loads(out.read_text())
    assert data["found"] is False and "wider than --max-opening 0.020 m" in data["reason"]
    assert data["grasp_source"] == "mask-search" and "closing lines" in data["reason"]  # the search's counts
    assert data["gripper"] == {"max_opening_m": 0.02, "finger_depth_m": 0.03}
    (line,) = result.output.strip().splitlines()  # one line
    assert line.startswith("not found: no grasp of the target fits the gripper")
    result = invoke(*base, "--finger-depth", 0.01, "--grasp-rule", "axis")
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["grasp_rank"] >= 1 and data["camera_frame"]["opening_m"] <= 0.08
    assert data["camera_frame"]["grasp_depth_m"] == pytest.approx(0.01)
    assert data["camera_frame"]["approach_source"] == "table-normal"
    assert "ranked grasp" in result.output
    # the search (the default) takes an arm of the cross at once: its first grasp fits
    result = invoke(*base, "--finger-depth", 0.01)
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["grasp_source"] == "mask-search" and data["grasp_rank"] == 0
    assert data["camera_frame"]["opening_m"] <= 0.08
    result = invoke(*base, "--max-opening", -1)
    assert result.exit_code == 2 and "--max-opening must be > 0" in result.output
    result = invoke(*base, "--grasp-rule", "centre")
    assert result.exit_code == 2 and "--grasp-rule" in result.output


def test_cli_no_valid_depth_at_the_grasps_exit_3_with_a_reason(tilted, tmp_path):
    """The target is found, but the depth is invalid (a hole, as over a shiny label) where every
    ranked grasp is centred: no grasp in metres, so no success (issue 28 item 2)."""
    from tests.geometry.test_approach import K

    rgb, depth, cross, _ = tilted
    ys, xs = np.nonzero(cross)
    rows, cols = np.mgrid[: depth.shape[0], : depth.shape[1]]
    holed = depth.copy()
    holed[(rows - ys.mean()) ** 2 + (cols - xs.mean()) ** 2 <= 8**2] = np.nan  # the axis rule's centre
    write_png(tmp_path / "rgb.png", rgb)
    np.save(tmp_path / "depth.npy", holed)
    (tmp_path / "K.json").write_text(json.dumps({"K": K.tolist()}))
    write_png(tmp_path / "mask.png", cross.astype(np.uint8) * 255)
    out = tmp_path / "g.json"
    result = invoke("grasp", "--rgb", tmp_path / "rgb.png", "--depth", tmp_path / "depth.npy", "--intrinsics",
                    tmp_path / "K.json", "--support", f"{tmp_path / 'rgb.png'}:{tmp_path / 'mask.png'}",
                    "--grasp-rule", "axis", "--out", out)  # fmt: skip
    assert result.exit_code == 3, result.output
    data = json.loads(out.read_text())
    assert data["found"] is False and data["camera_frame"] is None and data["grasp_px"] is None
    assert data["reason"].startswith("no valid depth at the centre of any of the target's 12 ranked grasps")
    assert data["mask_rle"] is not None and data["similarity"] is not None  # the target was chosen
    assert [s["why"] for s in data["skipped"]] == ["no valid depth"] * 12
    (line,) = result.output.strip().splitlines()
    assert line.startswith("not found: no valid depth at the centre")
    # the same frame with its depth whole: a grasp in metres, exit 0
    np.save(tmp_path / "depth.npy", depth)
    result = invoke("grasp", "--rgb", tmp_path / "rgb.png", "--depth", tmp_path / "depth.npy", "--intrinsics",
                    tmp_path / "K.json", "--support", f"{tmp_path / 'rgb.png'}:{tmp_path / 'mask.png'}",
                    "--grasp-rule", "axis", "--out", out)  # fmt: skip
    assert result.exit_code == 0, result.output
    assert len(json.loads(out.read_text())["camera_frame"]["position_m"]) == 3


def test_pipeline_hubness_is_validated_and_kept():
    from sgcli.errors import ConfigError
    from sgcli.pipeline import Pipeline

    assert Pipeline().hubness == "none"
    assert Pipeline(hubness="csls").hubness == "csls"
    with pytest.raises(ConfigError, match="hubness"):
        Pipeline(hubness="mean")


def test_a_box_support_of_background_is_warned_in_one_line(tmp_path):
    # issue 28: a box around empty table gives a mask that is the box itself; support add says so
    # in one line naming the box (and still adds it: a box-shaped object may fill its box)
    import warnings

    import cv2

    from sgcli.errors import SgcliWarning
    from sgcli.support import add_support

    rng = np.random.default_rng(0)
    table = np.clip(rng.normal(120, 6, (120, 160, 3)), 0, 255).astype(np.uint8)  # textured, no object
    scene = table.copy()
    cv2.circle(scene, (80, 60), 18, (200, 40, 40), -1)  # a red object on the same table
    for name, picture, box in (("empty", table, (40, 30, 60, 50)), ("object", scene, (50, 30, 60, 60))):
        path = tmp_path / f"{name}.png"
        cv2.imwrite(str(path), picture[..., ::-1])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            add_support(tmp_path / "supports", name, path, box=box)
        said = [str(w.message) for w in caught if issubclass(w.category, SgcliWarning)]
        if name == "empty":
            assert len(said) == 1 and said[0].startswith("box 40,30,60,50:") and "--mask" in said[0], said
        else:
            assert said == [], said
