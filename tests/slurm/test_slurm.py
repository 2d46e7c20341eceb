"""The demo pipeline on a real SLURM cluster (localhost) gives the files a local run gives.

Three runs of a small demo, at the same time: the target's commands run one after another
here (what ``make demo`` runs, tests/cluster/test_targets.py checks), ``sgcli slurm submit``
on the cluster, and a second submission in which one propose task is cancelled mid-way
(``scancel``: it stays unfinished until ``sgcli slurm resume``) and another is requeued
mid-way (``scontrol requeue``, what preemption does: SLURM runs it again by itself). Each
run has its own working folder with the same relative ``DEMO_DIR``, so the paths recorded
in the results are the same.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import scipy.io
import torch

from sgcli.cluster.targets import build_target
from sgcli.store.atomic import partial_path
from sgcli.store.candidates import CandidateStore
from sgcli.store.layout import CacheLayout
from sgcli.store.sources import STAT_COLUMN

REPO = Path(__file__).resolve().parents[2]
SHARDS = 4
# 128 frames (32 a shard: a shard writes its first chunk after 16), small images, few episodes, one
# epoch: minutes, not the demo's quarter hour
FRAMES_PER_SHARD = 32
SMALL = {"DEMO_DIR": "demo", "DEMO_SCENES": "8", "DEMO_FRAMES": "16", "DEMO_CLASSES": "8", "DEMO_SIZE": "160x120",
         "DEMO_EPISODES": "5", "DEMO_TRAIN_EPISODES": "120", "DEMO_EPOCHS": "1"}  # fmt: skip
TIMEOUT = 1200  # seconds a run may take on a loaded 2-core machine


def env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO), "OMP_NUM_THREADS": "1"}


def sgcli(*args: str, cwd: Path, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run([sys.executable, "-m", "sgcli", *args], cwd=cwd, env=env(), capture_output=True, text=True)
    if check and result.returncode != 0:
        raise AssertionError(f"sgcli {shlex.join(args)} exited {result.returncode}:\n{result.stdout}\n{result.stderr}")
    return result


def submit(workdir: Path) -> dict:
    workdir.mkdir()
    sets = [a for k, v in SMALL.items() for a in ("--set", f"{k}={v}")]
    out = sgcli("slurm", "submit", "demo", *sets, "--shards", str(SHARDS), "--out", "jobs", "--cpus-per-task", "1",
                "--mem", "1G", "--time", "0:30:00", "--time", "propose=0:20:00", "--json", cwd=workdir)  # fmt: skip
    return json.loads(out.stdout)


def candidates_of(workdir: Path, shard: tuple[int, int] | None = None) -> Path:
    return CacheLayout(workdir / "demo" / "cache", "graspnet", "kinect").candidates("classic", shard)


def wait_until(ready, what: str, timeout: float = 600) -> None:
    start = time.monotonic()
    while not ready():
        if time.monotonic() - start > timeout:
            raise AssertionError(f"{what}: not after {timeout} s")
        time.sleep(0.2)


def task_state(job: str) -> str:
    out = subprocess.run(["squeue", "--noheader", "--array", "--states=all", "--jobs", job, "--format=%T"],
                         capture_output=True, text=True).stdout.split()  # fmt: skip
    return out[0] if out else ""


def disrupt_mid_propose(workdir: Path, array_job: str, task: int, action: list[str]) -> None:
    """Once task ``task`` has written its first chunk of frames (16 of its 32), run ``action`` on it."""
    first_chunk = partial_path(candidates_of(workdir, (task, SHARDS))) / "chunk-000001.h5"
    job = f"{array_job}_{task}"
    wait_until(lambda: first_chunk.exists(), f"task {job} writing {first_chunk}")
    subprocess.run([*action, job], check=True, capture_output=True)
    assert not (workdir / "jobs" / "done" / f"propose.{task}").exists(), f"task {task} finished before {action[0]} reached it"


def _equal(x, y) -> bool:
    x, y = np.asarray(x), np.asarray(y)
    if x.dtype == object or y.dtype == object:
        return x.shape == y.shape and all(_equal(u, v) for u, v in zip(x.ravel(), y.ravel()))
    return x.shape == y.shape and np.array_equal(x, y, equal_nan=x.dtype.kind == "f")


def _text(value, workdir: Path) -> str:
    """An attribute as text with the run's folder replaced (the index records the absolute root)."""
    value = value.decode() if isinstance(value, bytes) else value
    return str(value).replace(str(workdir), "<workdir>")


