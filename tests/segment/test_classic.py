"""The classic segmentator: recall on synthetic scenes, the real frames, the plane, determinism."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import scipy.io

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.imageio import read_depth_mm, read_label, read_rgb
from sgcli.datasets.synth import SynthConfig, generate_synthetic
from sgcli.errors import ConfigError
from sgcli.segment.candidate_filter import FilterConfig, filter_candidates
from sgcli.segment.classic import ClassicConfig, ClassicSegmentator, fit_plane
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals, heatmap_shape

#: synthetic sets (seed, width, height), 4 scenes x 2 frames each; not the seeds tuned on
SYNTH_SETS = ((21, 640, 480), (22, 640, 480), (23, 320, 240))
MIN_AREA = FilterConfig().min_area




@pytest.fixture(scope="module")
def segmentator() -> ClassicSegmentator:
    return ClassicSegmentator()


@pytest.fixture(scope="module")
def synth_frames(tmp_path_factory) -> list[Frame]:
    frames = []
    for seed, width, height in SYNTH_SETS:
        root = tmp_path_factory.mktemp(f"synth{seed}") / "graspnet"
        generate_synthetic(
            root,
            SynthConfig(scenes=4, frames=2, classes=8, width=width, height=height, seed=seed),
        )
        dataset = GraspNetDataset(root)
        for scene in sorted((root / "scenes").iterdir()):
            for rgb in sorted((scene / "kinect" / "rgb").iterdir()):
                frames.append(dataset.load(f"{scene.name}/kinect/{rgb.stem}"))
    return frames


@pytest.fixture(scope="module")
def synth_results(synth_frames, segmentator) -> list[tuple[Frame, Proposals]]:
    return [(frame, segmentator.propose(frame)) for frame in synth_frames]


@pytest.fixture(scope="module")
def graspnet_frame(realdata) -> tuple[Frame, np.ndarray]:
    folder = realdata / "graspnet-kinect"
    rgb = read_rgb(folder / "color.png")
    depth = read_depth_mm(folder / "depth.png")
    intrinsics = scipy.io.loadmat(folder / "meta.mat")["intrinsic_matrix"].astype(np.float64)
    workspace = cv2.imread(str(folder / "workspace_mask.png"), cv2.IMREAD_GRAYSCALE) > 0
    frame = Frame("graspnet-kinect", rgb, depth, np.zeros(depth.shape, np.int32), {}, intrinsics)
    return frame, workspace


@pytest.fixture(scope="module")
def ocid_frame(realdata) -> Frame:
    folder = realdata / "ocid"
    rgb = read_rgb(folder / "example_rgb_2018-08-21-11-40-54.png")
    instances = read_label(folder / "example_mask_2018-08-21-11-40-54.png")
    return Frame("ocid", rgb, None, instances, {}, None)


def best_ious(
    frame: Frame, proposals: Proposals, keep: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per ground-truth instance: best mask IoU among the kept proposals, and its area (px)."""
    ids = [int(i) for i in np.unique(frame.instances) if i > 0]
    gt = rle_utils.encode(np.stack([frame.instances == i for i in ids]))
    kept = [proposals.rles[k] for k in keep]
    ious = rle_utils.iou_matrix(kept, gt).max(axis=0) if kept else np.zeros(len(ids))
    return ious, rle_utils.area(gt)


# ---- synthetic scenes -------------------------------------------------------------------------


def test_synthetic_recall_after_filter(synth_results):
    hits = total = hits_all = total_all = 0
    for frame, proposals in synth_results:
        ious, areas = best_ious(frame, proposals, filter_candidates(proposals).keep)
        # the filter drops masks under 0.3 % of the image, whatever the segmentator: objects
        # smaller than that cannot be recalled by any backend, so they are counted apart
        big = areas >= MIN_AREA * frame.width * frame.height
        hits += int(((ious >= 0.5) & big).sum())
        total += int(big.sum())
        hits_all += int((ious >= 0.5).sum())
        total_all += len(ious)
    recall = hits / total
    print(
        f"\nsynthetic recall at IoU>=0.5 after the filter: {recall:.3f} ({hits}/{total}) "
        f"of instances >= {MIN_AREA:.1%} of the image; "
        f"{hits_all / total_all:.3f} ({hits_all}/{total_all}) of all instances"
    )
    assert recall >= 0.9
    assert hits_all / total_all >= 0.85


