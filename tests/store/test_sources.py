"""Caches that notice changed data (issue 14): fingerprints of each frame's input files, chunk
numbers that never collide, and resuming over a damaged partial folder."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.synth import SynthConfig, generate_synthetic
from sgcli.errors import SgcliError, SgcliWarning
from sgcli.store.inspect import verify_candidates
from sgcli.store.ragged import Column, RaggedTable, RaggedWriter, table_files

runner = CliRunner()
SYNTH = dict(scenes=4, frames=2, classes=8, width=96, height=72)


def invoke(*args):
    return runner.invoke(app, ["--quiet", *[str(a) for a in args]])


def files_of(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def run_stages(root: Path, cache: Path) -> list:
    common = ["graspnet", "--root", root, "--cache", cache]
    return [
        invoke("propose", *common),
        invoke("score", *common, "--split", "train", "-n", 8),
        invoke("evaluate", *common, "--split", "train"),
    ]


def test_regenerated_root_is_refused_until_forced(tmp_path):
    root, cache = tmp_path / "ds", tmp_path / "cache"
    generate_synthetic(root, SynthConfig(seed=7, **SYNTH))
    assert all(r.exit_code == 0 for r in run_stages(root, cache))
    shutil.rmtree(root)
    generate_synthetic(root, SynthConfig(seed=8, **SYNTH))
    before = files_of(cache)
    for result in run_stages(root, cache):  # the old code said "0 new" and evaluated stale episodes
        assert result.exit_code == 2, result.output
        assert "changed since it was written" in result.output and "--force" in result.output
        assert "Traceback" not in result.output
    assert files_of(cache) == before  # nothing mixed in
    verified = invoke("cache", "verify", cache / "graspnet-kinect" / "candidates-classic.h5")
    assert verified.exit_code == 2 and "changed since it was written" in verified.output.replace("\n", " ")
    common = ["graspnet", "--root", root, "--cache", cache]
    assert invoke("propose", *common, "--force").exit_code == 0
    # The embeddings were computed from the old frames: refused in turn, then rebuilt.
    stale = invoke("score", *common, "--split", "train", "-n", 8)
    assert stale.exit_code == 2 and "embeddings.h5: computed from other data" in stale.output.replace("\n", "")
    assert invoke("score", *common, "--split", "train", "-n", 8, "--force").exit_code == 0
    fresh = invoke("evaluate", *common, "--split", "train")
    assert fresh.exit_code == 0, fresh.output
    # Against a cache built from scratch on the new data: the same figures.
    scratch = run_stages(root, tmp_path / "scratch")
    assert scratch[-1].exit_code == 0
    results = "graspnet-kinect/classic+handcrafted/results/results-train-s0.json"
    a = json.loads((cache / results).read_text())["runs"][0]
    b = json.loads((tmp_path / "scratch" / results).read_text())["runs"][0]
    assert a["miou"] == b["miou"] and a["ap"] == b["ap"]


def test_episodes_of_resegmented_frames_are_refused(tmp_path):
    root, cache = tmp_path / "ds", tmp_path / "cache"
    generate_synthetic(root, SynthConfig(seed=7, **SYNTH))
    assert all(r.exit_code == 0 for r in run_stages(root, cache))
    shutil.rmtree(root)
    generate_synthetic(root, SynthConfig(seed=8, **SYNTH))
    common = ["graspnet", "--root", root, "--cache", cache]
    assert invoke("propose", *common, "--force").exit_code == 0
    result = invoke("evaluate", *common, "--split", "train")
    assert result.exit_code == 2 and "scored from other candidates" in result.output.replace("\n", " ")


def test_other_root_with_the_same_keys(tmp_path):
    root, cache = tmp_path / "a", tmp_path / "cache"
    generate_synthetic(root, SynthConfig(seed=7, **SYNTH))
    common = ["graspnet", "--cache", cache, "--split", "train"]
    assert invoke("propose", *common, "--root", root).exit_code == 0
    # A copy with new modification times (shutil.copy keeps no metadata) holds the same bytes: accepted.
    copy = tmp_path / "copy"
    shutil.copytree(root, copy, copy_function=shutil.copy)
    assert invoke("score", *common, "--root", copy, "-n", 4).exit_code == 0
    # Another root whose frame keys match but whose images differ: refused, naming both roots.
    other = tmp_path / "other"
    generate_synthetic(other, SynthConfig(seed=9, **SYNTH))
    result = invoke("propose", *common, "--root", other)
    assert result.exit_code == 2
    line = result.output.replace("\n", "")
    assert f"computed from {root.resolve()}" in line and str(other.resolve()) in line


def test_index_rereads_changed_frames(tmp_path):
    from sgcli.datasets.index import build_index

    root = tmp_path / "ds"
    generate_synthetic(root, SynthConfig(seed=7, **SYNTH))
    first = build_index(GraspNetDataset(root), GraspNetDataset(root).frame_refs(), tmp_path / "cache")
    shutil.rmtree(root)
    generate_synthetic(root, SynthConfig(seed=8, **SYNTH))
    dataset = GraspNetDataset(root)
    again = build_index(dataset, dataset.frame_refs(), tmp_path / "cache")
    fresh = build_index(dataset, dataset.frame_refs(), None)
    assert not np.array_equal(first.area, fresh.area)
    np.testing.assert_array_equal(again.area, fresh.area)
    np.testing.assert_array_equal(again.class_id, fresh.class_id)


# ---- chunks: numbers never collide, frames once ---------------------------------------------
COLUMNS = [Column("value", np.int32)]


def write_frames(path: Path, keys, flush_frames=4, finish=False):
    writer = RaggedWriter(path, COLUMNS, {"schema": "t/1", "config": "{}", "config_hash": "x"}, flush_frames=flush_frames)
    done = set(writer.done_keys())
    for key in keys:
        if key not in done:
            writer.append(key, {}, {"value": np.arange(2, dtype=np.int32) + int(key[1:])}, 2)
    return writer.finish() if finish else writer.close()


def test_a_lost_chunk_is_redone_without_a_name_collision(tmp_path):
    path = tmp_path / "t.h5"
    keys = [f"k{i:02d}" for i in range(12)]
    write_frames(path, keys[:12])  # chunks 1..3 in the partial folder, not finished
    partial = path.with_name("t.h5.partial")
    assert sorted(p.name for p in partial.glob("chunk-*")) == [f"chunk-00000{i}.h5" for i in (1, 2, 3)]
    (partial / "chunk-000001.h5").unlink()  # the old code named the next chunk 3: a collision
    write_frames(path, keys, finish=True)
    with RaggedTable(table_files(path)) as table:
        assert sorted(table.keys) == keys and len(table.keys) == len(keys)
        for key in keys:
            np.testing.assert_array_equal(table.read("value", table.rows_of(key)), np.arange(2) + int(key[1:]))


def test_repeated_frames_are_caught(synth_root, tmp_path):
    from sgcli.segment.candidate_filter import FilterConfig
    from sgcli.segment.coco_json import CocoJsonSegmentator
    from sgcli.stages.propose import ProposeRequest, run_propose
    from tests.store.test_candidates import write_predictions

    dataset = GraspNetDataset(synth_root)
    predictions = write_predictions(dataset, tmp_path / "p.json")
    summary = run_propose(ProposeRequest(dataset, CocoJsonSegmentator(predictions, dataset), FilterConfig(), tmp_path, limit=4))
    with h5py.File(summary.path, "a") as f:  # what the old join wrote: a frame twice, one lost
        keys = f["frames/key"][:]
        keys[1] = keys[0]
        f["frames/key"][:] = keys
    problems = verify_candidates(summary.path)
    assert any("appear more than once" in p for p in problems), problems
    with pytest.raises(SgcliError, match="appear more than once"):
        RaggedTable([summary.path])


# ---- resuming over damage -------------------------------------------------------------------
def test_truncated_chunk_is_discarded_and_redone(tmp_path):
    path = tmp_path / "t.h5"
    keys = [f"k{i:02d}" for i in range(12)]
    reference = write_frames(tmp_path / "ref.h5", keys, finish=True)
    write_frames(path, keys[:8])
    chunk = path.with_name("t.h5.partial") / "chunk-000002.h5"
    chunk.write_bytes(chunk.read_bytes()[:300])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        write_frames(path, keys, finish=True)
    lines = [str(w.message) for w in caught if issubclass(w.category, SgcliWarning)]
    assert len(lines) == 1 and "chunk-000002.h5" in lines[0] and "redone" in lines[0]
    with RaggedTable([path]) as a, RaggedTable([reference]) as b:
        assert sorted(a.keys) == b.keys
        for key in keys:
            np.testing.assert_array_equal(a.read("value", a.rows_of(key)), b.read("value", b.rows_of(key)))


def test_corrupt_attrs_json_is_refused_with_the_fix(tmp_path):
    path = tmp_path / "t.h5"
    write_frames(path, ["k00", "k01", "k02", "k03", "k04"])
    (path.with_name("t.h5.partial") / "attrs.json").write_text('{"schema": "t/1", "conf')
    with pytest.raises(SgcliError, match=r"attrs.json: unreadable .*delete .*t.h5.partial.* or pass --force"):
        write_frames(path, ["k00"])


@pytest.mark.parametrize("leave", ["empty", "attrs only"])
def test_leftover_partial_folder_beside_a_finished_file(tmp_path, leave):
    path = tmp_path / "t.h5"
    keys = ["k00", "k01", "k02"]
    write_frames(path, keys, finish=True)
    partial = path.with_name("t.h5.partial")
    partial.mkdir()
    if leave == "attrs only":
        (partial / "attrs.json").write_text(json.dumps({"schema": "t/1", "config": "{}", "config_hash": "x"}))
    write_frames(path, keys + ["k03"], finish=True)  # the old code: "camera was '<unset>'" (empty case)
    with RaggedTable([path]) as table:
        assert table.keys == keys + ["k03"]
    assert not partial.exists()


@pytest.mark.parametrize("damage", ["truncated", "foreign", "no datasets"])
def test_damaged_cache_names_the_file_and_the_fix(tmp_path, damage):
    path = tmp_path / "t.h5"
    write_frames(path, ["k00", "k01"], finish=True)
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "foreign":
        path.unlink()
        with h5py.File(path, "w") as f:
            f["x"] = 1
    else:
        with h5py.File(path, "a") as f:
            del f["frames/start"]
    with pytest.raises(SgcliError, match=r"t\.h5: .*(delete it|--force)"):
        RaggedTable([path], "t/1", ("value",))
    with pytest.raises(SgcliError, match=r"t\.h5: .*(delete it|--force)"):
        write_frames(path, ["k00"])


def test_a_file_replaced_with_its_modification_time_kept_is_noticed_and_a_copy_is_not(tmp_path):
    # issue 27: the stat digest holds the inode change time, which `touch -r`, `cp -p` and
    # `rsync -t` cannot set back; where it differs the contents decide
    import os

    from sgcli.store.sources import FrameSources

    frame = tmp_path / "a.bin"
    frame.write_bytes(b"depth-1")
    sources = FrameSources(tmp_path, lambda key: [frame])
    stat, content = sources.stat("k"), sources.content("k")
    kept = frame.stat()
    frame.write_bytes(b"depth-2")  # other contents, the same size
    os.utime(frame, ns=(kept.st_atime_ns, kept.st_mtime_ns))
    assert frame.stat().st_size == kept.st_size and frame.stat().st_mtime_ns == kept.st_mtime_ns
    fresh = FrameSources(tmp_path, lambda key: [frame])
    assert fresh.stat("k") != stat
    assert fresh.changed(["k"], [np.frombuffer(stat, np.uint8)], [np.frombuffer(content, np.uint8)]) == ["k"]

    copy = tmp_path / "copy"
    copy.mkdir()
    shutil.copy2(frame, copy / "a.bin")  # the same bytes elsewhere: another change time, accepted
    moved = FrameSources(copy, lambda key: [copy / "a.bin"])
    now = FrameSources(tmp_path, lambda key: [frame])
    assert moved.stat("k") != now.stat("k")
    assert moved.changed(["k"], [np.frombuffer(now.stat("k"), np.uint8)], [np.frombuffer(now.content("k"), np.uint8)]) == []