def same_h5(a: Path, b: Path, workdirs: tuple[Path, Path]) -> list[str]:
    diffs = []
    with h5py.File(a, "r") as fa, h5py.File(b, "r") as fb:
        names_a, names_b = [], []
        fa.visit(names_a.append)
        fb.visit(names_b.append)
        if names_a != names_b:
            return [f"{b}: datasets {names_b} != {names_a}"]
        for name in ["", *names_a]:
            attrs_a, attrs_b = (fa[name] if name else fa).attrs, (fb[name] if name else fb).attrs
            for key in set(attrs_a) | set(attrs_b):
                if key not in attrs_a or key not in attrs_b:
                    diffs.append(f"{b}: attr {name}/{key} in one file only")
                elif isinstance(attrs_a[key], (str, bytes)):
                    if _text(attrs_a[key], workdirs[0]) != _text(attrs_b[key], workdirs[1]):
                        diffs.append(f"{b}: attr {name}/{key} differs")
                elif not _equal(attrs_a[key], attrs_b[key]):
                    diffs.append(f"{b}: attr {name}/{key} differs")
            if name == STAT_COLUMN:
                continue  # path, size and mtime of the frame's files: each run generated its own
            if isinstance(fa[name or "/"], h5py.Dataset) and not _equal(fa[name][()], fb[name][()]):
                diffs.append(f"{b}: {name} differs")
    return diffs


def _without_timings(value):
    """JSON without its wall-clock fields (``seconds``: how long a run took, not what it found)."""
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if k != "seconds"}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


def _same_values(x, y) -> bool:
    if isinstance(x, torch.Tensor) or isinstance(y, torch.Tensor):
        return isinstance(x, torch.Tensor) and isinstance(y, torch.Tensor) and torch.equal(x, y)
    if isinstance(x, dict) and isinstance(y, dict):
        return x.keys() == y.keys() and all(_same_values(x[k], y[k]) for k in x)
    if isinstance(x, list | tuple) and isinstance(y, list | tuple):
        return len(x) == len(y) and all(_same_values(u, v) for u, v in zip(x, y))
    return x == y


def same_checkpoint(a: Path, b: Path, workdirs: tuple[Path, Path]) -> list[str]:
    """Heads checkpoints: every field equal, the recorded training roots (``trained_on.root`` and
    each ``history`` entry's, absolute paths in each run's folder) compared with the run's folder
    replaced."""
    ca, cb = (torch.load(p, map_location="cpu", weights_only=True) for p in (a, b))
    for data, workdir in ((ca, workdirs[0]), (cb, workdirs[1])):
        if "root" in data.get("trained_on", {}):
            data["trained_on"]["root"] = _text(data["trained_on"]["root"], workdir)
        for entry in data.get("history", []):
            if entry.get("root"):
                entry["root"] = _text(entry["root"], workdir)
    return [] if _same_values(ca, cb) else [f"{b}: differs from {a}"]


def same_file(a: Path, b: Path, workdirs: tuple[Path, Path]) -> list[str]:
    if a.suffix == ".h5":
        return same_h5(a, b, workdirs)
    if a.suffix == ".pt":
        return same_checkpoint(a, b, workdirs)
    if a.suffix == ".mat":  # scipy writes the time of writing into the header: compare the variables
        va, vb = (scipy.io.loadmat(p) for p in (a, b))
        keys = [k for k in va if not k.startswith("__")]
        same = keys == [k for k in vb if not k.startswith("__")] and all(_equal(va[k], vb[k]) for k in keys)
        return [] if same else [f"{b}: variables differ from {a}"]
    if a.suffix in (".json", ".jsonl"):
        rows_a, rows_b = (
            [json.loads(_text(line, w)) for line in p.read_text().splitlines() if line.strip()] if p.suffix == ".jsonl"
            else [json.loads(_text(p.read_text(), w))]
            for p, w in ((a, workdirs[0]), (b, workdirs[1]))
        )  # fmt: skip
        return [] if _without_timings(rows_a) == _without_timings(rows_b) else [f"{b}: differs from {a}"]
    if a.suffix == ".md":
        same = _text(a.read_text(), workdirs[0]) == _text(b.read_text(), workdirs[1])
        return [] if same else [f"{b}: differs from {a}"]
    return [] if a.read_bytes() == b.read_bytes() else [f"{b}: differs from {a}"]


