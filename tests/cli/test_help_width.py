"""Every ``--help`` reads at 80 columns (issue 28 item 5): no line wider than the terminal, every
``<value list>`` whole on one line, no ``<bool>`` beside a flag, the help in a column wide
enough to read (sgcli.cli._help lays the panels out)."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from sgcli.cli import COMMANDS, _load_command, app
from sgcli.cli._console import state

WIDTH = 80
ANSI = re.compile(r"\x1b\[[0-9;]*m")
METAVAR = re.compile(r"<[^<>\s]+>")
#: the help column of the widest command's options, at 80 columns, at least (Typer's was 22)
MIN_HELP_COLUMN = 40


def every_command() -> list[list[str]]:
    """Every command line whose --help there is: the group, each command, each subcommand."""
    lines = [[]]
    for name, target in COMMANDS.items():
        lines.append([name])
        command = _load_command(name, *target)
        lines += [[name, sub] for sub in getattr(command, "commands", {})]
    return lines


def help_at(args, width=WIDTH) -> str:
    state.quiet = state.debug = False
    result = CliRunner().invoke(app, [*args, "--help"], env={"COLUMNS": str(width)})
    assert result.exit_code == 0, (args, result.output)
    return ANSI.sub("", result.output)


def expected_metavars(args) -> list[str]:
    """The ``<...>`` of each parameter of the command, as click's own help record names them."""
    command = _load_command(args[0], *COMMANDS[args[0]]) if args else None
    for sub in args[1:]:
        command = command.commands[sub]
    if command is None:
        return []
    ctx = command.make_context(" ".join(["sgcli", *args]), [], resilient_parsing=True)
    names = [p.get_help_record(ctx) for p in command.get_params(ctx)]
    return [m for record in names if record for m in METAVAR.findall(record[0])]


@pytest.mark.parametrize("args", every_command(), ids=lambda a: " ".join(a) or "sgcli")
def test_help_fits_80_columns(args):
    text = help_at(args)
    lines = text.splitlines()
    too_wide = [line for line in lines if len(line) > WIDTH]
    assert not too_wide, (args, too_wide)
    assert "<bool>" not in text, (args, [line for line in lines if "<bool>" in line])
    for line in lines:
        # a value list folded across lines leaves an unclosed "<" at one end, or a stray ">"
        inside = line.strip("│ ")
        opened = inside.rfind("<") > inside.rfind(">")
        stray = inside.find(">") != -1 and (inside.find("<") == -1 or inside.find(">") < inside.find("<"))
        assert not opened and not stray, (args, line)
    whole = set(METAVAR.findall(text))
    missing = [m for m in expected_metavars(args) if m not in whole]
    assert not missing, (args, missing)


def test_the_help_column_is_wide_enough_to_read():
    lines = help_at(["evaluate"]).splitlines()
    row = next(line for line in lines if "--seed <int>" in line)
    start = row.index("Seed of the episodes")
    assert WIDTH - start >= MIN_HELP_COLUMN, row
    assert len(lines) < 80  # Typer's table took 106 lines at this width


def test_flags_show_no_value_and_short_names_come_first():
    text = help_at(["evaluate"])
    assert re.search(r"│ --json +Print JSON", text)
    assert re.search(r"│ -q, --quiet +No progress bars", text)
    from sgcli.segment.registry import SEGMENTATORS

    assert f"--segmentator <{'|'.join(SEGMENTATORS)}>" in help_at(["grasp"])  # whole, beside its option
