"""The candidate cache: resume after a kill, writer lock, shards, configuration checks."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.errors import SgcliError
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.coco_json import CocoJsonSegmentator
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.store.candidates import CandidateStore
from sgcli.store.inspect import list_caches, verify_candidates
from sgcli.store.lock import WriterLock
from sgcli.store.ragged import shard_path, table_files
from sgcli.structures import rle as rle_utils


def write_predictions(dataset: GraspNetDataset, path: Path) -> Path:
    """COCO results with every ground-truth instance, the table and a sliver per frame."""
    results = []
    for ref in dataset.frame_refs():
        frame = dataset.load(ref.key)
        table = frame.instances == 0
        masks = [table] + [frame.instances == i for i in sorted(frame.instance_classes)]
        sliver = np.zeros_like(table)
        sliver[:2, :2] = True  # below the 0.3 % area rule
        masks.append(sliver)
        for score, mask in zip(np.linspace(0.9, 0.5, len(masks)), masks):
            results.append(
                {"image_id": ref.key, "segmentation": rle_utils.to_json(rle_utils.encode(mask)[0]), "score": float(score)}
            )
    path.write_text(json.dumps(results))
    return path


@pytest.fixture(scope="module")
def setup(synth_root, tmp_path_factory):
    dataset = GraspNetDataset(synth_root)
    predictions = write_predictions(dataset, tmp_path_factory.mktemp("pred") / "pred.json")
    return dataset, predictions


def datasets_of(path: Path) -> dict[str, np.ndarray]:
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[:]) if isinstance(obj, h5py.Dataset) else None)
    return out


def assert_same_datasets(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        if a[name].dtype == object:
            assert [bytes(x) if not isinstance(x, str | bytes) else x for x in a[name]] == [
                bytes(x) if not isinstance(x, str | bytes) else x for x in b[name]
            ], name
        else:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_filter_and_contents(setup, tmp_path):
    dataset, predictions = setup
    refs = dataset.frame_refs()
    summary = run_propose(ProposeRequest(dataset, CocoJsonSegmentator(predictions, dataset), FilterConfig(), tmp_path))
    assert summary.frames == summary.frames_new == len(refs)
    with CandidateStore(summary.path) as store:
        assert store.complete and store.keys == [r.key for r in refs]
        for ref in refs:
            frame = dataset.load(ref.key)
            masks = rle_utils.decode(store.rles(ref.key))
            # The table (largest) and the sliver (too small) are gone; the objects stay.
            expected = [frame.instances == i for i in sorted(frame.instance_classes)]
            expected = [m for m in expected if m.sum() >= 0.003 * m.size]
            assert len(masks) == len(expected)
            for got, want in zip(masks, expected):
                assert np.array_equal(got, want)
            assert store.plane_rle(ref.key) is not None
            heatmaps = store.read("heatmaps", ref.key)
            assert heatmaps.shape == (len(expected), 192, 256)  # long side 256
        assert verify_candidates(summary.path) == []
    assert [e.complete for e in list_caches(tmp_path)] == [True]


def propose_cmd(root: Path, predictions: Path, cache: Path, kill_at_write: int | None = None):
    """Run `sgcli propose` in a subprocess, flushing every 4 frames, SIGKILLed at the N-th HDF5 write.

    Without ``kill_at_write`` it prints the number of writes it made on stderr.
    """
    code = [
        "import atexit, sys, os, signal, h5py",
        "from sgcli.store import ragged",
        "ragged.RaggedWriter.__init__.__defaults__ = (False, 4, 30.0)  # several chunks",
        "count = [0]",
        "orig = h5py.Dataset.__setitem__",
        "def setitem(self, *a, **k):",
        "    count[0] += 1",
        f"    if count[0] == {kill_at_write or -1}: os.kill(os.getpid(), signal.SIGKILL)",
        "    return orig(self, *a, **k)",
        "h5py.Dataset.__setitem__ = setitem",
        "atexit.register(lambda: print('writes', count[0], file=sys.stderr))",
        "from sgcli.cli import main",
        "sys.argv = ['sgcli'] + sys.argv[1:]",
        "main()",
    ]
    args = ["--quiet", "propose", "graspnet", "--root", root, "--segmentator", "coco-json"]
    args += ["--predictions", predictions, "--cache", cache]
    return subprocess.run(
        [sys.executable, "-c", "\n".join(code), *map(str, args)], capture_output=True, text=True, timeout=300
    )


@pytest.mark.parametrize(
    "kill_fraction,redone",
    [(0.02, "all"), (0.15, "some"), (0.35, "some"), (0.97, "none")],  # 0.97: while joining the chunks
)
def test_killed_run_resumes_to_the_same_file(setup, synth_root, tmp_path, kill_fraction, redone):
    dataset, predictions = setup
    reference = run_propose(
        ProposeRequest(dataset, CocoJsonSegmentator(predictions, dataset), FilterConfig(), tmp_path / "ref")
    )
    dry = propose_cmd(synth_root, predictions, tmp_path / "dry")
    assert dry.returncode == 0, dry.stderr
    writes = int(dry.stderr.split("writes")[-1])
    killed = propose_cmd(synth_root, predictions, tmp_path / "run", kill_at_write=max(1, int(writes * kill_fraction)))
    assert killed.returncode == -9, killed.stderr  # it really died mid-run
    target = tmp_path / "run" / reference.path.relative_to(tmp_path / "ref")
    assert not target.exists()  # nothing under the final name
    resumed = propose_cmd(synth_root, predictions, tmp_path / "run")
    assert resumed.returncode == 0, resumed.stderr
    said = resumed.stdout.replace("\n", " ")  # "N frames (k new)", "(k new, m cached)" or "all cached"
    found = re.search(r"\((\d+) new[,)]", said)
    n_new = int(found.group(1)) if found else 0 if "all cached" in said else None
    n_all = len(dataset.frame_refs())
    assert {"all": n_new == n_all, "some": 0 < n_new < n_all, "none": n_new == 0}[redone], n_new
    assert_same_datasets(datasets_of(target), datasets_of(reference.path))
    assert sorted(p.name for p in target.parent.iterdir()) == [target.name]  # no partial, lock or tmp left


def test_second_writer_is_refused(setup, tmp_path):
    dataset, predictions = setup
    segmentator = CocoJsonSegmentator(predictions, dataset)
    path = tmp_path / "graspnet-kinect" / "candidates-coco-json.h5"
    with WriterLock(path):
        with pytest.raises(SgcliError, match="being written by pid"):
            run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path))
    run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path))  # free again


def test_shards_read_as_one_table(setup, tmp_path):
    dataset, predictions = setup
    segmentator = CocoJsonSegmentator(predictions, dataset)
    whole = run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path / "whole"))
    for k in range(3):
        run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path / "sharded", shard=(k, 3)))
    path = tmp_path / "sharded" / whole.path.relative_to(tmp_path / "whole")
    assert not path.exists()
    assert table_files(path) == [shard_path(path, k, 3) for k in range(3)]
    with CandidateStore(whole.path) as a, CandidateStore(path) as b:
        assert a.keys == b.keys and a.n_candidates == b.n_candidates and b.complete
        for name in ("masks/area", "masks/score", "masks/bbox", "heatmaps"):
            np.testing.assert_array_equal(a.read(name), b.read(name))
        for key in a.keys:
            assert a.rles(key) == b.rles(key)
            np.testing.assert_array_equal(a.read("heatmaps", key), b.read("heatmaps", key))
    shard_path(path, 1, 3).unlink()
    with pytest.raises(SgcliError, match="missing"):
        CandidateStore(path)


def test_other_configuration_is_refused_unless_force(setup, tmp_path):
    dataset, predictions = setup
    segmentator = CocoJsonSegmentator(predictions, dataset)
    refs = dataset.frame_refs()
    first = run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path))
    with pytest.raises(SgcliError, match=r"another configuration \(filter.min_area was 0.003, now 0.01\)"):
        run_propose(ProposeRequest(dataset, segmentator, FilterConfig(min_area=0.01), tmp_path))
    again = run_propose(ProposeRequest(dataset, segmentator, FilterConfig(min_area=0.01), tmp_path, force=True))
    assert again.frames_new == len(refs) and again.path == first.path
    # Rerunning a finished run segments nothing and leaves the file as it was.
    before = datasets_of(again.path)
    rerun = run_propose(ProposeRequest(dataset, segmentator, FilterConfig(min_area=0.01), tmp_path))
    assert rerun.frames_new == 0
    assert_same_datasets(datasets_of(rerun.path), before)
    os.utime(again.path)


def test_verify_finds_corruption(setup, tmp_path):
    dataset, predictions = setup
    summary = run_propose(
        ProposeRequest(dataset, CocoJsonSegmentator(predictions, dataset), FilterConfig(), tmp_path, limit=3)
    )
    with h5py.File(summary.path, "a") as f:
        f["masks/area"][0] += 1
    problems = verify_candidates(summary.path)
    assert problems and "areas differ" in problems[0]


def test_more_than_255_masks_in_a_frame(setup, tmp_path):
    # pycocotools' area overflows on 256+ RLEs under numpy 2: propose and verify must not.
    dataset, _ = setup
    refs = dataset.frame_refs()[:2]
    results = []
    for ref in refs:
        frame = dataset.load(ref.key)
        for i in range(320):
            mask = np.zeros(frame.instances.shape, bool)
            y, x = (7 * i) % (mask.shape[0] - 12), (13 * i) % (mask.shape[1] - 12)
            mask[y : y + 4 + i % 8, x : x + 4 + i % 5] = True
            results.append({"image_id": ref.key, "segmentation": rle_utils.to_json(rle_utils.encode(mask)[0]), "score": 0.5})
    predictions = tmp_path / "many.json"
    predictions.write_text(json.dumps(results))
    summary = run_propose(
        ProposeRequest(dataset, CocoJsonSegmentator(predictions, dataset), FilterConfig(enabled=False), tmp_path, limit=2)
    )
    assert summary.candidates == 640
    with CandidateStore(summary.path) as store:
        assert store.rows_of(refs[0].key).stop - store.rows_of(refs[0].key).start == 320
    assert verify_candidates(summary.path) == []
