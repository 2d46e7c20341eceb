"""The demo pipeline end to end at tiny scale through the CLI: synth -> propose -> score ->
train-heads -> evaluate, and every aggregate recomputed from the per-episode file."""

from __future__ import annotations

import json
import re

import numpy as np
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.metrics.coco import coco_metrics
from sgcli.metrics.segmentation import IoUAccumulator

runner = CliRunner()


def invoke(*args):
    result = runner.invoke(app, ["--quiet", *[str(a) for a in args]])
    return result


def test_demo_pipeline(tmp_path):
    root, cache = tmp_path / "ds", tmp_path / "cache"
    common = ["--root", root, "--cache", cache]
    steps = [
        ["synth", root, "--scenes", 6, "--frames", 2, "--classes", 12, "--size", "160x120", "--seed", 1],
        ["propose", "graspnet", *common],
        ["score", "graspnet", *common, "--split", "train", "-n", 16],
        ["score", "graspnet", *common, "--split", "10i", "--fold", 0, "--shots", 1, "-n", 12],
        ["score", "graspnet", *common, "--split", "10i", "--fold", 0, "--shots", 5, "-n", 12],
        ["train-heads", "graspnet", *common, "--epochs", 2],
    ]
    for args in steps:
        result = invoke(*args)
        assert result.exit_code == 0, (args, result.output)
    heads = cache / "graspnet-kinect" / "classic+handcrafted" / "heads-cpu.pt"
    assert heads.is_file()
    out = tmp_path / "results"
    report = tmp_path / "report"
    args = ["--split", "10i", "--fold", 0, "--shots", "1,5", "--heads", heads, "--out", out, "--report", report]
    result = invoke("evaluate", "graspnet", *common, *args)
    assert result.exit_code == 0, result.output
    page = (report / "index.html").read_text()
    images = re.findall(r"src='([^']+\.png)'", page)
    assert images and all((report / src).is_file() for src in images)
    for word in ("mIoU", "FB-IoU", "A_sem", "A_semGR"):
        assert word in result.output
    summary = json.loads((out / "results-10i-s0+heads-cpu.json").read_text())
    assert "fold" in (out / "results-10i-s0+heads-cpu.md").read_text()
    assert "A_semGR heads vs rule, episode by episode" in " ".join(result.output.split())
    assert "exact McNemar p" in page
    for run in summary["runs"]:
        rows = [json.loads(line) for line in open(run["episodes_file"])]
        assert len(rows) == run["episodes"] == 12
        # A_sem, A_semGR: plain means of the per-episode hits.
        assert run["a_sem"] == np.mean([r["a_sem"] for r in rows])
        assert run["a_sem_gr"] == np.mean([r["a_sem_gr"] for r in rows])
        # FSG-Net's compact-patch A_sem: its own mean, and never above A_sem (a patch lies in its rectangle)
        assert run["a_sem_patch"] == np.mean([r["a_sem_patch"] for r in rows])
        assert all(r["a_sem"] or not r["a_sem_patch"] for r in rows)
        assert all(r["a_sem_rule"] or not r["a_sem_patch_rule"] for r in rows)
        # heads against the rule, episode by episode: the counts of the rows
        compared = run["extra"]["a_sem_gr_heads_vs_rule"]
        assert compared["first_only"] == sum(r["a_sem_gr"] and not r["a_sem_gr_rule"] for r in rows)
        assert compared["second_only"] == sum(r["a_sem_gr_rule"] and not r["a_sem_gr"] for r in rows)
        assert compared["both"] + compared["neither"] + compared["first_only"] + compared["second_only"] == 12
        # COCO: rerunning COCOeval on the written files gives the same numbers.
        again = coco_metrics(run["extra"]["coco_gt"], run["extra"]["coco_results"])
        assert again["AP"] == run["ap"] and again["AR1"] == run["ar1"]
        # mIoU and FB-IoU: accumulated pixel counts per class, from the rows.
        acc = IoUAccumulator()
        for r in rows:
            acc.add_counts(r["class_id"], r)
        assert acc.miou() == run["miou"] and acc.fb_iou() == run["fb_iou"]
        assert 0 <= run["miou"] <= 1 and 0 <= run["fb_iou"] <= 1


    # Multi-instance: "target present" precision and recall at a threshold.
    args = ["score", "graspnet", *common, "--split", "seen", "-n", 12, "--multi-instance", "--threshold", 0.9]
    assert invoke(*args).exit_code == 0
    result = invoke("evaluate", "graspnet", *common, "--split", "seen", "--out", out)
    assert result.exit_code == 0 and "present P" in result.output, result.output
    (run,) = json.loads((out / "results-seen-s0.json").read_text())["runs"]
    assert run["extra"]["negative_episodes"] > 0
    rows = [json.loads(line) for line in open(run["episodes_file"])]
    assert run["present_recall"] == np.mean([r["similarity"] is not None and r["similarity"] >= 0.9 for r in rows])
    assert 0 <= run["present_precision"] <= 1


def test_evaluate_bad_input(tmp_path):
    root, cache = tmp_path / "ds", tmp_path / "cache"
    assert invoke("synth", root, "--scenes", 2, "--frames", 1, "--size", "96x96").exit_code == 0
    result = invoke("evaluate", "graspnet", "--root", root, "--cache", cache, "--split", "seen")
    assert result.exit_code == 2 and "sgcli propose" in result.output
    result = invoke("evaluate", "graspnet", "--root", root, "--cache", cache, "--split", "seen", "--fold", "all")
    assert result.exit_code == 2 and "no folds" in result.output
    result = invoke("train-heads", "graspnet", "--root", root, "--cache", cache)
    assert result.exit_code == 2 and "sgcli score" in result.output
