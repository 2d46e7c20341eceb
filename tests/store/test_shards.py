"""Shard sets: each member's state, the refusal that names the unfinished ones, `cache ls`,
and sharded runs of overlapping splits that segment a frame once."""

from __future__ import annotations

import json
import shutil

import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.errors import SgcliError
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.coco_json import CocoJsonSegmentator
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.store.atomic import partial_path
from sgcli.store.candidates import CandidateStore, open_candidates
from sgcli.store.layout import CacheLayout
from sgcli.store.ragged import shard_path
from sgcli.store.shards import find_shard_sets, shard_set
from tests.store.test_candidates import write_predictions

runner = CliRunner()


@pytest.fixture(scope="module")
def setup(synth_root, tmp_path_factory):
    dataset = GraspNetDataset(synth_root)
    predictions = write_predictions(dataset, tmp_path_factory.mktemp("pred") / "p.json")
    return dataset, CocoJsonSegmentator(predictions, dataset)


def test_unfinished_shards_are_named_by_state(setup, tmp_path, monkeypatch):
    dataset, segmentator = setup
    copy, tmp_path = tmp_path / "copy", tmp_path / "cache"
    for k in (0, 1):
        run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path, shard=(k, 4)))
    path = CacheLayout.of(tmp_path, dataset).candidates("coco-json")
    # shard 2: a run killed after writing one chunk (its partial folder, as the writer leaves it)
    killed = shard_path(path, 2, 4)
    run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path, shard=(2, 4)))
    frames_2 = len(CandidateStore(killed).keys)
    shutil.copytree(tmp_path, copy)  # keep a complete shard 2 for the all-partial case
    partial = partial_path(killed)
    partial.mkdir()
    shutil.move(killed, partial / "chunk-000001.h5")
    (partial / "attrs.json").write_text("{}")
    states = shard_set(path, 4)
    assert [(s.state, s.frames) for s in states.shards][2:] == [("partial", frames_2), ("missing", 0)]
    with pytest.raises(SgcliError, match=rf"shards 2 \(partial, {frames_2} frames\), 3 \(missing\) of 4 not finished"):
        open_candidates(path)
    # nothing finished yet: still named (was: "not found")
    for k in (0, 1):
        shard_path(path, k, 4).unlink()
    with pytest.raises(SgcliError, match=r"shards 0 \(missing\), 1 \(missing\), 2 \(partial"):
        open_candidates(path)
    # cache ls: one shard set, its members' states
    monkeypatch.setenv("COLUMNS", "200")
    listing = runner.invoke(app, ["cache", "ls", "--cache", str(tmp_path), "--json"])
    assert listing.exit_code == 0, listing.output
    (entry,) = [e for e in json.loads(listing.output) if e["schema"] == "sgcli.shard-set"]
    assert entry["count"] == 4 and not entry["complete"]
    assert [s["state"] for s in entry["shards"]] == ["missing", "missing", "partial", "missing"]
    table = runner.invoke(app, ["cache", "ls", "--cache", str(copy)])
    assert table.exit_code == 0 and "shard sets" in table.output and "3/4" in table.output, table.output
    assert [len(s.shards) for s in find_shard_sets(copy)] == [4]


def test_sharded_overlapping_splits_segment_each_frame_once(setup, tmp_path):
    dataset, segmentator = setup
    everything = dataset.frame_refs()
    train = dataset.frame_refs("train")
    assert 0 < len(train) < len(everything)
    # every frame sharded first, then the train split (inside it): as an unsharded run, nothing new
    for split in (None, "train"):
        for k in range(3):
            summary = run_propose(ProposeRequest(dataset, segmentator, FilterConfig(), tmp_path, split=split, shard=(k, 3)))
            if split == "train":
                assert summary.frames_new == 0
    path = CacheLayout.of(tmp_path, dataset).candidates("coco-json")
    with CandidateStore(path) as store:
        assert sorted(store.keys) == sorted(r.key for r in everything)