def test_plane_is_the_largest_proposal_and_removed(synth_results):
    for frame, proposals in synth_results:
        areas = proposals.areas
        assert int(np.argmax(areas)) == 0
        assert (areas[1:] < areas[0]).all()
        result = filter_candidates(proposals)
        assert result.plane_index == 0
        assert 0 not in result.keep
        plane = rle_utils.decode_one(proposals.rles[0])
        # the plane is the table: almost none of its pixels lie on an object
        assert (frame.instances[plane] > 0).mean() < 0.02
        assert plane.mean() > 0.3


def test_proposal_shapes(synth_results):
    for frame, proposals in synth_results:
        masks = rle_utils.decode(proposals.rles)
        assert masks.shape == (len(proposals), frame.height, frame.width)
        assert proposals.heatmaps is not None
        assert proposals.heatmaps.shape == (
            len(proposals),
            *heatmap_shape(frame.height, frame.width),
        )
        assert proposals.heatmaps.dtype == np.uint8
        assert ((proposals.scores > 0) & (proposals.scores <= 1)).all()
        assert (proposals.stability == 1).all()
        x = proposals.points[:, 0].astype(int)
        y = proposals.points[:, 1].astype(int)
        assert masks[np.arange(len(proposals)), y, x].all()  # each point lies on its mask
        assert len(proposals) <= ClassicConfig().max_proposals


def test_without_intrinsics(synth_frames, segmentator):
    hits = total = 0
    for frame in synth_frames[::3]:
        no_k = Frame(frame.key, frame.rgb, frame.depth, frame.instances, {}, None)
        proposals = segmentator.propose(no_k)
        ious, areas = best_ious(no_k, proposals, filter_candidates(proposals).keep)
        big = areas >= MIN_AREA * frame.width * frame.height
        hits += int(((ious >= 0.5) & big).sum())
        total += int(big.sum())
    print(f"\nsynthetic recall without intrinsics: {hits / total:.3f} ({hits}/{total})")
    assert hits / total >= 0.85


def test_colour_fallback_without_depth(synth_frames, segmentator):
    frame = synth_frames[0]
    for depth in (None, np.full(frame.depth.shape, np.nan, np.float32)):
        rgb_only = Frame(frame.key, frame.rgb, depth, frame.instances, {}, frame.intrinsics)
        proposals = segmentator.propose(rgb_only)
        assert len(proposals) > 1
        assert int(np.argmax(proposals.areas)) == 0
        ious, _ = best_ious(rgb_only, proposals, filter_candidates(proposals).keep)
        assert (ious >= 0.5).mean() >= 0.5


def test_deterministic(synth_frames, ocid_frame):
    for frame in (synth_frames[0], synth_frames[-1], ocid_frame):
        a = ClassicSegmentator(ClassicConfig(seed=3)).propose(frame)
        b = ClassicSegmentator(ClassicConfig(seed=3)).propose(frame)
        assert [r["counts"] for r in a.rles] == [r["counts"] for r in b.rles]
        np.testing.assert_array_equal(a.scores, b.scores)
        np.testing.assert_array_equal(a.heatmaps, b.heatmaps)


# ---- real frames ------------------------------------------------------------------------------


