"""Kill-safety of every stage after ``propose`` (issue 14 item 4; ``propose`` has its own in
tests/store/test_candidates.py): ``score``, ``train-heads``, ``evaluate`` and ``support add`` are
SIGKILLed (in a forked child, so no trial pays for the imports again) at seeded write events (every HDF5 dataset write, file rename, ``torch.save``, image
and text write counts as one), rerun, and must leave the same files as an uninterrupted run.

Run-dependent fields are left out of the comparison: ``seconds`` in the results JSON and the
workspace's own path (each trial has its own folder).
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.store.sources import STAT_COLUMN

TRIALS = 3  # kill points per stage
FRAME = "scenes/scene_0000/kinect"
C = ["--root", "WS/ds", "--cache", "WS/cache"]
STAGES = {
    "score": (["score", "graspnet", *C, "--split", "train", "-n", 8], ["cache/graspnet-kinect/classic+handcrafted"]),
    "train-heads": (
        ["train-heads", "graspnet", *C, "--epochs", 2, "--validation-fraction", 0],
        ["cache/graspnet-kinect/classic+handcrafted/heads-cpu.pt"],
    ),
    "evaluate": (
        ["evaluate", "graspnet", *C, "--split", "train", "--heads", "WS/cache/graspnet-kinect/classic+handcrafted/heads-cpu.pt"],
        ["cache/graspnet-kinect/classic+handcrafted/results"],
    ),
    "support add": (
        ["support", "add", "mug", f"WS/ds/{FRAME}/rgb/0000.png", "--mask", "WS/mask.png", "--supports-dir", "WS/supports"],
        ["supports"],
    ),
}

class Result:
    def __init__(self, returncode: int, events: int) -> None:
        self.returncode, self.events = returncode, events


def run_killable(ws: Path, args: list, kill_at: int = -1) -> Result:
    """Run sgcli in a forked child (no re-import: fast) that counts write events and SIGKILLs
    itself at the ``kill_at``-th; the child reports its count through a pipe when it finishes."""
    import os
    import pathlib
    import signal

    import cv2

    argv = ["--quiet", *[str(a).replace("WS", str(ws)) for a in args]]
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        code = 1
        try:
            os.close(read_end)
            count = [0]

            def counted(owner, name):
                original = getattr(owner, name)

                def wrapper(*a, **k):
                    count[0] += 1
                    if count[0] == kill_at:
                        os.kill(os.getpid(), signal.SIGKILL)
                    return original(*a, **k)

                setattr(owner, name, wrapper)

            for owner, name in [
                (h5py.Dataset, "__setitem__"), (h5py.Group, "create_dataset"), (os, "replace"),
                (torch, "save"), (cv2, "imwrite"), (pathlib.Path, "write_text"),
            ]:  # fmt: skip
                counted(owner, name)
            try:
                app(argv, standalone_mode=False)
                code = 0
            except SystemExit as exc:
                code = int(exc.code or 0)
            os.write(write_end, str(count[0]).encode())
        finally:
            os._exit(code)
    os.close(write_end)
    with os.fdopen(read_end) as pipe:
        events = pipe.read()
    _, status = os.waitpid(pid, 0)
    returncode = -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
    return Result(returncode, int(events) if events else -1)


@pytest.fixture(scope="module")
def workspace(tmp_path_factory, reproducible_torch) -> Path:
    """Synthetic dataset, candidates, episodes, 1-epoch heads: each stage's inputs (built in-process)."""
    import cv2

    ws = tmp_path_factory.mktemp("kill")
    runner = CliRunner()
    steps = [
        ["synth", "WS/ds", "--scenes", 4, "--frames", 2, "--classes", 8, "--size", "96x72", "--seed", 5],
        ["propose", "graspnet", *C],
        ["score", "graspnet", *C, "--split", "train", "-n", 8],
        ["train-heads", "graspnet", *C, "--epochs", 2, "--validation-fraction", 0],
    ]
    for args in steps:
        result = runner.invoke(app, ["--quiet", *[str(a).replace("WS", str(ws)) for a in args]])
        assert result.exit_code == 0, (args, result.output)
    label = cv2.imread(str(ws / "ds" / FRAME / "label" / "0000.png"), -1)
    cv2.imwrite(str(ws / "mask.png"), ((label == label.max()) * 255).astype(np.uint8))
    return ws


