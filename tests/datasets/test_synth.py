"""The synthetic GraspNet-layout generator: layout, determinism, splits, variation and errors."""

from __future__ import annotations

import json
from itertools import combinations
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io

from sgcli.datasets.splits import load_split_file
from sgcli.datasets.synth import (
    NOVEL_FAMILIES,
    TRAIN_FAMILIES,
    SynthConfig,
    generate_synthetic,
    intrinsics,
    parse_size,
)
from sgcli.errors import ConfigError
from sgcli.structures import rectangles

SMALL = SynthConfig(scenes=4, frames=3, classes=8, width=160, height=120, seed=0)


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, object, list]:
    root = tmp_path_factory.mktemp("synth") / "graspnet"
    calls: list[tuple[int, int]] = []
    summary = generate_synthetic(root, SMALL, lambda done, total: calls.append((done, total)))
    return root, summary, calls


def cam_dir(root: Path, scene: int) -> Path:
    return root / "scenes" / f"scene_{scene:04d}" / "kinect"


def read_frame(root: Path, scene: int, frame: int) -> dict[str, np.ndarray]:
    cam, name = cam_dir(root, scene), f"{frame:04d}"
    bgr = cv2.imread(str(cam / "rgb" / f"{name}.png"), cv2.IMREAD_UNCHANGED)
    return {
        "rgb": None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB),
        "depth": cv2.imread(str(cam / "depth" / f"{name}.png"), cv2.IMREAD_UNCHANGED),
        "label": cv2.imread(str(cam / "label" / f"{name}.png"), cv2.IMREAD_UNCHANGED),
        "meta": scipy.io.loadmat(str(cam / "meta" / f"{name}.mat")),
        "rect": np.load(cam / "rect" / f"{name}.npy"),
    }


def scene_objects(root: Path, scene: int) -> list[int]:
    text = (root / "scenes" / f"scene_{scene:04d}" / "object_id_list.txt").read_text()
    return [int(v) for v in text.split()]


