"""``sgcli --version``, ``synth`` and ``data`` through the real CLI."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from sgcli import __version__
from sgcli.cli import app

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, ["--quiet", *[str(a) for a in args]])


def test_version_and_help():
    result = runner.invoke(app, ["--version"])
    assert result.exit_code == 0 and __version__ in result.output
    result = runner.invoke(app, ["--help"])
    assert result.exit_code == 0
    for command in ("synth", "data"):
        assert command in result.output


def test_synth_then_info_and_episodes(tmp_path):
    root = tmp_path / "ds"
    result = invoke("synth", root, "--scenes", 4, "--frames", 2, "--size", "160x120", "--seed", 3)
    assert result.exit_code == 0, result.output
    assert "4 scenes x 2 frames" in result.output
    result = invoke("data", "info", "graspnet", "--root", root, "--cache", tmp_path / "c", "--json")
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    rows = {(r["split"], r["fold"]): r for r in info["splits"]}
    assert set(rows) == {("train", None), ("seen", None), ("similar", None), ("novel", None)} | {
        ("10i", f) for f in range(4)
    }
    assert rows[("train", None)]["frames"] == 4 and rows[("train", None)]["scenes"] == 2
    assert rows[("train", None)]["grasps"] > 0 and rows[("novel", None)]["instances"] > 0
    args = ["data", "episodes", "graspnet", "--root", root, "--cache", tmp_path / "c"]
    args += ["--split", "10i", "--fold", 1, "--shots", 1, "-n", 6, "--seed", 5, "--json"]
    first = invoke(*args)
    assert first.exit_code == 0, first.output
    episodes = json.loads(first.output)
    assert len(episodes) == 6
    for e in episodes:
        assert {"query", "class_id", "supports"} <= set(e)
        assert e["supports"][0]["key"].split("/")[0] != e["query"].split("/")[0]
    assert invoke(*args).output == first.output
    table = invoke(*args[:-1])
    assert table.exit_code == 0 and "episodes of graspnet 10i fold 1" in table.output


def test_bad_input_is_one_line_and_exit_2(tmp_path, monkeypatch):
    monkeypatch.delenv("GRASPNET_ROOT", raising=False)
    cases = [
        (["data", "info", "graspnet"], "GRASPNET_ROOT"),
        (["data", "info", "graspnet", "--root", tmp_path / "missing"], "no scenes/ folder"),
        (["synth", tmp_path / "x", "--size", "12x"], "--size"),
        (["synth", tmp_path / "x", "--classes", 3], "classes"),
    ]
    for args, needle in cases:
        result = invoke(*args)
        assert result.exit_code == 2, (args, result.output)
        assert needle in result.output
        assert "Traceback" not in result.output
        assert len(result.output.strip().splitlines()) <= 3  # one message (rich may wrap it)
    assert not (tmp_path / "x").exists()


def test_split_file_with_unknown_ids(tmp_path):
    root = tmp_path / "ds"
    assert invoke("synth", root, "--scenes", 2, "--frames", 1, "--size", "96x96").exit_code == 0
    bad = tmp_path / "split.json"
    bad.write_text('{"splits": {"train": {"scenes": [0, 42]}}}')
    result = invoke("data", "info", "graspnet", "--root", root, "--split-file", bad)
    assert result.exit_code == 2 and "unknown scenes [42]" in result.output
    assert "split.json" in result.output.replace("\n", "")


def test_debug_shows_the_traceback(tmp_path):
    result = runner.invoke(
        app, ["--debug", "data", "info", "graspnet", "--root", tmp_path / "none"]
    )
    assert result.exit_code != 0 and result.exception is not None


def test_info_reuses_the_index_and_shows_no_progress_for_a_quick_pass(tmp_path, monkeypatch):
    """`data info` caches the instance index in ./cache by default and reads it on the next call;
    indexing 8 frames takes well under a second, so no progress line (issue 28 item 6)."""
    from sgcli.datasets.graspnet import GraspNetDataset

    root = tmp_path / "ds"
    assert invoke("synth", root, "--scenes", 4, "--frames", 2, "--size", "96x72").exit_code == 0
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("SGCLI_CACHE", raising=False)
    first = runner.invoke(app, ["data", "info", "graspnet", "--root", str(root)])  # not --quiet
    assert first.exit_code == 0, first.output
    assert "indexing labels" not in first.output
    assert (tmp_path / "cache" / "index" / "graspnet-kinect.h5").is_file()
    read = []
    original = GraspNetDataset.read_instances
    monkeypatch.setattr(GraspNetDataset, "read_instances", lambda self, key: read.append(key) or original(self, key))
    again = runner.invoke(app, ["data", "info", "graspnet", "--root", str(root)])
    assert again.exit_code == 0 and again.output == first.output
    assert read == []  # every frame came from the index


def test_progress_of_a_quick_pass_waits_for_its_delay(monkeypatch):
    """`progress_bar(..., delay=s)` in a log: nothing in the first s seconds, nothing at all for a
    pass done by then; a slower pass prints its lines after, with its rate from its start."""
    from sgcli.cli import _console

    now, printed = [0.0], []
    monkeypatch.setattr(_console.err_console, "print", lambda text, **kw: printed.append(text))
    quick = _console._Lines("indexing labels", 10.0, 10.0, clock=lambda: now[0], delay=1.0)
    for done in range(1, 19):
        now[0] += 0.002
        quick(done, 18)
    assert printed == []  # 18 frames in 0.04 s: no line
    slow = _console._Lines("indexing labels", 10.0, 10.0, clock=lambda: now[0], delay=1.0)
    for done in range(1, 11):
        now[0] += 0.25
        slow(done, 10)
    assert printed[0].startswith("indexing labels: 4/10 (40%)")  # the first line once 1 s has passed
    assert printed[-1].startswith("indexing labels: 10/10 (100%), 4.00 it/s")  # the rate of the whole pass


def test_a_missing_root_names_the_download_page_and_the_demo(monkeypatch):
    """One line: the flag, the variable, where the data is downloaded, how to try without it."""
    pages = {
        "graspnet": ["https://graspnet.net/datasets.html"],
        "ocid": [
            "https://www.acin.tuwien.ac.at/en/vision-for-robotics/software-tools/object-clutter-indoor-dataset/",
            "https://github.com/stefan-ainetter/grasp_det_seg_cnn",
        ],
    }
    for dataset, env in (("graspnet", "GRASPNET_ROOT"), ("ocid", "OCID_ROOT")):
        monkeypatch.delenv(env, raising=False)
        result = invoke("data", "info", dataset)
        assert result.exit_code == 2, result.output
        (line,) = result.output.strip().splitlines()
        assert line.startswith(f"error: no dataset root for {dataset}: pass --root DIR or set {env}")
        assert all(page in line for page in pages[dataset]), line
        assert "`make demo`" in line and "`sgcli synth DIR`" in line