def same_candidates(local: Path, sharded: Path) -> list[str]:
    """The shard set read as one table equals the unsharded file, column by column."""
    with CandidateStore(local) as a, CandidateStore(sharded) as b:
        if a.keys != b.keys or a.attrs.get("config_hash") != b.attrs.get("config_hash") or not b.complete:
            return [f"{sharded}: frames or configuration differ from {local}"]
        diffs = []
        for name in ("masks/rle", "masks/area", "masks/score", "masks/bbox", "masks/stability", "masks/point", "heatmaps"):
            va, vb = a.read(name), b.read(name)
            if va.dtype == object:
                equal = len(va) == len(vb) and all(bytes(x) == bytes(y) for x, y in zip(va, vb))
            else:
                equal = np.array_equal(va, vb, equal_nan=True)
            if not equal:
                diffs.append(f"{sharded}: {name} differs")
        for key in a.keys:
            if a.plane_rle(key) != b.plane_rle(key):
                diffs.append(f"{sharded}: plane of {key} differs")
        return diffs


def compare_runs(local: Path, other: Path) -> tuple[int, list[str]]:
    """Every file the local run wrote under demo/ against the other run's; (files compared, differences)."""
    base, diffs, compared = local / "demo", [], 0
    candidates = candidates_of(local)
    for path in sorted(p for p in base.rglob("*") if p.is_file()):
        if path.name.endswith(".lock"):
            continue  # the writers' flock files: empty
        twin = other / "demo" / path.relative_to(base)
        compared += 1
        if path == candidates:
            diffs += same_candidates(path, candidates_of(other))
        elif not twin.is_file():
            diffs.append(f"{twin}: missing")
        else:
            diffs += same_file(path, twin, (local, other))
    extra = {p.relative_to(other / "demo") for p in (other / "demo").rglob("*") if p.is_file() and not p.name.endswith(".lock")}
    extra -= {p.relative_to(base) for p in base.rglob("*") if p.is_file()}
    shards = {candidates_of(other, (k, SHARDS)).relative_to(other / "demo") for k in range(SHARDS)}
    diffs += [f"{other / 'demo' / p}: not written by the local run" for p in sorted(extra - shards)]
    return compared, diffs


