"""Every shell and Python example of README.md, docs/*.md and docs/experiments/*.md runs as
written after ``make demo`` (issue 17), or is marked as needing what the test cannot have.

The convention the docs follow: examples use the demo's paths as ``make demo`` writes them
(``--root demo/graspnet --cache demo/cache``), and the blocks of one page build on each other,
in order. A block that needs more says so on the line before its fence:

    <!-- needs: real-data -->      GraspNet-1B / OCID-grasp, or your robot's own pictures
    <!-- needs: checkpoints -->    SAM / PMF / DINO weights
    <!-- needs: cluster -->        a SLURM cluster
    <!-- needs: make -->          the Makefile targets themselves (the demo, the whole suite), or
                                  the test suite run from the repository's root
    <!-- needs: minutes -->       a recipe of several CPU minutes (the pictures of the docs, the
                                  ground-truth heatmap ablation of docs/grasp.md): run only by
                                  the opt-in test_the_slow_examples_of_a_page

and ``<!-- file: NAME -->`` before a block saves it as NAME (a split file the next block reads).

The test runs ``make demo`` itself once (the Makefile's own recipe, not a copy of its commands),
made small through the Makefile's variables (``DEMO_SMALL``: fewer and smaller frames, fewer
episodes and epochs), then runs each page's blocks in a copy of what it wrote: bash blocks
through ``bash`` with ``sgcli`` on PATH, Python blocks through the project's interpreter. The
``sgcli`` on PATH (the demo's too) hands its arguments to this test process, which runs them
through the CLI in-process (a Python start with torch per command would take most of the test's
time); exit codes, stdout and stderr go back to bash as a real process would give them.

Blocks marked ``minutes`` run only in :func:`test_the_slow_examples_of_a_page`, with
``SGCLI_DOCS_SLOW=1`` (with the page's other blocks, all in the page's order), e.g.
``SGCLI_DOCS_SLOW=1 .venv/bin/python -m pytest tests/docs -k 'slow and grasp'``.
"""

from __future__ import annotations

import json
import os
import re
import shlex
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

#: README, the user pages and the record of experiments (docs/experiments/, issue 28 item 7)
PAGES = [
    REPO / "README.md",
    *sorted((REPO / "docs").glob("*.md")),
    *sorted((REPO / "docs" / "experiments").glob("*.md")),
]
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

#: the Makefile's variables that make the demo small enough for the suite: ``make demo`` runs its
#: own commands with these sizes (its other options, ``--augment`` among them, as they are)
DEMO_SMALL = {
    "DEMO_SCENES": "8",
    "DEMO_FRAMES": "4",
    "DEMO_CLASSES": "8",
    "DEMO_SIZE": "160x120",
    "DEMO_TRAIN_EPISODES": "8",
    "DEMO_EPISODES": "4",
    "DEMO_EPOCHS": "2",
}
#: what ``make demo`` must not take from this process's environment or an outer ``make test``
_MAKE_ENV = ("MAKEFLAGS", "MFLAGS", "MAKELEVEL", "MAKEOVERRIDES", "DEMO_", "SGCLI_", "GRASPNET_ROOT", "OCID_ROOT")


def make_demo_args(demo_dir: Path, small: bool = True) -> list[str]:
    """``make demo`` with the demo in ``demo_dir``, made small (``DEMO_SMALL``), its ``sgcli`` the
    one on PATH and the virtual environment's install step left out (``STAMP=``)."""
    sizes = [f"{k}={v}" for k, v in DEMO_SMALL.items()] if small else []
    return ["make", "-s", "-C", str(REPO), "demo", "STAMP=", "SGCLI=sgcli", f"DEMO_DIR={demo_dir}", *sizes]


def make_env(bin_dir: Path | None = None) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(_MAKE_ENV)}
    if bin_dir is not None:
        env["PATH"] = f"{bin_dir}{os.pathsep}{env['PATH']}"
    return env


