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