def test_demo_on_slurm_equals_the_local_run(slurm_cluster, tmp_path):
    started = time.monotonic()
    # the local run, in the background while the cluster works
    local = tmp_path / "local"
    local.mkdir()
    script = "set -e\n" + "\n".join(
        shlex.join([sys.executable, "-m", "sgcli", "--quiet", *c]) for c in build_target("demo", SMALL, environ={}).commands()
    )
    local_run = subprocess.Popen(["bash", "-c", script], cwd=local, env=env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)

    clean, disrupted = tmp_path / "slurm", tmp_path / "slurm-disrupted"
    first = submit(clean)
    second = submit(disrupted)
    assert [j["step"] for j in first["jobs"]] == ["synth", "propose", "score", "train-heads", "evaluate"]
    propose = {j["step"]: j for j in second["jobs"]}["propose"]
    assert propose["array"] == f"0-{SHARDS - 1}" and propose["dependency"] == {j["step"]: j for j in second["jobs"]}["synth"]["id"]
    script_text = (disrupted / "jobs" / "propose.sbatch").read_text()
    for directive in ("--array=0-3", "--cpus-per-task=1", "--mem=1G", "--time=0:20:00", "--requeue", "--open-mode=append"):
        assert f"#SBATCH {directive}" in script_text
    assert "#SBATCH --time=0:30:00" in (disrupted / "jobs" / "score.sbatch").read_text()

    # mid-way through propose: cancel task 1 (stays down), requeue task 2 (runs again by itself)
    disrupt_mid_propose(disrupted, propose["id"], 1, ["scancel"])
    disrupt_mid_propose(disrupted, propose["id"], 2, ["scontrol", "requeue"])
    # SLURM holds a requeued job about two minutes before it may start again: no need to wait here
    wait_until(lambda: task_state(f"{propose['id']}_2") == "PENDING", "the requeued task pending", 60)
    subprocess.run(["scontrol", "update", f"JobId={propose['id']}_2", "StartTime=now"], check=True, capture_output=True)
    stopped = sgcli("slurm", "wait", "jobs", "--timeout", str(TIMEOUT), "--poll", "2", "--json", cwd=disrupted, check=False)
    assert stopped.returncode == 2, stopped.stdout + stopped.stderr
    assert "tasks 1 of step propose stopped without finishing" in stopped.stderr.replace("\n", "")
    steps = {s["name"]: s for s in json.loads(stopped.stdout)["steps"]}
    assert steps["propose"]["unfinished"] == [1] and steps["score"]["state"] == "stopped"
    # the later stages refuse the incomplete shard set, naming the shard that is not there
    refused = sgcli("score", "graspnet", "--root", "demo/graspnet", "--cache", "demo/cache", "--split", "train",
                    "--shots", "1", "--episodes", "5", cwd=disrupted, check=False)  # fmt: skip
    assert refused.returncode == 2 and "shard 1 (partial" in refused.stderr and "of 4 not finished" in refused.stderr
    listing = json.loads(sgcli("cache", "ls", "--cache", "demo/cache", "--json", cwd=disrupted).stdout)
    (shard_set,) = [e for e in listing if e["schema"] == "sgcli.shard-set"]
    assert [s["state"] for s in shard_set["shards"]] == ["complete", "partial", "complete", "complete"]
    kept = shard_set["shards"][1]["frames"]

    resumed = json.loads(sgcli("slurm", "resume", "jobs", "--json", cwd=disrupted).stdout)
    assert [(j["step"], j["array"]) for j in resumed["jobs"]] == [
        ("propose", "1"), ("score", None), ("train-heads", None), ("evaluate", None)
    ]  # fmt: skip
    for folder in (clean, disrupted):
        done = sgcli("slurm", "wait", "jobs", "--timeout", str(TIMEOUT), "--poll", "2", "--json", cwd=folder, check=False)
        assert done.returncode == 0, done.stdout + done.stderr
    assert local_run.wait(TIMEOUT) == 0, local_run.stdout.read()

    # the requeued task ran twice into one log, the second run after what the first had written
    (log2,) = (disrupted / "jobs" / "logs").glob(f"propose-{propose['id']}_2.log")
    text2 = log2.read_text()
    assert text2.count("sgcli slurm: propose task 2") == 2 and "(restart 1)" in text2
    rerun = re.search(r"(\d+) frames\s+\((\d+) new[,)]", text2)  # "(14 new, 18 cached)"
    assert rerun and int(rerun[1]) == FRAMES_PER_SHARD and int(rerun[2]) <= FRAMES_PER_SHARD - 16, text2
    # the cancelled task resubmitted by resume: a new array job of task 1, after the frames kept
    cancelled_log = disrupted / "jobs" / "logs" / f"propose-{propose['id']}_1.log"
    assert "CANCELLED" in cancelled_log.read_text() and not re.search(r"frames\s+\(\d+ new", cancelled_log.read_text())
    resumed_log = (disrupted / "jobs" / "logs" / f"propose-{resumed['jobs'][0]['id']}_1.log").read_text()
    new = re.search(r"(\d+) frames\s+\((\d+) new[,)]", resumed_log)
    assert new and int(new[1]) == FRAMES_PER_SHARD and int(new[2]) == FRAMES_PER_SHARD - kept, resumed_log
    assert kept >= 16  # the first chunk, and what SIGTERM flushed

    for other in (clean, disrupted):
        compared, diffs = compare_runs(local, other)
        assert compared > 40 and not diffs, "\n".join(diffs)
    print(f"SLURM test: {compared} files compared per run, all equal; {kept} frames kept by the cancelled task; "
          f"{time.monotonic() - started:.0f} s")  # fmt: skip