def demo_commands(demo_dir: Path, small: bool = True) -> list[list[str]]:
    """The commands ``make demo`` runs (``make -n``), each split as the shell would."""
    if shutil.which("make") is None:
        pytest.fail("no make on PATH: the docs test runs `make demo` (install make)")
    make, *args = make_demo_args(demo_dir, small)
    result = subprocess.run([make, "-n", *args], env=make_env(), capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    return [shlex.split(line) for line in result.stdout.splitlines() if line.strip()]


def test_the_small_demo_is_make_demo_with_other_sizes(tmp_path):
    """Every variable of ``DEMO_SMALL`` is one the demo's recipe reads (a renamed one would leave
    that part of the demo full size, silently), and only sizes differ from the Makefile's own
    ``make demo``: the same commands, with the same options in the same places."""
    makefile = (REPO / "Makefile").read_text()
    for name in DEMO_SMALL:
        assert re.search(rf"^{name} \?=", makefile, re.M), f"the Makefile has no `{name} ?=` (DEMO_SMALL)"
    small, full = demo_commands(tmp_path), demo_commands(tmp_path, small=False)
    assert len(small) == len(full) >= 5 and all(c[0] == "sgcli" for c in small + full)
    sizes = set(DEMO_SMALL.values())
    changed = set()
    for ours, theirs in zip(small, full):
        assert len(ours) == len(theirs), (ours, theirs)
        for a, b in zip(ours, theirs):
            assert a == b or a in sizes, (ours, theirs)
            if a != b:
                changed.add(a)
    assert changed == sizes, f"DEMO_SMALL values that change no command: {sorted(sizes - changed)}"


@pytest.fixture(scope="module")
def demo(tmp_path_factory, one_thread, sgcli_on_path):
    """A working folder holding demo/: what ``make demo`` writes, run by make itself (its recipe,
    with ``DEMO_SMALL``'s sizes), its sgcli the in-process one on PATH."""
    work = tmp_path_factory.mktemp("demo")
    demo_commands(work / "demo")  # make is there and the recipe is readable
    result = subprocess.run(
        make_demo_args(work / "demo"), env=make_env(sgcli_on_path), capture_output=True, text=True, timeout=900
    )
    assert result.returncode == 0, f"make demo failed\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"
    assert (work / "demo/cache/graspnet-kinect/classic+handcrafted/heads-cpu.pt").is_file()
    return work


RUNNABLE = [(page, [b for b in blocks(page) if b.lang in RUN and b.needs is None]) for page in PAGES]
#: pages with blocks that take minutes: run by the opt-in test only
SLOW = [(page, [b for b in blocks(page) if b.lang in RUN and b.needs == "minutes"]) for page in PAGES]
SLOW = [(page, slow) for page, slow in SLOW if slow]
SLOW_ENV = "SGCLI_DOCS_SLOW"
RAN: list[str] = []


def run_bash(block: Block, cwd: Path, bin_dir: Path, timeout: float = 600) -> None:
    script = cwd / ".block.sh"
    # ERR trap: every failing command is named, not only the last one (bash runs on past it).
    script.write_text("trap 'echo \"docs-test: exit $? from: $BASH_COMMAND\" >&2' ERR\n" + block.text)
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SGCLI_", "GRASPNET_ROOT", "OCID_ROOT"))}
    env["PATH"] = f"{bin_dir}{os.pathsep}{env['PATH']}"
    result = subprocess.run(["bash", str(script)], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    failed = [line for line in result.stderr.splitlines() if line.startswith("docs-test: exit ")]
    allowed = [f for f in failed if f.startswith(f"docs-test: exit {GRASP_NOT_FOUND} from: sgcli grasp ")]
    detail = f"{block.name}\n--- stdout\n{result.stdout[-3000:]}\n--- stderr\n{result.stderr[-3000:]}"
    assert result.returncode == 0 and failed == allowed, detail
    assert "Traceback" not in result.stderr, detail


def run_python(block: Block, cwd: Path, timeout: float = 600) -> None:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SGCLI_", "GRASPNET_ROOT", "OCID_ROOT"))}
    env["PYTHONPATH"] = str(REPO)
    env["OMP_NUM_THREADS"] = "1"
    result = subprocess.run([sys.executable, "-c", block.text], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert result.returncode == 0, f"{block.name}\n--- stdout\n{result.stdout[-3000:]}\n--- stderr\n{result.stderr[-3000:]}"


def run_page(page: Path, demo: Path, bin_dir: Path, work: Path, slow: bool = False) -> int:
    """Run a page's blocks in order in a copy of the demo (with ``slow``, the ``minutes`` ones
    too); the number run."""
    shutil.copytree(demo, work)  # each page starts from the demo as `make demo` left it
    ran = 0
    for block in blocks(page):
        if block.file is not None:
            (work / block.file).write_text(block.text)
        if block.lang not in RUN or block.needs not in ((None, "minutes") if slow else (None,)):
            continue
        started = time.perf_counter()
        timeout = 3600 if block.needs == "minutes" else 600
        if RUN[block.lang] == "bash":
            run_bash(block, work, bin_dir, timeout)
        else:
            run_python(block, work, timeout)
        RAN.append(block.name)
        ran += 1
        print(f"\n{block.name}: {time.perf_counter() - started:.1f} s")
    print(f"\n{page.relative_to(REPO)}: {ran} example(s) run")
    return ran


@pytest.mark.parametrize("page, runnable", RUNNABLE, ids=[str(p.relative_to(REPO)) for p, _ in RUNNABLE])
def test_the_examples_of_a_page_run_after_make_demo(page, runnable, demo, sgcli_on_path, tmp_path):
    if runnable:
        assert run_page(page, demo, sgcli_on_path, tmp_path / "work") == len(runnable)


@pytest.mark.skipif(os.environ.get(SLOW_ENV) != "1", reason=f"blocks that take minutes: {SLOW_ENV}=1 runs them")
@pytest.mark.parametrize("page, slow", SLOW, ids=[str(p.relative_to(REPO)) for p, _ in SLOW])
def test_the_slow_examples_of_a_page(page, slow, demo, sgcli_on_path, tmp_path):
    """The page's ``minutes`` blocks, in the page's order among its other blocks (opt-in)."""
    runnable = dict(RUNNABLE)[page]
    assert run_page(page, demo, sgcli_on_path, tmp_path / "work", slow=True) == len(runnable) + len(slow)


def test_the_slow_examples_are_marked_and_known():
    """The block of docs/grasp.md that trains on ground-truth heatmaps for 10 epochs (16-21
    minutes after the real `make demo`, issue 28) is marked ``minutes``, so the opt-in test runs it."""
    grasp = REPO / "docs/grasp.md"
    gt = [b for b in blocks(grasp) if "--heatmap gt" in b.text and b.lang in RUN]
    assert gt and all(b.needs == "minutes" for b in gt), [b.name for b in gt]
    assert grasp in dict(SLOW)


def test_the_docs_have_runnable_examples():
    runnable = sum(len(r) for _, r in RUNNABLE)
    marked = sum(1 for page in PAGES for b in blocks(page) if b.lang in RUN and b.needs is not None)
    print(f"\n{runnable} runnable doc examples, {marked} marked as needing more")
    assert runnable >= 9  # what the docs hold now: marking a block must not be the way to pass
