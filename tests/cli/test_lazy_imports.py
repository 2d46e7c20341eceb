"""``sgcli --help``, ``synth``, ``data`` and ``cache`` run without importing torch (issue 16 item 4).

Each check runs the commands' code in a fresh interpreter (``CliRunner`` on
``sgcli.cli.app``, the console script's group) and then looks at
``sys.modules``; the other commands must still load on first use.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from typer.testing import CliRunner

from sgcli.cli import COMMANDS, app

REPO = Path(__file__).resolve().parents[2]

SCRIPT = """
import json, sys
from typer.testing import CliRunner
from sgcli.cli import app
runner = CliRunner()
codes = [runner.invoke(app, [str(a) for a in args]).exit_code for args in json.loads(sys.argv[1])]
heavy = [m for m in ("torch", "torchvision", "timm", "segment_anything") if m in sys.modules]
print(json.dumps({"codes": codes, "heavy": heavy}))
"""


def run_fresh(*commands: list) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT, json.dumps([[str(a) for a in c] for c in commands])],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={"PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"},
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_help_synth_data_and_cache_do_not_import_torch(tmp_path):
    root, cache = tmp_path / "graspnet", tmp_path / "cache"
    cache.mkdir()
    result = run_fresh(
        ["--help"],
        ["--quiet", "synth", root, "--scenes", 4, "--frames", 2, "--classes", 6, "--size", "96x72"],
        ["--quiet", "data", "info", "graspnet", "--root", root, "--cache", cache],
        ["--quiet", "data", "episodes", "graspnet", "--root", root, "--cache", cache, "--split", "10i", "--fold", 0, "-n", 2],
        ["--quiet", "cache", "ls", "--cache", cache],
        ["data", "--help"],
        ["cache", "--help"],
    )
    assert result == {"codes": [0] * 7, "heavy": []}


def test_a_command_that_needs_torch_still_loads_it():
    result = run_fresh(["train-heads", "--help"])
    assert result["codes"] == [0] and "torch" in result["heavy"]


def test_the_listing_shows_each_command_s_own_help():
    """The help the top-level listing reads from the sources is the loaded commands' help."""
    runner = CliRunner()
    listing = " ".join(runner.invoke(app, ["--help"], env={"COLUMNS": "300"}).output.split())
    group = __import__("typer").main.get_group(app)
    for name in COMMANDS:
        command = group.get_command(None, name)
        first_line = command.help.strip().splitlines()[0]
        assert f"{name} {' '.join(first_line.split())}" in listing, name


def test_a_mistyped_command_is_named_with_its_neighbour():
    result = CliRunner().invoke(app, ["evalute"], env={"COLUMNS": "200"})
    assert result.exit_code == 2
    assert "No such command 'evalute'. Did you mean 'evaluate'?" in result.output
