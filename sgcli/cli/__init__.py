"""The ``sgcli`` command line: one module per command, parsing and printing only.

Every user-caused failure is an :class:`sgcli.errors.SgcliError`; the group
below turns it into one line on stderr and exit code 2 (``--debug`` shows the
traceback instead).
"""

from __future__ import annotations

import warnings
from typing import Annotated

import typer
from rich.markup import escape
from typer.core import TyperGroup

from sgcli import __version__
from sgcli.cli import (
    cache,
    data,
    evaluate,
    grasp,
    propose,
    score,
    show,
    support,
    synth,
    train_heads,
)
from sgcli.cli._console import err_console, state
from sgcli.errors import SgcliError, SgcliWarning


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """The library's warnings (``sgcli.errors.warn``) as one line on stderr."""
    if issubclass(category, SgcliWarning):
        err_console.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning


class _Group(TyperGroup):
    def invoke(self, ctx):  # noqa: D401 - click hook
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("always", SgcliWarning)
                warnings.showwarning = _show_warning
                return super().invoke(ctx)
        except SgcliError as exc:
            if state.debug:
                raise
            err_console.print(
                f"[bold red]error:[/] {escape(str(exc))}", markup=True, highlight=False, soft_wrap=True
            )
            raise typer.Exit(exc.exit_code) from None
        except MemoryError:
            if state.debug:
                raise
            err_console.print(
                "[bold red]error:[/] out of memory; ask for less at once (fewer episodes with -n, a "
                "smaller --batch-size) or run on a machine with more memory",
                markup=True, highlight=False, soft_wrap=True,
            )  # fmt: skip
            raise typer.Exit(2) from None


app = typer.Typer(
    cls=_Group,
    name="sgcli",
    help="Few-shot semantic grasping: find an object shown in 1-5 pictures in an RGB-D scene and grasp it.",
    rich_markup_mode="rich",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"sgcli {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_version, is_eager=True, help="Print the version and exit."
        ),
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bars.")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of failures.")] = False,
) -> None:
    state.quiet = quiet
    state.debug = debug


app.command("synth")(synth.synth)
app.add_typer(data.app, name="data")
app.command("propose")(propose.propose)
app.command("score")(score.score)
app.command("train-heads")(train_heads.train_heads_command)
app.command("evaluate")(evaluate.evaluate)
app.command("show")(show.show)
app.command("grasp")(grasp.grasp)
app.add_typer(support.app, name="support")
app.add_typer(cache.app, name="cache")


def main() -> None:
    """Console-script entry point."""
    app()
