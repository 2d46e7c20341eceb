"""Cache names through the CLI: the three defects a missing layout owner caused, each pinned."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.grasp.bins import Bins
from sgcli.grasp.checkpoint import HeadsCheckpoint
from sgcli.grasp.heads import get_preset
from tests.datasets import ocid_fixture

runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, ["--quiet", *[str(a) for a in args]])
    return result


def untrained_heads(path, dataset: str, width_range) -> None:
    """Randomly initialised heads: enough for evaluate to store a grasp per episode."""
    checkpoint = HeadsCheckpoint(get_preset("cpu"), Bins.for_widths(width_range), dataset, "candidate")
    checkpoint.state = {h: checkpoint.model(h).state_dict() for h in ("quality", "angle", "width")}
    checkpoint.collapsed = {"angle": "one class (9) on every graspable pixel"}  # as train-heads marks it
    checkpoint.save(path)


def test_show_finds_evaluates_rows_for_ocid_same_image(tmp_path):
    root, cache = tmp_path / "ocid", tmp_path / "cache"
    ocid_fixture.build_ocid_fixture(root)
    common = ["--root", root, "--cache", cache]
    assert invoke("propose", "ocid", *common).exit_code == 0
    result = invoke("score", "ocid", *common, "--split", "object")  # default mode: same-image
    assert result.exit_code == 0, result.output
    heads = tmp_path / "heads-cpu.pt"
    untrained_heads(heads, "ocid", (90.0, "px"))
    result = invoke("evaluate", "ocid", *common, "--split", "object", "--heads", heads)
    assert result.exit_code == 0, result.output
    assert "collapsed head(s) (angle: one class (9)" in " ".join(result.output.split())  # warned
    rows_file = cache / "ocid" / "classic+handcrafted" / "results" / "episodes-object-1shot-s0-same-image+heads-cpu.jsonl"
    first = json.loads(rows_file.read_text().splitlines()[0])
    assert "a_sem" in first
    out = tmp_path / "episode.png"
    result = invoke("show", "ocid", *common, "--split", "object", "--out", out)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    shown = "hit" if first["a_sem"] else "miss"
    assert f"A_sem {shown}" in text  # the stored grasp was found and drawn
    assert out.is_file()


def test_both_support_modes_of_one_split_keep_their_files(synth_root, tmp_path):
    common = ["--root", synth_root, "--cache", tmp_path]
    assert invoke("propose", "graspnet", *common).exit_code == 0
    results = {}
    for mode in ("other-image", "same-image"):
        result = invoke("score", "graspnet", *common, "--split", "seen", "-n", 12, "--support-mode", mode)
        assert result.exit_code == 0, result.output
        result = invoke("evaluate", "graspnet", *common, "--split", "seen", "--support-mode", mode)
        assert result.exit_code == 0, result.output
    folder = tmp_path / "graspnet-kinect" / "classic+handcrafted" / "results"
    for mode, suffix in (("other-image", ""), ("same-image", "-same-image")):
        summary = json.loads((folder / f"results-seen{suffix}-s0.json").read_text())
        assert summary["config"]["support_mode"] == mode
        (run,) = summary["runs"]
        rows = [json.loads(line) for line in open(run["episodes_file"])]
        assert len(rows) == 12
        supports = [r["supports"][0].split("#")[0] for r in rows]
        # same-image supports come from the query itself; other-image ones never do
        assert all((s == r["query"]) == (mode == "same-image") for s, r in zip(supports, rows))
        results[mode] = run["episodes_file"]
        assert (folder / f"coco-seen-1shot-s0{suffix}" / "coco_gt.json").is_file()
    assert results["other-image"] != results["same-image"]
