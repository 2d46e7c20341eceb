"""Every shell and Python example of README.md and docs/*.md runs as written after ``make demo``
(issue 17), or is marked as needing what the test cannot have.

The convention the docs follow: examples use the demo's paths as ``make demo`` writes them
(``--root demo/graspnet --cache demo/cache``), and the blocks of one page build on each other,
in order. A block that needs more says so on the line before its fence:

    <!-- needs: real-data -->      GraspNet-1B / OCID-grasp, or your robot's own pictures
    <!-- needs: checkpoints -->    SAM / PMF / DINO weights
    <!-- needs: cluster -->        a SLURM cluster
    <!-- needs: make -->          the Makefile targets themselves (the demo, the whole suite)
    <!-- needs: minutes -->       a recipe of several CPU minutes (the pictures of the docs)

and ``<!-- file: NAME -->`` before a block saves it as NAME (a split file the next block reads).

The test builds a small demo (``sgcli synth`` + the stages ``make demo`` runs, fewer episodes)
once, then runs each page's blocks in a copy of it: bash blocks through ``bash`` with ``sgcli``
on PATH, Python blocks through the project's interpreter. The ``sgcli`` on PATH hands its
arguments to this test process, which runs them through the CLI in-process (a Python start with
torch per command would take most of the test's time); exit codes, stdout and stderr go back
to bash as a real process would give them.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socketserver
import stat
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.cli._console import console, err_console, state
from tests.conftest import REPO

PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
RUN = {"bash": "bash", "sh": "bash", "shell": "bash", "console": "bash", "python": "python", "py": "python"}
NOT_RUN = {"json", "text", "toml", "yaml", "ini", "html", "markdown", "md"}  # data and output, not code
NEEDS = {"real-data", "checkpoints", "cluster", "make", "minutes"}
MARK = re.compile(r"^<!--\s*(needs|file):\s*(\S+)\s*-->$")
#: the exit code `sgcli grasp` documents for "not found" (docs/api.md): an outcome, not a failure
GRASP_NOT_FOUND = 3


@dataclass
class Block:
    page: Path
    line: int
    lang: str
    text: str
    needs: str | None = None
    file: str | None = None

    @property
    def name(self) -> str:
        return f"{self.page.relative_to(REPO)}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The fenced blocks of a page, with the marker on the line before each."""
    found, lines = [], page.read_text().splitlines()
    i = 0
    while i < len(lines):
        fence = re.match(r"^(```+)\s*(\S*)", lines[i])
        if not fence:
            i += 1
            continue
        start, ticks, lang = i, fence.group(1), fence.group(2).lower()
        end = next(j for j in range(i + 1, len(lines)) if lines[j].strip() == ticks)
        before = next((lines[j].strip() for j in range(start - 1, -1, -1) if lines[j].strip()), "")
        mark = MARK.match(before)
        block = Block(page, start + 1, lang, "\n".join(lines[start + 1 : end]) + "\n")
        if mark and mark.group(1) == "needs":
            block.needs = mark.group(2)
        elif mark:
            block.file = mark.group(2)
        found.append(block)
        i = end + 1
    return found


def test_every_block_says_what_it_is():
    """An info string on every fence (so no shell block escapes the test), a known one, and a
    known marker on every block that is not run."""
    for page in PAGES:
        for b in blocks(page):
            assert b.lang, f"{b.name}: give the block an info string (bash, python, json, text)"
            assert b.lang in RUN or b.lang in NOT_RUN, f"{b.name}: unknown info string {b.lang!r}"
            assert b.needs is None or b.needs in NEEDS, f"{b.name}: needs one of {sorted(NEEDS)}"


# ---- the sgcli that bash calls: its argv comes here over a Unix socket -------------------------

runner = CliRunner()


class _Handler(socketserver.StreamRequestHandler):
    def handle(self) -> None:
        request = json.loads(self.rfile.readline())
        before = os.getcwd()
        os.chdir(request["cwd"])
        try:
            state.quiet = state.debug = False  # the callbacks set the process-wide flags
            result = runner.invoke(app, request["argv"], env=request["env"], prog_name="sgcli")
            code = result.exit_code
            if result.exception is not None and not isinstance(result.exception, SystemExit):
                code = 1  # a traceback: the docs test fails on it
                err = f"{result.stderr}\nTraceback: {result.exception!r}\n"
            else:
                err = result.stderr
            reply = {"stdout": result.stdout, "stderr": err, "code": code}
        finally:
            os.chdir(before)
        self.wfile.write(json.dumps(reply).encode() + b"\n")


SHIM = """#!{python}
import json, os, socket, sys
ENV = ("SGCLI_", "GRASPNET_ROOT", "OCID_ROOT", "COLUMNS")
request = {{"argv": sys.argv[1:], "cwd": os.getcwd(),
            "env": {{k: v for k, v in os.environ.items() if k.startswith(ENV)}}}}
with socket.socket(socket.AF_UNIX) as s:
    s.connect({address!r})
    s.sendall(json.dumps(request).encode() + b"\\n")
    reply = json.loads(s.makefile().readline())
sys.stdout.write(reply["stdout"]); sys.stderr.write(reply["stderr"])
sys.exit(reply["code"])
"""


