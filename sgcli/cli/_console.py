"""The CLI's consoles, global flags and progress bars (the library never prints)."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TaskProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text

from sgcli.errors import ConfigError

console = Console(soft_wrap=True)  # a log keeps each line whole; tables still fit the width
err_console = Console(stderr=True, soft_wrap=True)


@dataclass
class _State:
    quiet: bool = False
    debug: bool = False


state = _State()


class _RateColumn(ProgressColumn):
    """Items per second."""

    def render(self, task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("  -- it/s" if speed is None else f"{speed:6.1f} it/s")


#: environment variables of the plain progress lines (stderr not a terminal): a line every
#: this many seconds, and whenever another this-many percent of the work is done
PROGRESS_SECONDS_ENV = "SGCLI_PROGRESS_SECONDS"
PROGRESS_PERCENT_ENV = "SGCLI_PROGRESS_PERCENT"
DEFAULT_PROGRESS_SECONDS = 10.0
DEFAULT_PROGRESS_PERCENT = 10.0
#: a pass that may well be quick (indexing labels a cache mostly holds) shows its progress only
#: once it has taken this long: 18 frames indexed in 0.04 s need no ten lines
QUICK_PASS_SECONDS = 1.0


def _positive_env(name: str, default: float) -> float:
    text = os.environ.get(name)
    if text is None or not text.strip():
        return default
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0:
        raise ConfigError(f"{name}={text!r}: a positive number, e.g. {default:g}; or unset it")
    return value


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class _Pass:
    """Rate and ETA of one pass over ``total`` items, from its start (a resumed run starts
    part-way: the items done before do not count towards the rate)."""

    def __init__(self, first_done: int, total: int, start: float) -> None:
        self.total, self.first_done, self.start = total, first_done, start

    def rate(self, done: int, now: float) -> float | None:
        elapsed = now - self.start
        return (done - self.first_done) / elapsed if elapsed > 0 and done > self.first_done else None

    def line(self, description: str, done: int, now: float) -> str:
        rate = self.rate(done, now)
        speed = "-- it/s" if rate is None else f"{rate:.2f} it/s"
        eta = "--" if rate is None else _clock((self.total - done) / rate)
        percent = 100 * done / self.total
        return f"{description}: {done}/{self.total} ({percent:.0f}%), {speed}, elapsed {_clock(now - self.start)}, ETA {eta}"


class _Lines:
    """Plain progress lines on stderr for logs, CI and cluster jobs (no terminal to draw in):
    one every ``seconds`` and whenever another ``percent`` of the pass is done, and one at its end.

    A pass starts when the command opens the progress (or where the previous pass ended: evaluate
    makes one per fold and shot count), one item before its first report, so that a resumed
    run's rate counts only its own work. Nothing is printed in the first ``delay`` seconds
    after the progress opens (a pass done by then shows no line at all)."""

    def __init__(
        self, description: str, seconds: float, percent: float, clock=time.monotonic, delay: float = 0.0
    ) -> None:
        self.description, self.seconds, self.percent, self.clock = description, seconds, percent, clock
        self.current: _Pass | None = None
        self.last_time = self.opened = clock()
        self.delay = delay

    def __call__(self, done: int, total: int, note: str | None = None) -> None:
        if total <= 0:
            return  # no work: no line
        now = self.clock()
        if self.current is None or total != self.current.total or done < self.last_done:
            first = max(done - 1, 0)
            self.current = _Pass(first, total, self.last_time)
            self.last_line, self.last_step, self.last_done = self.last_time, self._step(first, total), first
        step = self._step(done, total)
        due = done >= total > self.last_done or step > self.last_step or now - self.last_line >= self.seconds
        self.last_done, self.last_time = done, now
        if not due or now - self.opened < self.delay:
            return
        self.last_line, self.last_step = now, step
        label = self.description if note is None else f"{self.description} {note}"
        err_console.print(self.current.line(label, done, now), markup=False, highlight=False, soft_wrap=True)

    def _step(self, done: int, total: int) -> int:
        return int(100 * done / total // self.percent)


class _Bar:
    """A rich bar with rate and ETA, opened at the first report of some work (so none is drawn
    before the inputs are checked, nor for no work) made ``delay`` seconds or more after the
    progress opens."""

    def __init__(self, description: str, delay: float = 0.0, clock=time.monotonic) -> None:
        self.description = description
        self.bar: Progress | None = None
        self.task = None
        self.last_done = 0
        self.delay, self.clock, self.opened = delay, clock, clock()

    def __call__(self, done: int, total: int, note: str | None = None) -> None:
        if total <= 0:
            return
        if self.bar is None and self.clock() - self.opened < self.delay:
            self.last_done = done
            return
        description = self.description if note is None else f"{self.description} {note}"
        if self.bar is None:
            self.bar = Progress(*_COLUMNS, console=err_console, transient=False)
            self.bar.start()
            # completed=done: what a resumed run did before is not counted as this run's rate
            self.task = self.bar.add_task(description, total=total, completed=done)
        elif done < self.last_done:  # a new pass: its own rate and ETA
            self.bar.reset(self.task, total=total, completed=done, description=description)
        else:
            self.bar.update(self.task, completed=done, total=total, description=description)
        self.last_done = done

    def close(self) -> None:
        if self.bar is not None:
            self.bar.stop()


_COLUMNS = (
    TextColumn("{task.description}"),
    BarColumn(),
    MofNCompleteColumn(),
    TaskProgressColumn(),
    _RateColumn(),
    TimeElapsedColumn(),
    TextColumn("ETA"),
    TimeRemainingColumn(),
)


@contextmanager
def progress_bar(description: str, delay: float = 0.0) -> Iterator:
    """A callback ``(done, total[, note])`` for the library's long loops; ``note`` replaces the
    text after the description (e.g. the current loss). ``delay``: show nothing until the work
    has taken this many seconds (``QUICK_PASS_SECONDS`` for a pass that is often quick).

    In a terminal, a rich bar with rate and ETA; elsewhere (a log file, CI, a cluster job) plain
    lines on stderr with the stage, done/total, rate, elapsed time and ETA, every
    ``SGCLI_PROGRESS_SECONDS`` (default 10) and every ``SGCLI_PROGRESS_PERCENT`` (default 10) of
    the work; nothing with --quiet. Nothing is shown until the first report of some work.
    """
    if state.quiet:
        yield lambda done, total, note=None: None
        return
    if not err_console.is_terminal:
        yield _Lines(
            description,
            _positive_env(PROGRESS_SECONDS_ENV, DEFAULT_PROGRESS_SECONDS),
            _positive_env(PROGRESS_PERCENT_ENV, DEFAULT_PROGRESS_PERCENT),
            delay=delay,
        )
        return
    bar = _Bar(description, delay)
    try:
        yield bar
    finally:
        bar.close()


def warn_collapsed(heads_path: Path) -> None:
    """One warning line on stderr when a heads checkpoint marks a collapsed head."""
    from sgcli.grasp.checkpoint import HeadsCheckpoint

    message = HeadsCheckpoint.load(heads_path).warning()
    if message:
        err_console.print(f"warning: {heads_path}: {message}", highlight=False, soft_wrap=True, markup=False)
