"""The ``sgcli`` command line: one module per command, parsing and printing only.

Every user-caused failure is an :class:`sgcli.errors.SgcliError`; the group
below turns it into one line on stderr and exit code 2 (``--debug`` shows the
traceback instead).
"""

from __future__ import annotations

import ast
import difflib
import importlib
import warnings
from pathlib import Path
from typing import Annotated

import typer
import typer.core
from rich.markup import escape
from typer.core import TyperCommand

from sgcli import __version__
from sgcli.cli._console import err_console, state
from sgcli.cli._help import HelpCommand, HelpGroup, use_help
from sgcli.errors import SgcliError, SgcliWarning


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """The library's warnings (``sgcli.errors.warn``) as one line on stderr."""
    if issubclass(category, SgcliWarning):
        err_console.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)
    else:
        _default_showwarning(message, category, filename, lineno, file, line)


_default_showwarning = warnings.showwarning

def _usage_errors() -> tuple[type, ...]:
    """click's UsageError as Typer raises it: Typer 0.29 parses with its own copy of click
    (``typer.core._click``), earlier versions with click itself (``typer.core.click``)."""
    modules = [getattr(typer.core, "_click", None), getattr(typer.core, "click", None)]
    return tuple({m.exceptions.UsageError for m in modules if m is not None})


_USAGE_ERRORS = _usage_errors()

#: the commands in the order ``--help`` lists them: name -> (module in sgcli.cli, attribute),
#: the attribute a command function or a ``typer.Typer`` of subcommands. A command's module
#: is imported only when the command runs or shows its own help, so that ``sgcli --help``,
#: ``synth``, ``data`` and ``cache`` start without torch (tests/cli/test_lazy_imports.py).
COMMANDS: dict[str, tuple[str, str]] = {
    "synth": ("synth", "synth"),
    "propose": ("propose", "propose"),
    "score": ("score", "score"),
    "train-heads": ("train_heads", "train_heads_command"),
    "evaluate": ("evaluate", "evaluate"),
    "show": ("show", "show"),
    "grasp": ("grasp", "grasp"),
    "data": ("data", "app"),
    "support": ("support", "app"),
    "cache": ("cache", "app"),
    "slurm": ("slurm", "app"),
}


class _Group(HelpGroup):
    """The top-level group: loads a command's module on first use; one-line errors; the
    help of :mod:`sgcli.cli._help` for it and every command."""

    _listing = False  # formatting the command list: help texts only, nothing imported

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
        except _USAGE_ERRORS as exc:
            # a value of the wrong type (-n 1.5), a missing argument, an unknown option: one line,
            # as every other refusal, not Typer's boxed usage
            if state.debug or not exc.format_message().strip():
                raise  # (no message: a group called bare, whose help click prints)
            where = exc.ctx.command_path if exc.ctx is not None else "sgcli"
            message = " ".join(exc.format_message().split())
            err_console.print(
                f"[bold red]error:[/] {escape(message)} (see `{escape(where)} --help`)",
                markup=True, highlight=False, soft_wrap=True,
            )  # fmt: skip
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

    def list_commands(self, ctx) -> list[str]:
        return [*COMMANDS, *(n for n in self.commands if n not in COMMANDS)]

    def get_command(self, ctx, cmd_name: str):
        if cmd_name in self.commands or cmd_name not in COMMANDS:
            return self.commands.get(cmd_name)
        if self._listing:
            return TyperCommand(cmd_name, help=_help_text(*COMMANDS[cmd_name]))
        self.commands[cmd_name] = _load_command(cmd_name, *COMMANDS[cmd_name])
        return self.commands[cmd_name]

    def resolve_command(self, ctx, args):
        try:
            return super().resolve_command(ctx, args)
        except Exception as exc:  # click's UsageError; Typer suggests only loaded commands
            message = getattr(exc, "message", None)
            if args and isinstance(message, str) and "Did you mean" not in message:
                matches = difflib.get_close_matches(args[0], self.list_commands(ctx))
                if matches:
                    exc.message = f"{message.rstrip('.')}. Did you mean {', '.join(map(repr, matches))}?"
            raise

    def format_help(self, ctx, formatter) -> None:
        self._listing = True
        try:
            return super().format_help(ctx, formatter)
        finally:
            self._listing = False


def _load_command(name: str, module_name: str, attribute: str):
    """The click command of ``sgcli.cli.<module_name>.<attribute>``, named ``name``."""
    target = getattr(importlib.import_module(f"sgcli.cli.{module_name}"), attribute)
    if isinstance(target, typer.Typer):
        command = use_help(typer.main.get_group(target))
    else:
        single = typer.Typer(rich_markup_mode="rich", add_completion=False)
        single.command(name, cls=HelpCommand)(target)
        command = typer.main.get_command(single)
    command.name = name
    return command


def _help_text(module_name: str, attribute: str) -> str:
    """The help a command shows, read from its module's source without importing it:
    the function's docstring, or the ``help=`` of ``attribute = typer.Typer(...)``."""
    source = (Path(__file__).parent / f"{module_name}.py").read_text(encoding="utf-8")
    for node in ast.parse(source).body:
        if isinstance(node, ast.FunctionDef) and node.name == attribute:
            return ast.get_docstring(node) or ""
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == attribute for t in node.targets
        ):
            for keyword in getattr(node.value, "keywords", []):
                if keyword.arg == "help":
                    return ast.literal_eval(keyword.value)
    return ""


app = typer.Typer(
    cls=_Group,
    name="sgcli",
    help="Few-shot semantic grasping: find an object shown in 1-5 pictures in an RGB-D scene and grasp it.",
    rich_markup_mode="rich",
    no_args_is_help=True,
    add_completion=True,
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


def main() -> None:
    """Console-script entry point (and ``python -m sgcli``): one program name, so shell
    completion's variable is ``_SGCLI_COMPLETE`` either way."""
    app(prog_name="sgcli")
