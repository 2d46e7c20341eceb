"""The CLI's consoles, global flags and progress bars (the library never prints)."""

from __future__ import annotations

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

console = Console()
err_console = Console(stderr=True)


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


@contextmanager
def progress_bar(description: str) -> Iterator:
    """A callback ``(done, total[, note])`` that drives a bar with rate and ETA (silent with --quiet);
    ``note`` replaces the text after the description (e.g. the current loss)."""
    if state.quiet:
        yield lambda done, total, note=None: None
        return
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TaskProgressColumn(),
        _RateColumn(),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=err_console, transient=False) as bar:
        task = bar.add_task(description, total=None)

        def update(done: int, total: int, note: str | None = None) -> None:
            if note is None:
                bar.update(task, completed=done, total=total)
            else:
                bar.update(task, completed=done, total=total, description=f"{description} {note}")

        yield update


def warn_collapsed(heads_path: Path) -> None:
    """One warning line on stderr when a heads checkpoint marks a collapsed head."""
    from sgcli.grasp.checkpoint import HeadsCheckpoint

    message = HeadsCheckpoint.load(heads_path).warning()
    if message:
        err_console.print(f"warning: {heads_path}: {message}", highlight=False, soft_wrap=True, markup=False)