def contents(path: Path, ws: Path):
    """A file's contents for comparison, without the run-dependent fields."""
    if path.suffix == ".h5":
        out = {}
        with h5py.File(path, "r") as f:
            out["attrs"] = {k: str(v) for k, v in f.attrs.items() if k != "source_root"}
            # the stat fingerprints (size, modification and change time of each frame's files) are
            # the workspace copy's own: every copy has other change times
            f.visititems(
                lambda name, obj: out.__setitem__(name, _array(obj[()]))
                if isinstance(obj, h5py.Dataset) and name != STAT_COLUMN
                else None
            )
        return out
    if path.suffix == ".pt":
        data = _plain(torch.load(path, weights_only=True))
        if "trained_on" in data:  # the absolute dataset root is run-dependent, as source_root is
            data["trained_on"]["root"] = data["trained_on"]["root"].replace(str(ws.resolve()), "WS")
        for entry in data.get("history", []):
            entry["root"] = str(entry["root"]).replace(str(ws.resolve()), "WS")
        return data
    if path.suffix in (".json", ".jsonl", ".md", ".html"):
        text = path.read_text().replace(str(ws), "WS")
        return re.sub(r'"seconds": [-+0-9.e]+', '"seconds": -', text)
    return path.read_bytes()


def _array(value):
    if isinstance(value, np.ndarray) and value.dtype == object:
        return [bytes(v) if isinstance(v, np.ndarray) else v for v in value.tolist()]
    return np.asarray(value).tolist()


def _plain(value):
    if isinstance(value, torch.Tensor):
        return value.tolist()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def outputs(ws: Path, targets: list[str]) -> dict:
    files = {}
    for target in targets:
        path = ws / target
        for p in [path] if path.is_file() else sorted(q for q in path.rglob("*") if q.is_file()):
            files[str(p.relative_to(ws))] = contents(p, ws)
    return files


def prepare(workspace: Path, folder: Path, stage: str, targets: list[str]) -> Path:
    """A copy of the workspace without what ``stage`` writes (train-heads and score start over)."""
    shutil.copytree(workspace, folder)
    for target in targets:
        path = folder / target
        if stage != "evaluate" or path.name == "results":
            shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
    return folder


@pytest.mark.parametrize("stage", list(STAGES))
def test_killed_stage_resumes_to_the_same_files(workspace, tmp_path, stage):
    args, targets = STAGES[stage]
    reference = prepare(workspace, tmp_path / "reference", stage, targets)
    dry = run_killable(reference, args)
    assert dry.returncode == 0
    events = dry.events
    expected = outputs(reference, targets)
    assert expected
    rng = np.random.default_rng(list(stage.encode()))
    kill_points = sorted(rng.choice(np.arange(1, events + 1), size=min(TRIALS, events), replace=False).tolist())
    resumed_identical = 0
    for k in kill_points:
        ws = prepare(workspace, tmp_path / f"kill-{k}", stage, targets)
        killed = run_killable(ws, args, kill_at=k)
        assert killed.returncode == -9, k  # it really died mid-run
        again = run_killable(ws, args)
        assert again.returncode == 0, k
        got = outputs(ws, targets)
        assert sorted(got) == sorted(expected), k
        for name in expected:
            assert repr(got[name]) == repr(expected[name]), (k, name)  # repr: NaN equals NaN
        leftovers = [p.name for p in ws.rglob("*") if p.name.endswith((".tmp", ".lock", ".partial"))]
        assert not leftovers, (k, leftovers)
        resumed_identical += 1
    assert resumed_identical == len(kill_points) == TRIALS