def test_layout_dtypes_and_shapes(small):
    root, summary, _ = small
    W, H, F = SMALL.width, SMALL.height, SMALL.frames
    K = intrinsics(W, H)
    assert K[0, 0] == pytest.approx(631.55 * W / 1280) and K[1, 2] == pytest.approx(
        366.50 * H / 720
    )
    assert (root / "splits.json").is_file() and (root / "SYNTH.json").is_file()
    assert not root.with_name(root.name + ".partial").exists()
    total_grasps = 0
    for scene in range(SMALL.scenes):
        cam = cam_dir(root, scene)
        camk = np.load(cam / "camK.npy")
        assert camk.dtype == np.float64 and camk.shape == (3, 3) and np.allclose(camk, K)
        poses = np.load(cam / "camera_poses.npy")
        assert (
            poses.dtype == np.float64
            and poses.shape == (F, 4, 4)
            and np.allclose(poses[0], np.eye(4))
        )
        table = np.load(cam / "cam0_wrt_table.npy")
        assert table.dtype == np.float64 and table.shape == (4, 4)
        assert np.allclose(table[:3, :3] @ table[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.allclose(table[3], [0, 0, 0, 1])
        objects = scene_objects(root, scene)
        assert objects == sorted(set(objects)) and 4 <= len(objects) <= SMALL.object_cap
        for frame in range(F):
            f = read_frame(root, scene, frame)
            assert f["rgb"].dtype == np.uint8 and f["rgb"].shape == (H, W, 3)
            depth = f["depth"]
            assert depth.dtype == np.uint16 and depth.shape == (H, W)
            invalid = depth == 0
            assert 0.0 < invalid.mean() < 0.3  # a few Kinect-like holes
            assert 250 < np.median(depth[~invalid]) < 1500  # millimetres
            label = f["label"]
            assert label.dtype == np.uint8 and label.shape == (H, W)
            meta = f["meta"]
            cls = meta["cls_indexes"]
            assert cls.shape == (1, len(objects))
            assert set(np.unique(label)) - {0} == set(cls.ravel().tolist())
            assert sorted(int(c) - 1 for c in cls.ravel()) == objects  # all objects visible
            assert meta["poses"].dtype == np.float64 and meta["poses"].shape == (3, 4, len(objects))
            for n in range(len(objects)):
                rot = meta["poses"][:, :3, n]
                assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-9)
            assert np.allclose(meta["intrinsic_matrix"], K)
            assert meta["factor_depth"].shape == (1, 1) and meta["factor_depth"][0, 0] == 1000.0
            rect = f["rect"]
            assert rect.dtype == np.float32 and rect.ndim == 2 and rect.shape[1] == 7
            rects, scores, ids = rectangles.from_graspnet(rect)
            assert set(ids.tolist()) == set(objects)  # every visible object has grasps
            counts = np.bincount(ids, minlength=max(objects) + 1)[objects]
            # A tall, wide box seen obliquely keeps few grasps: its jaws must clear the
            # silhouette (walls and top included) within max_opening (test_jaws_clear_...).
            assert np.median(counts) >= 10 and counts.max() <= 300
            cx, cy = np.rint(rects[:, 0]).astype(int), np.rint(rects[:, 1]).astype(int)
            assert np.all((cx >= 0) & (cx < W) & (cy >= 0) & (cy < H))
            assert np.array_equal(label[cy, cx], ids + 1)  # grasp centres lie on their object
            assert np.all((scores >= 0.1) & (scores < 1.1))
            assert np.all(rects[:, 3] > 0) and np.all(rects[:, 4] > 0)
            assert np.all((rects[:, 2] >= -np.pi / 2) & (rects[:, 2] < np.pi / 2))
            total_grasps += len(rect)
    assert summary.grasps == total_grasps
    assert summary.instances == sum(len(scene_objects(root, s)) for s in range(SMALL.scenes))
    on_disk = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    assert summary.bytes_written == on_disk
    marker = json.loads((root / "SYNTH.json").read_text())
    assert marker["config"]["seed"] == SMALL.seed and marker["summary"]["grasps"] == total_grasps


def test_progress_after_each_frame(small):
    _, _, calls = small
    total = SMALL.scenes * SMALL.frames
    assert calls == [(i, total) for i in range(1, total + 1)]


def test_reader_serves_it(small):
    from sgcli.datasets.graspnet import GraspNetDataset

    root, _, _ = small
    dataset = GraspNetDataset(root)
    refs = dataset.frame_refs()
    assert len(refs) == SMALL.scenes * SMALL.frames
    frame = dataset.load(refs[-1].key)
    assert frame.rgb.shape == (SMALL.height, SMALL.width, 3)
    assert np.isnan(frame.depth).any() and np.nanmax(frame.depth) < 3.0
    assert len(frame.grasps) > 0 and set(frame.instance_classes.values()) <= set(
        range(SMALL.classes)
    )


def arrays(root: Path) -> dict[str, np.ndarray]:
    out = {}
    for path in sorted((root / "scenes").rglob("*")):
        if path.suffix == ".png":
            out[str(path.relative_to(root))] = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        elif path.suffix == ".npy":
            out[str(path.relative_to(root))] = np.load(path)
    return out


def test_same_seed_same_arrays_other_seed_other(tmp_path):
    config = SynthConfig(scenes=2, frames=2, classes=6, width=96, height=72, seed=5)
    a = arrays(Path(generate_synthetic(tmp_path / "a", config).root))
    b = arrays(Path(generate_synthetic(tmp_path / "b", config).root))
    assert a.keys() == b.keys() and len(a) == 2 * (2 * 4 + 3)
    for key in a:
        assert np.array_equal(a[key], b[key]), key
    other = SynthConfig(scenes=2, frames=2, classes=6, width=96, height=72, seed=6)
    c = arrays(Path(generate_synthetic(tmp_path / "c", other).root))
    for kind in ("rgb", "depth", "label", "rect"):
        keys = [k for k in a if f"/{kind}/" in k]
        assert keys and all(not np.array_equal(a[k], c[k]) for k in keys), kind


def test_splits(small):
    root, summary, _ = small
    splits = load_split_file(root / "splits.json")
    assert set(splits) == {"train", "seen", "similar", "novel", "10i"}
    marker = json.loads((root / "SYNTH.json").read_text())
    group = {c["id"]: c["group"] for c in marker["classes"]}
    train = sorted(c for c, g in group.items() if g == "train")
    n_group = SMALL.classes // 4
    assert train == list(range(SMALL.classes - 2 * n_group))
    assert splits["train"].classes == splits["seen"].classes == tuple(train)
    assert splits["similar"].classes == tuple(c for c, g in group.items() if g == "similar")
    assert splits["novel"].classes == tuple(c for c, g in group.items() if g == "novel")
    assert len(splits["similar"].classes) == len(splits["novel"].classes) == n_group
    folds = splits["10i"].folds
    assert len(folds) == 4 and all(folds) and sorted(c for f in folds for c in f) == train
    assert [list(f) for f in folds] == [list(f) for f in np.array_split(np.array(train), 4)]
    n_train_scenes = (SMALL.scenes + 1) // 2
    assert splits["train"].scenes == tuple(range(n_train_scenes))
    for name in ("seen", "similar", "novel"):
        assert splits[name].scenes == tuple(range(n_train_scenes, SMALL.scenes))
    assert splits["10i"].scenes == tuple(range(SMALL.scenes))
    assert summary.splits == {n: list(s.scenes) for n, s in splits.items()}
    contents = {s: set(scene_objects(root, s)) for s in range(SMALL.scenes)}
    for s in splits["train"].scenes:
        assert contents[s] <= set(train)  # train scenes hold train classes only
    for name, split in splits.items():
        wanted = split.classes if split.folds is None else [c for f in split.folds for c in f]
        for cls in wanted:
            where = [s for s in split.scenes if cls in contents[s]]
            assert len(where) >= 2, (name, cls, where)


def test_similar_and_novel_shapes(small):
    root, _, _ = small
    classes = {c["id"]: c for c in json.loads((root / "SYNTH.json").read_text())["classes"]}
    train_families = {c["family"] for c in classes.values() if c["group"] == "train"}
    assert train_families <= set(TRAIN_FAMILIES)
    for c in classes.values():
        if c["group"] == "similar":
            src = classes[c["source"]]
            assert src["group"] == "train"
            assert (c["family"], c["dims_m"]) == (src["family"], src["dims_m"])
            assert c["colour"] != src["colour"] and c["pattern"] != src["pattern"]
        elif c["group"] == "novel":
            assert c["family"] in NOVEL_FAMILIES and c["family"] not in train_families


def centroids(label: np.ndarray) -> dict[int, np.ndarray]:
    return {int(v): np.argwhere(label == v).mean(axis=0) for v in np.unique(label) if v}


def test_frames_rearrange_the_same_objects(small):
    root, _, _ = small
    for scene in range(SMALL.scenes):
        frames = [read_frame(root, scene, f) for f in range(SMALL.frames)]
        sets = [set(f["meta"]["cls_indexes"].ravel().tolist()) for f in frames]
        assert all(s == sets[0] for s in sets)
        first = centroids(frames[0]["label"])
        for other in frames[1:]:
            moved = [np.linalg.norm(first[k] - c) for k, c in centroids(other["label"]).items()]
            assert np.mean(moved) > 5.0  # pixels
            for n in range(
                len(sets[0])
            ):  # every object has a new pose (cls_indexes keep their order)
                assert not np.allclose(
                    frames[0]["meta"]["poses"][..., n], other["meta"]["poses"][..., n]
                )


def _own_run(mask: np.ndarray, centre: np.ndarray, u: np.ndarray, reach: float) -> float:
    """Pixels from ``centre`` along ``u`` to the first sample off ``mask`` (0.25 px steps)."""
    H, W = mask.shape
    for t in np.arange(0.0, reach, 0.25):
        x, y = np.rint(centre + t * u).astype(int)
        if not (0 <= x < W and 0 <= y < H and mask[y, x]):
            return float(t)
    return float(reach)


def test_jaws_clear_their_object(small):
    """Jaw ends lie beside the object's silhouette, not on its pixels (issue 11, item 6).

    Before the jaw clearance, about 60 % of the grasps had a jaw end on their own
    object: the opening was the footprint's extent, while a tilted camera sees tall
    objects' walls and tops reach beyond it.
    """
    root = small[0]
    grasps = on_own = on_other = spanning = 0
    for scene in range(SMALL.scenes):
        for f in range(SMALL.frames):
            fr = read_frame(root, scene, f)
            label = fr["label"]
            H, W = label.shape
            rects, _, oids = rectangles.from_graspnet(fr["rect"])
            for (x, y, theta, w, _h), oid in zip(rects.astype(np.float64), oids):
                own = label == oid + 1
                u = np.array([np.cos(theta), -np.sin(theta)])
                centre = np.array([x, y])
                grasps += 1
                hit_own = hit_other = False
                for side in (1.0, -1.0):
                    jx, jy = np.rint(centre + side * w / 2 * u).astype(int)
                    if 0 <= jx < W and 0 <= jy < H:
                        hit_own |= bool(own[jy, jx])
                        hit_other |= label[jy, jx] not in (0, oid + 1)
                on_own += hit_own
                on_other += hit_other
                # the opening exceeds the silhouette's extent along the closing direction
                runs = [_own_run(own, centre, side * u, w) for side in (1.0, -1.0)]
                spanning += w / 2 > max(runs)
    assert grasps > 500
    assert on_own <= 0.02 * grasps, (on_own, grasps)
    assert on_other <= 0.02 * grasps, (on_other, grasps)
    assert spanning >= 0.97 * grasps, (spanning, grasps)


def test_jaw_clearance_only_widens_grasps(tmp_path):
    """More clearance: the same images and labels, grasps wider with the same centre, angle, score."""
    base = {"scenes": 2, "frames": 1, "classes": 6, "width": 160, "height": 120, "seed": 5}
    a = arrays(
        Path(generate_synthetic(tmp_path / "a", SynthConfig(**base, jaw_clearance_m=0.0)).root)
    )
    b = arrays(
        Path(generate_synthetic(tmp_path / "b", SynthConfig(**base, jaw_clearance_m=0.01)).root)
    )
    assert a.keys() == b.keys()
    compared = wider = 0
    for key in a:
        if "/rect/" not in key:
            assert np.array_equal(a[key], b[key]), key
            continue
        ra, sa, ia = rectangles.from_graspnet(a[key])
        rb, sb, ib = rectangles.from_graspnet(b[key])
        index = {
            (*np.round(r[:2], 3), round(float(s), 5), int(i)): r for r, s, i in zip(ra, sa, ia)
        }
        assert 0 < len(rb) <= len(ra)  # wider grasps may exceed max_opening: dropped
        for r, s, i in zip(rb, sb, ib):
            old = index[(*np.round(r[:2], 3), round(float(s), 5), int(i))]
            assert abs(r[2] - old[2]) < 1e-4 or abs(abs(r[2] - old[2]) - np.pi) < 1e-4
            assert r[3] >= old[3] - 1e-4 and np.isclose(r[4] / r[3], SMALL.jaw_ratio)
            wider += r[3] > old[3] + 0.5  # px; where the footprint + grasp_margin ruled, equal
            compared += 1
    assert compared > 50 and wider > 0.8 * compared


def test_instances_vary_less_than_classes(small):
    """Mean colour of each (class, scene) instance: tinted per scene, classes further apart."""
    root, _, _ = small
    colour: dict[int, dict[int, np.ndarray]] = {}
    for scene in range(SMALL.scenes):
        sums: dict[int, list[np.ndarray]] = {}
        for frame in range(SMALL.frames):
            f = read_frame(root, scene, frame)
            for v in np.unique(f["label"]):
                if v:
                    sums.setdefault(int(v) - 1, []).append(f["rgb"][f["label"] == v].astype(float))
        for cls, parts in sums.items():
            colour.setdefault(cls, {})[scene] = np.concatenate(parts).mean(axis=0)
    within = [
        np.linalg.norm(a - b)
        for per_scene in colour.values()
        for a, b in combinations(per_scene.values(), 2)
    ]
    assert within and min(within) > 0.0  # instances of a class differ between scenes
    means = {c: np.mean(list(v.values()), axis=0) for c, v in colour.items()}
    between = [np.linalg.norm(means[a] - means[b]) for a, b in combinations(sorted(means), 2)]
    assert np.mean(between) > 2.0 * np.mean(within), (np.mean(between), np.mean(within))


def test_parse_size():
    assert parse_size("320x240") == (320, 240)
    assert parse_size(" 640X480 ") == (640, 480)
    for bad in ("12x", "x240", "320*240", "320x240x3", "", "-320x240", "12x12", "320x63"):
        with pytest.raises(ConfigError, match="--size must be WxH"):
            parse_size(bad)


@pytest.mark.parametrize(
    "changes,match",
    [
        ({"classes": 3}, "--classes"),
        ({"scenes": 1}, "--scenes"),
        ({"frames": 0}, "--frames"),
        ({"width": 32}, "--size"),
        ({"classes": 40, "scenes": 4}, "--scenes >= "),
        ({"jaw_clearance_m": -0.001}, "jaw_clearance_m"),
        ({"jaw_clearance_m": 0.03}, "jaw_clearance_m"),
    ],
)
def test_bad_config(tmp_path, changes, match):
    base = {"scenes": 2, "frames": 1, "classes": 6, "width": 96, "height": 72}
    with pytest.raises(ConfigError, match=match):
        generate_synthetic(tmp_path / "out", SynthConfig(**{**base, **changes}))
    assert not (tmp_path / "out").exists() and not (tmp_path / "out.partial").exists()


def test_foreign_root_refused_own_output_replaced(tmp_path):
    root = tmp_path / "data"
    root.mkdir()
    (root / "notes.txt").write_text("mine")
    config = SynthConfig(scenes=2, frames=1, classes=6, width=96, height=72)
    with pytest.raises(ConfigError, match="exists and is not empty"):
        generate_synthetic(root, config)
    assert (root / "notes.txt").read_text() == "mine" and len(list(root.iterdir())) == 1
    assert not (tmp_path / "data.partial").exists()

    fresh = tmp_path / "fresh"
    (tmp_path / "fresh.partial").mkdir()  # a stale partial from an interrupted run
    (tmp_path / "fresh.partial" / "junk").write_text("x")
    generate_synthetic(fresh, config)
    assert not (tmp_path / "fresh.partial").exists() and not (fresh / "junk").exists()
    first = cv2.imread(str(cam_dir(fresh, 0) / "rgb" / "0000.png"))
    generate_synthetic(
        fresh, SynthConfig(scenes=3, frames=1, classes=6, width=96, height=72, seed=1)
    )
    assert (fresh / "scenes" / "scene_0002").is_dir()
    assert not np.array_equal(first, cv2.imread(str(cam_dir(fresh, 0) / "rgb" / "0000.png")))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data", "fresh"]
    assert json.loads((fresh / "SYNTH.json").read_text())["config"]["scenes"] == 3
