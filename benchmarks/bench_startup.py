"""Start-up cost of each command ``make demo`` calls: CPU seconds and peak RSS of ``--help``.

``sgcli <command> --help`` parses the command line and returns before any
work, so its cost is what every call of the command pays before doing
anything: the interpreter, sgcli's CLI and whatever the command imports at
start-up. Each is run ``--repeat`` times in a fresh process (median CPU
seconds, user + system from ``os.wait4``; largest peak RSS). ``python -c
pass`` is the floor, and a final column says whether torch was imported
(``-X importtime``).

    .venv/bin/python benchmarks/bench_startup.py
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the commands of `make demo` (Makefile), in its order, and the bare CLI
COMMANDS = (
    [],
    ["synth"],
    ["propose"],
    ["score"],
    ["train-heads"],
    ["evaluate"],
    ["data", "info"],
    ["cache", "ls"],
)


def run(argv: list[str]) -> tuple[float, float, str]:
    """(CPU seconds, peak RSS MB, stderr) of one process."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, cwd=REPO)
    err = proc.stderr.read().decode(errors="replace")
    _, status, usage = os.wait4(proc.pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(argv)}: exit {os.waitstatus_to_exitcode(status)}: {err[-300:]}")
    return usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1024, err


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    rows = [("python -c pass", [sys.executable, "-c", "pass"])]
    rows += [(" ".join(["sgcli", *c, "--help"]), [sys.executable, "-m", "sgcli", *c, "--help"]) for c in COMMANDS]
    print(f"{'command':28s} {'CPU s':>7s} {'peak MB':>8s}  torch imported")
    for name, argv in rows:
        cpu, peak = [], []
        for _ in range(args.repeat):
            seconds, rss, _ = run(argv)
            cpu.append(seconds)
            peak.append(rss)
        _, _, trace = run([argv[0], "-X", "importtime", *argv[1:]])
        torch = any(line.split("|")[-1].strip() == "torch" for line in trace.splitlines())
        print(f"{name:28s} {statistics.median(cpu):7.2f} {max(peak):8.0f}  {'yes' if torch else 'no'}", flush=True)


if __name__ == "__main__":
    main()
