"""What the commands print (issue 17): JSON on stdout for machines, progress lines in a log,
tables that fit 80 columns, and ``cache verify`` for every kind of cache file."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.cli._console import console, err_console, state
from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.imageio import write_png
from tests.conftest import REPO

runner = CliRunner()
HEADS = "graspnet-kinect/classic+handcrafted/heads-cpu.pt"


def invoke(*args, env=None):
    state.quiet = state.debug = False  # the callbacks set the process-wide flags
    return runner.invoke(app, [str(a) for a in args], env=env)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A tiny pipeline: synth, propose, score (train and seen), one epoch of heads."""
    tmp = tmp_path_factory.mktemp("outputs")
    root, cache = tmp / "graspnet", tmp / "cache"
    common = ["--root", root, "--cache", cache]
    steps = [
        ["synth", root, "--scenes", 6, "--frames", 2, "--classes", 12, "--size", "160x120", "--seed", 1],
        ["propose", "graspnet", *common],
        ["score", "graspnet", *common, "--split", "train", "-n", 8],
        ["score", "graspnet", *common, "--split", "seen", "-n", 6],
    ]
    for args in steps:
        result = invoke("--quiet", *args)
        assert result.exit_code == 0, (args, result.output)
    return tmp, root, cache, common


def test_train_heads_and_evaluate_print_json_on_stdout_only(run):
    tmp, root, cache, common = run
    result = invoke("--quiet", "train-heads", "graspnet", *common, "--epochs", 1, "--json")
    assert result.exit_code == 0, result.output
    trained = json.loads(result.stdout)  # stdout is one JSON document: the epoch lines went to stderr
    assert trained["checkpoint"] == str(cache / HEADS) and trained["samples"] > 0
    assert set(trained["heads"]) == {"quality", "angle", "width"}
    assert all(len(h["losses"]) == h["epochs"] == 1 for h in trained["heads"].values())
    assert "epoch 1/1" in result.stderr
    result = invoke("--quiet", "evaluate", "graspnet", *common, "--split", "seen", "--heads", cache / HEADS, "--json")
    assert result.exit_code == 0, result.output
    results = json.loads(result.stdout)
    on_disk = json.loads(open(results["results_json"]).read())
    assert results["runs"] == on_disk["runs"] and results["runs"][0]["episodes"] == 6
    assert "┏" not in result.stdout  # no table on stdout: it parsed as one JSON document above
    assert "results: " in result.stderr


def test_grasp_out_dash_writes_the_json_to_stdout(run, tmp_path, monkeypatch):
    tmp, root, cache, common = run
    dataset = GraspNetDataset(root)
    refs = dataset.frame_refs()
    query = dataset.load(refs[0].key)
    for ref in refs:  # a support of a class the query holds, from another scene
        other = dataset.load(ref.key)
        common = sorted(set(query.instance_classes.values()) & set(other.instance_classes.values()))
        if ref.scene != refs[0].scene and common:
            break
    c = common[0]
    write_png(tmp_path / "rgb.png", query.rgb)
    cv2.imwrite(str(tmp_path / "depth.png"), np.nan_to_num(query.depth * 1000).astype(np.uint16))
    (tmp_path / "K.json").write_text(json.dumps({"K": query.intrinsics.tolist()}))
    write_png(tmp_path / "s.png", other.rgb)
    write_png(tmp_path / "m.png", other.class_mask(c).astype(np.uint8) * 255)
    monkeypatch.chdir(tmp_path)
    base = ["--quiet", "grasp", "--rgb", "rgb.png", "--depth", "depth.png", "--intrinsics", "K.json", "--support", "s.png:m.png"]
    result = invoke(*base, "--out", "-")
    assert result.exit_code in (0, 3), result.output
    data = json.loads(result.stdout)
    assert set(data) >= {"found", "grasp_px", "camera_frame"}
    assert not (tmp_path / "-").exists()  # "-" is stdout, not a file
    assert "wrote the JSON to stdout" in result.stderr
    result = invoke(*base, "--json", "--out", "g.json")
    assert json.loads(result.stdout) == json.loads((tmp_path / "g.json").read_text()) == data