def test_graspnet_real_frame(graspnet_frame, segmentator):
    frame, workspace = graspnet_frame
    proposals = segmentator.propose(frame)
    assert frame.rgb.shape == (720, 1280, 3)
    masks = rle_utils.decode(proposals.rles)
    assert masks.shape[1:] == (720, 1280)
    result = filter_candidates(proposals)
    assert result.plane_index == 0
    plane = masks[0]
    filled = rle_utils.decode_one(result.plane_rle)
    cover = (filled & workspace).sum() / workspace.sum()
    print(
        f"\nGraspNet frame: {len(proposals)} proposals, {len(result.keep)} after the filter; "
        f"plane covers {(plane & workspace).sum() / workspace.sum():.2f} of the workspace "
        f"({cover:.2f} hull-filled); plane inlier score {proposals.scores[0]:.2f}"
    )
    # the green mat is the table: most of the workspace (a robot base fills the rest)
    assert cover >= 0.7
    assert (plane & workspace).sum() >= 0.4 * workspace.sum()
    assert len(result.keep) >= 5
    # the kept proposals are objects on the mat, not pieces of it
    kept = masks[result.keep]
    assert ((kept & plane[None]).sum(axis=(1, 2)) <= 0.1 * kept.sum(axis=(1, 2))).all()


def test_ocid_frame_without_depth(ocid_frame, segmentator):
    proposals = segmentator.propose(ocid_frame)
    assert proposals.heatmaps.shape == (len(proposals), *heatmap_shape(480, 640))
    result = filter_candidates(proposals)
    assert result.plane_index == 0
    ious, _ = best_ious(ocid_frame, proposals, result.keep)
    recall = float((ious >= 0.5).mean())
    print(
        f"\nOCID frame (no depth): {len(proposals)} proposals, {len(result.keep)} kept; "
        f"recall at IoU>=0.5 {recall:.3f} ({int((ious >= 0.5).sum())}/{len(ious)}), "
        f"best IoUs {np.round(ious, 2).tolist()}"
    )
    assert recall >= 0.3  # measured 0.85 (11 of 13; 0.54 before issue 13): a colour-only fallback, not SAM


# ---- pieces -----------------------------------------------------------------------------------


def test_fit_plane_recovers_a_plane_among_outliers():
    rng = np.random.default_rng(0)
    normal = np.array([0.1, -0.5, -0.86])
    normal /= np.linalg.norm(normal)
    offset = 0.6
    uv = rng.uniform(-0.3, 0.3, size=(3000, 2))
    # points on n . X + d = 0, with noise, plus objects and a farther floor
    base = np.cross(normal, [1.0, 0.0, 0.0])
    base /= np.linalg.norm(base)
    other = np.cross(normal, base)
    on = -offset * normal + uv[:, :1] * base + uv[:, 1:] * other
    on += rng.normal(0, 0.001, on.shape)
    off = -offset * normal + rng.uniform(-0.3, 0.3, (1000, 1)) * base + 0.05 * normal
    floor = -(offset + 0.7) * normal + rng.uniform(-0.5, 0.5, (800, 1)) * base
    points = rng.permutation(np.concatenate([on, off, floor]))
    n, d, fraction = fit_plane(points, np.random.default_rng(1), 200, 0.005)
    assert d > 0
    assert abs(abs(float(n @ normal)) - 1.0) < 1e-3
    assert abs(d - offset) < 0.002
    assert 0.5 < fraction < 0.7


def test_config_is_json_and_validated():
    config = ClassicSegmentator().config()
    assert json.loads(json.dumps(config)) == config
    assert config["seed"] == 0
    assert ClassicSegmentator(ClassicConfig(seed=5)).config() != config
    with pytest.raises(ConfigError):
        ClassicConfig(min_height_m=0.0)
    with pytest.raises(ConfigError):
        ClassicConfig(max_proposals=0)