@pytest.fixture(scope="module")
def sgcli_on_path(tmp_path_factory):
    """A folder whose ``sgcli`` runs the CLI in this process (served one command at a time)."""
    folder = tmp_path_factory.mktemp("bin")
    address = str(folder / "sgcli.sock")
    server = socketserver.UnixStreamServer(address, _Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    shim = folder / "sgcli"
    # The system interpreter starts in milliseconds (no torch): it only forwards the arguments.
    client = shutil.which("python3", path="/usr/bin:/bin") or sys.executable
    shim.write_text(SHIM.format(python=client, address=address))
    shim.chmod(shim.stat().st_mode | stat.S_IEXEC)
    widths = console.width, err_console.width
    console.width = err_console.width = 100
    yield folder
    console.width, err_console.width = widths
    server.shutdown()
    server.server_close()


# ---- the demo, as `make demo` leaves it (smaller) -----------------------------------------------


def cli(*args) -> None:
    state.quiet = state.debug = False
    result = runner.invoke(app, ["--quiet", *[str(a) for a in args]])
    assert result.exit_code == 0, (args, result.output)


@pytest.fixture(scope="module")
def demo(tmp_path_factory, one_thread):
    """A working folder holding demo/graspnet and demo/cache: what the examples read of what
    `make demo` writes (its dataset's layout and its heads, at 10 epochs), with smaller frames
    and fewer episodes; the other files of the demo are written by the examples that read them."""
    work = tmp_path_factory.mktemp("demo")
    demo = ["--root", work / "demo/graspnet", "--cache", work / "demo/cache"]
    cli("synth", work / "demo/graspnet", "--scenes", 8, "--frames", 4, "--classes", 8, "--size", "160x120", "--seed", 0)
    cli("propose", "graspnet", *demo)
    cli("score", "graspnet", *demo, "--split", "train", "--shots", 1, "--episodes", 8)
    for fold in range(4):
        cli("score", "graspnet", *demo, "--split", "10i", "--fold", fold, "--shots", 1, "--episodes", 4)
    cli("train-heads", "graspnet", *demo, "--preset", "cpu", "--epochs", 10)
    return work


RUNNABLE = [(page, [b for b in blocks(page) if b.lang in RUN and b.needs is None]) for page in PAGES]
RAN: list[str] = []


def run_bash(block: Block, cwd: Path, bin_dir: Path) -> None:
    script = cwd / ".block.sh"
    # ERR trap: every failing command is named, not only the last one (bash runs on past it).
    script.write_text("trap 'echo \"docs-test: exit $? from: $BASH_COMMAND\" >&2' ERR\n" + block.text)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SGCLI_", "GRASPNET_ROOT", "OCID_ROOT"))}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env['PATH']}"
    result = subprocess.run(["bash", str(script)], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    failed = [line for line in result.stderr.splitlines() if line.startswith("docs-test: exit ")]
    allowed = [f for f in failed if f.startswith(f"docs-test: exit {GRASP_NOT_FOUND} from: sgcli grasp ")]
    detail = f"{block.name}\n--- stdout\n{result.stdout[-3000:]}\n--- stderr\n{result.stderr[-3000:]}"
    assert result.returncode == 0 and failed == allowed, detail
    assert "Traceback" not in result.stderr, detail


def run_python(block: Block, cwd: Path) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SGCLI_", "GRASPNET_ROOT", "OCID_ROOT"))}
    env["PYTHONPATH"] = str(REPO)
    env["OMP_NUM_THREADS"] = "1"
    result = subprocess.run([sys.executable, "-c", block.text], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, f"{block.name}\n--- stdout\n{result.stdout[-3000:]}\n--- stderr\n{result.stderr[-3000:]}"


@pytest.mark.parametrize("page, runnable", RUNNABLE, ids=[str(p.relative_to(REPO)) for p, _ in RUNNABLE])
def test_the_examples_of_a_page_run_after_make_demo(page, runnable, demo, sgcli_on_path, tmp_path):
    if not runnable:
        return
    work = tmp_path / "work"
    shutil.copytree(demo, work)  # each page starts from the demo as `make demo` left it
    every = blocks(page)
    for block in every:
        if block.file is not None:
            (work / block.file).write_text(block.text)
        if block.lang not in RUN or block.needs is not None:
            continue
        started = time.perf_counter()
        if RUN[block.lang] == "bash":
            run_bash(block, work, sgcli_on_path)
        else:
            run_python(block, work)
        RAN.append(block.name)
        print(f"\n{block.name}: {time.perf_counter() - started:.1f} s")
    print(f"\n{page.relative_to(REPO)}: {len(runnable)} example(s) run")


def test_the_docs_have_runnable_examples():
    runnable = sum(len(r) for _, r in RUNNABLE)
    marked = sum(1 for page in PAGES for b in blocks(page) if b.lang in RUN and b.needs is not None)
    print(f"\n{runnable} runnable doc examples, {marked} marked as needing more")
    assert runnable >= 9  # what the docs hold now: marking a block must not be the way to pass