def test_progress_lines_in_a_log(run, tmp_path):
    """Not a terminal: plain lines (stage, done/total, rate, ETA) every SGCLI_PROGRESS_PERCENT of
    the work (the seconds set too long to matter, so the lines do not depend on timing)."""
    tmp, root, cache, common = run
    env = {"SGCLI_PROGRESS_PERCENT": "25", "SGCLI_PROGRESS_SECONDS": "100000"}
    result = invoke("propose", "graspnet", "--root", root, "--cache", tmp_path, env=env)
    assert result.exit_code == 0, result.output
    lines = [line for line in result.stderr.splitlines() if line.startswith("propose classic: ")]
    frames = len(GraspNetDataset(root).frame_refs())
    pattern = re.compile(r"^propose classic: (\d+)/(\d+) \((\d+)%\), (?:[\d.]+|--) it/s, elapsed \d+:\d\d:\d\d, ETA (?:\d+:\d\d:\d\d|--)$")
    done = [int(pattern.match(line).group(1)) for line in lines]
    # A line whenever another quarter is done.
    assert done == [d for d in range(1, frames + 1) if 4 * d // frames > 4 * (d - 1) // frames], lines
    assert done[-1] == frames
    assert "it/s" in lines[-1] and "ETA" in lines[-1]
    # No work (every frame cached): no line at all. Bad input: no line before the error.
    again = invoke("propose", "graspnet", "--root", root, "--cache", tmp_path, env=env)
    assert again.exit_code == 0 and "propose classic: " not in again.stderr
    bad = invoke("propose", "graspnet", "--root", tmp_path / "none", "--cache", tmp_path, env=env)
    assert bad.exit_code == 2 and "propose" not in bad.stderr.split("error:")[0]
    wrong = invoke("propose", "graspnet", "--root", root, "--cache", tmp_path, env={"SGCLI_PROGRESS_SECONDS": "soon"})
    assert wrong.exit_code == 2 and "SGCLI_PROGRESS_SECONDS='soon'" in wrong.output


def test_progress_lines_from_a_real_process_with_stderr_in_a_file(run, tmp_path):
    tmp, root, cache, common = run
    log = tmp_path / "log.txt"
    env = {"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "SGCLI_PROGRESS_PERCENT": "50", "SGCLI_PROGRESS_SECONDS": "100000"}
    with open(log, "w") as stderr:
        args = [sys.executable, "-m", "sgcli", "synth", tmp_path / "ds", "--scenes", 2, "--frames", 2, "--size", "96x96"]
        subprocess.run([str(a) for a in args], env=env, stderr=stderr, stdout=subprocess.DEVNULL, check=True, timeout=300)
    lines = [line for line in log.read_text().splitlines() if line.startswith("synth: ")]
    assert [line.split(" (")[0] for line in lines] == ["synth: 2/4", "synth: 4/4"], log.read_text()


def test_tables_fit_80_columns(run):
    tmp, root, cache, common = run
    before = console.width, err_console.width
    console.width = err_console.width = 80
    try:
        heads = cache / HEADS
        if not heads.is_file():
            assert invoke("--quiet", "train-heads", "graspnet", *common, "--epochs", 1).exit_code == 0
        result = invoke("--quiet", "evaluate", "graspnet", *common, "--split", "seen", "--heads", heads)
        assert result.exit_code == 0, result.output
        table_lines = [line for line in result.stdout.splitlines() if line[:1] in "┏┃┡│└"]
        assert table_lines and all(len(line) <= 80 for line in table_lines)
        for word in ("A_semGR", "A_sem", "mIoU", "FB-IoU", "episodes", "oracle"):
            assert re.search(rf"[ ┃]{re.escape(word)}[ ┃]", result.stdout), word  # whole, not cut or folded
        listing = invoke("cache", "ls", "--cache", cache)
        assert listing.exit_code == 0
        assert "graspnet-kinect/classic+handcrafted/episodes-seen-1shot-s0.h5" in listing.stdout.splitlines()
        assert all(len(line.rstrip()) <= 80 for line in listing.stdout.splitlines())
    finally:
        console.width, err_console.width = before


def test_cache_verify_every_kind_with_advice_that_fits(run, tmp_path):
    tmp, root, cache, common = run
    heads = cache / HEADS
    if not heads.is_file():
        assert invoke("--quiet", "train-heads", "graspnet", *common, "--epochs", 1).exit_code == 0
    if not list(cache.rglob("results-*.json")):
        assert invoke("--quiet", "evaluate", "graspnet", *common, "--split", "seen").exit_code == 0
    kinds = {
        "candidates-classic.h5": "candidates",
        "embeddings.h5": "candidate embeddings",
        "supports-handcrafted.h5": "support embeddings",
        "episodes-seen-1shot-s0.h5": "episodes",
        "graspnet-kinect.h5": "instance index",
        "heads-cpu.pt": "heads checkpoint",
    }
    files = {p.name: p for p in cache.rglob("*") if p.is_file()}
    files["results.json"] = next(cache.rglob("results-*.json"))
    kinds["results.json"] = "results"
    for name, kind in kinds.items():
        result = invoke("cache", "verify", files[name])
        assert result.exit_code == 0, (name, result.output)
        assert result.stdout.startswith("ok ") and f"({kind}" in result.stdout, (name, result.stdout)
        assert "delete" not in result.output and "problem" not in result.output
    # A damaged file of each kind names the stage that writes that kind.
    import h5py

    advice = {
        "embeddings.h5": "rerun `sgcli score`",
        "episodes-seen-1shot-s0.h5": "rerun `sgcli score` with this split",
        "graspnet-kinect.h5": "`sgcli data info`) rebuilds it",
        "candidates-classic.h5": "rerun `sgcli propose`",
    }
    for name, needle in advice.items():
        damaged = tmp_path / name
        damaged.write_bytes(files[name].read_bytes())
        with h5py.File(damaged, "a") as f:
            target = "query" if "query" in f else "frames/key"
            data = f[target][:]
            del f[target]
            f[target] = data[:-1]
        result = invoke("cache", "verify", damaged)
        assert result.exit_code == 2, (name, result.output)
        message = " ".join(result.output.split())
        assert needle in message and "problem(s)" in message, (name, message)


def test_bars_in_a_terminal_only_for_work_and_after_the_checks(run, tmp_path, monkeypatch):
    tmp, root, cache, common = run
    monkeypatch.setattr(err_console, "_force_terminal", True)  # stderr as a terminal sees it
    result = invoke("propose", "graspnet", "--root", root, "--cache", tmp_path)
    assert result.exit_code == 0, result.output
    assert "propose classic" in result.stderr and "it/s" in result.stderr and "ETA" in result.stderr
    assert not re.search(r"propose classic: \d", result.stderr)  # a bar, not lines
    again = invoke("propose", "graspnet", "--root", root, "--cache", tmp_path)  # every frame cached
    assert again.exit_code == 0 and "propose classic" not in again.stderr
    bad = invoke("score", "graspnet", "--root", root, "--cache", tmp_path, "--split", "nope")
    assert bad.exit_code == 2 and "embed" not in bad.stderr  # no empty bar before the error


def test_a_missing_cache_names_where_it_looked_and_what_writes_it(run, tmp_path):
    tmp, root, cache, common = run
    result = invoke("score", "graspnet", "--root", root, "--cache", tmp_path / "empty", "--split", "seen")
    message = " ".join(result.output.split())
    assert result.exit_code == 2
    assert str(tmp_path / "empty" / "graspnet-kinect" / "candidates-classic.h5") in message
    assert "`sgcli propose` writes it" in message and "--cache" in message and "SGCLI_CACHE" in message
    result = invoke("show", "graspnet", "--root", root, "--cache", tmp_path / "empty", "--split", "seen")
    message = " ".join(result.output.split())
    assert result.exit_code == 2 and "episodes-seen-1shot-s0.h5" in message and "`sgcli score` writes it" in message
