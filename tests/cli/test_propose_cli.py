"""``sgcli propose`` and ``sgcli cache`` through the CLI (coco-json backend; sam and classic
have their own tests in tests/segment)."""

from __future__ import annotations

import json
import os

import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.datasets.graspnet import GraspNetDataset
from tests.store.test_candidates import write_predictions

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, ["--quiet", *[str(a) for a in args]])


@pytest.fixture(scope="module")
def predictions(synth_root, tmp_path_factory):
    return write_predictions(GraspNetDataset(synth_root), tmp_path_factory.mktemp("p") / "pred.json")


def test_propose_then_cache_ls_and_verify(synth_root, predictions, tmp_path):
    cache = tmp_path / "cache"
    base = ["propose", "graspnet", "--root", synth_root, "--segmentator", "coco-json"]
    result = invoke(*base, "--predictions", predictions, "--cache", cache, "--split", "train", "--limit", 5)
    assert result.exit_code == 0, result.output
    assert "5 frames (5 new)" in result.output and "candidates/frame" in result.output
    listing = invoke("cache", "ls", "--cache", cache, "--json")
    assert listing.exit_code == 0, listing.output
    (entry,) = [e for e in json.loads(listing.output) if e["schema"].startswith("sgcli.candidates")]
    assert entry["complete"] and entry["frames"] == 5 and entry["producer"] == "coco-json"
    assert entry["config"]["filter"]["min_area"] == 0.003
    table = invoke("cache", "ls", "--cache", cache)
    assert table.exit_code == 0 and "graspnet-kinect/candidates-coco-json.h5" in table.output
    verified = invoke("cache", "verify", entry["path"])
    assert verified.exit_code == 0 and "ok" in verified.output
    # Sharded runs, then the index and candidates are listed.
    for k in range(2):
        result = invoke(*base, "--predictions", predictions, "--cache", tmp_path / "sharded", "--shard", f"{k}/2")
        assert result.exit_code == 0, result.output
    names = sorted(p.name for p in (tmp_path / "sharded" / "graspnet-kinect").iterdir())
    assert names == ["candidates-coco-json.shard-0-of-2.h5", "candidates-coco-json.shard-1-of-2.h5"]


def test_a_cached_rerun_reports_the_cached_figures(synth_root, predictions, tmp_path):
    """A rerun over cached frames says so and gives the file's figures, not "0.0 of 0.0" (issue 28)."""
    import re

    from sgcli.store.candidates import CandidateStore

    base = ["propose", "graspnet", "--root", synth_root, "--segmentator", "coco-json", "--predictions", predictions]
    base += ["--cache", tmp_path, "--split", "train"]
    figures = re.compile(r"(\d+\.\d) candidates/frame kept of (\d+\.\d) proposed")
    first = invoke(*base, "--limit", 3)
    assert first.exit_code == 0 and "3 frames (3 new)," in first.output, first.output
    again = invoke(*base, "--limit", 3)
    assert again.exit_code == 0 and "3 frames, all cached (reused, none segmented again)" in again.output, again.output
    assert figures.search(again.output).groups() == figures.search(first.output).groups()
    assert float(figures.search(again.output).group(1)) > 0 and " s/frame" not in again.output  # no speed: no work
    more = invoke(*base, "--limit", 5)
    assert more.exit_code == 0 and "5 frames (2 new, 3 cached)," in more.output, more.output
    with CandidateStore(tmp_path / "graspnet-kinect" / "candidates-coco-json.h5") as store:
        kept, raw = store.n_candidates, int(store.table.read("frames/n_raw").sum())
        assert len(store.keys) == 5
    assert figures.search(more.output).groups() == (f"{kept / 5:.1f}", f"{raw / 5:.1f}")


def test_propose_bad_input(synth_root, predictions, tmp_path):
    base = ["propose", "graspnet", "--root", synth_root, "--cache", tmp_path / "c"]
    not_coco = tmp_path / "not_coco.json"
    not_coco.write_text('{"foo": 1}')
    no_frame = tmp_path / "no_frame.json"
    no_frame.write_text(
        json.dumps([{"image_id": "elsewhere/0001", "segmentation": {"size": [2, 2], "counts": "04"}, "score": 1}])
    )
    readonly = tmp_path / "ro"
    readonly.mkdir()
    os.chmod(readonly, 0o500)
    cases = [
        (["--shard", "3/2"], "--shard '3/2'"),
        (["--shard", "x"], "K/N"),
        (["--segmentator", "coco-json"], "needs --predictions"),
        (["--segmentator", "coco-json", "--predictions", not_coco], "not_coco.json: not COCO results"),
        (["--segmentator", "coco-json", "--predictions", no_frame], "no_frame.json: names no frame"),
        (["--segmentator", "coco-json", "--predictions", tmp_path / "none.json"], "none.json: predictions file not found"),
        (["--segmentator", "nope"], "'nope' is not one of 'sam'"),  # Typer checks the choices
        (["--plane-fill", "blur"], "--plane-fill"),
        # the option reaches SamConfig, which refuses it for a CPU before any checkpoint is read
        (["--segmentator", "sam", "--sam-encoder-autocast", "bf16"], "--sam-encoder-autocast bf16 is for --device cuda"),
        (["--sam-encoder-autocast", "bf16"], "--sam-encoder-autocast"),  # not an option of classic
    ]
    for extra, needle in cases:
        result = invoke(*base, *extra)
        assert result.exit_code == 2, (extra, result.output)
        assert needle in result.output.replace("\n", ""), (extra, result.output)
        assert "Traceback" not in result.output
    if os.geteuid() != 0:  # root writes anywhere
        result = invoke(*base[:-1], readonly, "--segmentator", "coco-json", "--predictions", predictions)
        assert result.exit_code == 2 and "pass a writable --cache" in result.output
    assert not (tmp_path / "c").exists() or not any((tmp_path / "c").rglob("*.h5"))