def test_colour_cut_realigns_a_small_region_with_its_colour():
    """A flat object found from depth registered a few pixels off its colour (a Kinect's offset): the
    region holds table on one side and misses the object's edge on the other; the GrabCut seeded by it
    follows the object's colour; a region whose cut would be far off stays as it is."""
    from sgcli.segment.classic.rgbd import colour_cut

    rng = np.random.default_rng(0)
    rgb = np.clip(rng.normal((20, 120, 120), 6, (120, 160, 3)), 0, 255).astype(np.uint8)  # teal cloth
    obj = np.zeros((120, 160), np.uint8)
    cv2.ellipse(obj, (80, 60), (12, 30), 20, 0, 360, 1, -1)
    obj = obj.astype(bool)
    rgb[obj] = np.clip(rng.normal((30, 90, 210), 6, (obj.sum(), 3)), 0, 255).astype(np.uint8)  # blue
    shifted = np.roll(obj, 4, axis=1)  # the depth's region, 4 px to the right

    def iou(a, b):
        return (a & b).sum() / (a | b).sum()

    cut = colour_cut(rgb, shifted, 5)
    assert iou(shifted, obj) < 0.8
    assert iou(cut, obj) > 0.9
    np.testing.assert_array_equal(cut, colour_cut(rgb, shifted, 5))
    plain = np.full_like(rgb, 128)  # no colour to follow: GrabCut's cut is arbitrary, the region stays
    kept = colour_cut(plain, shifted, 5)
    assert iou(kept, shifted) > 0.5


def test_a_split_at_a_depth_edge_keeps_no_union():
    """Two touching boxes, 30 and 60 mm high: the height split cuts them at the step; with
    ``cut_at_edges`` the region before the split is no alternative (the cut is right), without it it is.
    Two parts of one surface meet "smooth", the step is an "edge"."""
    from sgcli.segment.classic.regions import colour_gradient, to_lab
    from sgcli.segment.classic.split import boundary_kind, split_region

    h, w = 120, 160
    height = np.zeros((h, w), np.float32)
    low, high = np.zeros((h, w), bool), np.zeros((h, w), bool)
    low[30:90, 30:80] = True
    high[40:80, 80:120] = True
    height[low], height[high] = 0.03, 0.06
    region = low | high
    rgb = np.full((h, w, 3), 120, np.uint8)
    lab = to_lab(rgb, 0.5)
    grad = colour_gradient(lab)
    hull = np.ones((h, w), bool)
    jump = np.zeros((h, w), bool)
    c = ClassicConfig()
    parts, alts = split_region(c, region, lab, grad, height, hull, 50, 3, jump)
    assert len(parts) == 2 and alts == []
    parts_off, alts_off = split_region(ClassicConfig(cut_at_edges=False), region, lab, grad, height, hull, 50, 3, jump)
    assert len(alts_off) == 1 and (alts_off[0] == region).all()
    k5 = np.ones((5, 5), np.uint8)
    grown = [cv2.dilate(m.astype(np.uint8), k5).astype(bool) for m in (low, high)]
    assert boundary_kind(c, low, high, grown[0], grown[1], height, jump) == "edge"
    flat = np.where(region, 0.03, 0).astype(np.float32)
    assert boundary_kind(c, low, high, grown[0], grown[1], flat, jump) == "smooth"
    jump[:, 78:82] = True  # an occlusion boundary between parts of the same height
    assert boundary_kind(c, low, high, grown[0], grown[1], flat, jump) == "edge"


def test_face_unions_join_two_faces_of_a_box_not_two_objects():
    """Two faces of one box (a rectangle cut in two) are joined; two objects side by side that make an
    L, a pair of regions apart and two overlapping ones are not."""
    from sgcli.segment.classic.colour import face_unions

    def rect(y0, y1, x0, x1):
        m = np.zeros((100, 120), bool)
        m[y0:y1, x0:x1] = True
        return m

    top, front = rect(10, 30, 10, 60), rect(30, 60, 10, 60)  # one box: a top and a front face
    side = rect(60, 90, 10, 30)  # below the front's left part only: an L with it
    far = rect(10, 40, 90, 110)
    overlapping = rect(20, 50, 30, 70)
    regions = [(0.6, top, True), (0.4, front, True), (0.5, side, True), (0.3, far, True), (0.2, overlapping, True)]
    unions = face_unions(ClassicConfig(), regions)
    assert len(unions) == 1
    score, mask, on_table = unions[0]
    assert (mask == (top | front)).all() and on_table
    assert score == pytest.approx(0.5)
    assert face_unions(ClassicConfig(group_solidity=1.01), regions) == []
