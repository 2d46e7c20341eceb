"""Cost as the work grows: propose / score / evaluate against frames and episodes.

Each step is one ``sgcli`` command in a fresh process, on the synthetic
default (``sgcli synth``, 320x240, the classic segmentator, the handcrafted
embedder, split 10i fold 0). For each it prints the CPU seconds
(user + system of the process, ``os.wait4``), the wall seconds and the
process's peak RSS, and the CPU seconds per frame or per 1000 episodes: linear
growth shows as a flat per-unit column (the CPU seconds of the command's bare
start-up, ``sgcli <command> --help``, taken off first), and a run's length should not move its
peak memory beyond the data it holds.

- frames axis (8, 32, 128, 512 frames): ``propose`` over every frame, then
  ``score`` and ``evaluate`` of ``--episodes-at-frames`` episodes;
- episodes axis (1k, 10k, 100k episodes) on the ``--frames-at-episodes``
  dataset: ``score -n N`` and ``evaluate``.

    .venv/bin/python benchmarks/bench_scaling.py --quick   # 8, 32 frames; 1k, 10k episodes
    .venv/bin/python benchmarks/bench_scaling.py           # the full grid (long on a CPU)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SPLIT = ["--split", "10i", "--fold", "0"]


def sgcli(*args) -> tuple[float, float, float]:
    """(CPU seconds, wall seconds, peak RSS in MB) of ``python -m sgcli --quiet ARGS``."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    with tempfile.TemporaryFile() as err:
        start = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "sgcli", "--quiet", *map(str, args)],
            stdout=subprocess.DEVNULL, stderr=err, env=env, cwd=REPO,
        )  # fmt: skip
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            err.seek(0)
            message = err.read().decode(errors="replace").strip().splitlines()
            raise SystemExit(f"sgcli {' '.join(map(str, args))}: exit {proc.returncode}: {message[-1:]}")
    return usage.ru_utime + usage.ru_stime, wall, usage.ru_maxrss / 1024


def dataset(work: Path, frames: int) -> tuple[Path, Path]:
    """A synthetic GraspNet-layout dataset of ``frames`` frames and its cache folder, proposed."""
    root, cache = work / f"graspnet-{frames}", work / f"cache-{frames}"
    if not root.exists():
        scenes = max(4, frames // 16)
        sgcli("synth", root, "--scenes", scenes, "--frames", frames // scenes, "--seed", 0)
    return root, cache


def row(stage: str, frames: int, episodes: int | None, measured, per: str, units: float, startup: float) -> None:
    cpu, wall, peak = measured
    n = "" if episodes is None else f"{episodes:>7d}"
    print(
        f"{stage:9s} {frames:6d} {n:>8s} {cpu:9.1f} {wall:9.1f} {peak:9.0f}   "
        f"{(cpu - startup) / units:8.3f} {per}",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="only 8 and 32 frames, 1k and 10k episodes")
    parser.add_argument("--frames", type=lambda s: [int(v) for v in s.split(",")], default=None)
    parser.add_argument("--episodes", type=lambda s: [int(v) for v in s.split(",")], default=None)
    parser.add_argument("--episodes-at-frames", type=int, default=1000)
    parser.add_argument("--frames-at-episodes", type=int, default=32)
    parser.add_argument("--work", type=Path, default=None, help="folder for the datasets (default: a temporary one)")
    args = parser.parse_args()
    frames_axis = args.frames or ([8, 32] if args.quick else [8, 32, 128, 512])
    episodes_axis = args.episodes or ([1000, 10000] if args.quick else [1000, 10000, 100000])

    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        startup = {stage: sgcli(stage, "--help")[0] for stage in ("propose", "score", "evaluate")}
        print("start-up, CPU s: " + ", ".join(f"sgcli {k} --help {v:.1f}" for k, v in startup.items()))
        print(f"{'stage':9s} {'frames':>6s} {'episodes':>8s} {'CPU s':>9s} {'wall s':>9s} {'peak MB':>9s}   per unit, beyond start-up")
        for frames in frames_axis:
            root, cache = dataset(work, frames)
            common = ["graspnet", "--root", root, "--cache", cache]
            row("propose", frames, None, sgcli("propose", *common), "CPU s / frame", frames, startup["propose"])
            n = args.episodes_at_frames
            row("score", frames, n, sgcli("score", *common, *SPLIT, "-n", n), "CPU s / 1k episodes", n / 1000, startup["score"])
            out = work / f"results-{frames}-{n}"
            row("evaluate", frames, n, sgcli("evaluate", *common, *SPLIT, "--out", out), "CPU s / 1k episodes", n / 1000, startup["evaluate"])
        frames = args.frames_at_episodes
        root, cache = dataset(work, frames)
        common = ["graspnet", "--root", root, "--cache", cache]
        if not (cache / "graspnet-kinect").exists():
            sgcli("propose", *common)
        for n in episodes_axis:
            row("score", frames, n, sgcli("score", *common, *SPLIT, "-n", n), "CPU s / 1k episodes", n / 1000, startup["score"])
            out = work / f"results-{frames}-{n}"
            row("evaluate", frames, n, sgcli("evaluate", *common, *SPLIT, "--out", out), "CPU s / 1k episodes", n / 1000, startup["evaluate"])


if __name__ == "__main__":
    main()
