"""``--help`` that reads at 80 columns.

Typer's rich help sets each option's names, value type and help in five table columns, which
rich squeezes to fit a narrow terminal: at 80 columns value lists fold mid-word
(``<sam|classic|coco-js`` / ``on>``), the help gets a column of about 20 characters, and flags
show ``<bool>`` as if they took a value. Here each panel is laid out as click's plain help and
argparse lay out theirs: an option as it is typed (``-q, --quiet``, ``--segmentator
<sam|classic|coco-json>``: whole, on one line, a flag without a value), then its help at one
column for the whole page, beside it when the option is shorter than that column and on the
next line otherwise; help wraps at spaces, with its ``[default: ...]`` and ``[env var: ...]``
at its end. Typer's panels (``rich_help_panel``), order and colours stay.

The help texts are plain text here, not rich markup (sgcli's use none, and an option's
``[default: x]`` is not a style). ``tests/cli/test_help_width.py`` runs every command's
``--help`` at 80 columns.
"""

from __future__ import annotations

import inspect
from collections import defaultdict

from rich.console import Console, Group
from rich.highlighter import RegexHighlighter
from rich.padding import Padding
from rich.panel import Panel
from rich.table import Table
from rich.text import Text
from rich.theme import Theme
from typer.core import TyperCommand, TyperGroup

#: Typer's panel titles (``rich_help_panel`` names others)
ARGUMENTS, OPTIONS, COMMANDS = "Arguments", "Options", "Commands"
#: the help column starts after at most this share of the panel's width
OPTION_SHARE = 0.35
GAP = 2  # spaces between an option and its help


class _Highlighter(RegexHighlighter):
    """Typer's colours: options, short switches and ``<values>``."""

    base_style = "help."
    highlights = [
        r"(^|\W)(?P<switch>-\w+)(?![a-zA-Z0-9])",
        r"(^|\W)(?P<option>--[\w-]+)(?![a-zA-Z0-9])",
        r"(?P<metavar><[^<>\s]+>)",
        r"(?P<usage>Usage: )",
    ]


_THEME = Theme(
    {
        "help.option": "bold cyan",
        "help.switch": "bold green",
        "help.metavar": "bold yellow",
        "help.usage": "yellow",
    }
)
_highlight = _Highlighter()


def print_help(command, ctx) -> None:
    """Print the help of a click command or group (what ``--help`` shows) on stdout."""
    console = Console(theme=_THEME, highlight=False)
    console.print(Padding(_highlight(Text(command.get_usage(ctx))), 1), style="bold")
    if command.help:
        console.print(Padding(_description(command.help), (0, 1, 1, 1)))
    panels: dict[tuple[int, str], list[tuple[str, str]]] = defaultdict(list)
    for param in command.get_params(ctx):
        record = param.get_help_record(ctx)
        if record is None:  # hidden
            continue
        kind = 0 if param.param_type_name == "argument" else 1
        title = getattr(param, "rich_help_panel", None) or (ARGUMENTS if kind == 0 else OPTIONS)
        panels[(kind, title)].append((record[0], " ".join(record[1].split())))
    # Arguments, then options, each the untitled panel first and the others in order of appearance.
    order = sorted(panels, key=lambda p: (p[0], p[1] not in (ARGUMENTS, OPTIONS)))
    inner = console.width - 4  # a panel's borders and padding
    records = [r for rows in panels.values() for r in rows]
    column = _option_column([name for name, _ in records], inner)
    for key in order:
        console.print(_panel(key[1], [_row(name, text, column, inner) for name, text in panels[key]]))
    if isinstance(command, TyperGroup):
        listed = [(name, command.get_command(ctx, name)) for name in command.list_commands(ctx)]
        listed = [(name, c) for name, c in listed if c is not None and not c.hidden]
        if listed:
            width = max(len(name) for name, _ in listed)
            rows = [_row(name, _first_paragraph(c.short_help or c.help or ""), width, inner) for name, c in listed]
            console.print(_panel(COMMANDS, rows))
    if command.epilog:
        console.print(Padding(Text(inspect.cleandoc(command.epilog)), 1))


def _option_column(names: list[str], inner: int) -> int:
    """Where the help starts: after the longest option that fits the share, the share at most."""
    limit = max(8, int(inner * OPTION_SHARE))
    fitting = [len(n) for n in names if len(n) <= limit]
    return max(fitting, default=limit)


def _row(name: str, text: str, column: int, inner: int):
    """One option (or command) and its help: side by side, or the help below a long name."""
    name_text = _highlight(Text(name, no_wrap=True, overflow="fold"))
    help_text = _highlight(Text(text))
    if len(name) > column:
        return Group(name_text, Padding(help_text, (0, 0, 0, column + GAP)))
    grid = Table.grid(padding=(0, GAP))
    grid.add_column(width=column, no_wrap=True)
    grid.add_column(width=max(inner - column - GAP, 1))
    grid.add_row(name_text, help_text)
    return grid


def _panel(title: str, rows: list) -> Panel:
    return Panel(Group(*rows), title=title, title_align="left", border_style="dim")


def _description(help_text: str) -> Group:
    """A command's help: the first paragraph, then the others dimmed."""
    first, *rest = inspect.cleandoc(help_text).partition("\f")[0].split("\n\n")
    parts = [Text(" ".join(first.split()))]
    if rest:
        parts += [Text(""), Text("\n\n".join(" ".join(p.split()) for p in rest), style="dim")]
    return Group(*parts)


def _first_paragraph(help_text: str) -> str:
    return " ".join(inspect.cleandoc(help_text).partition("\f")[0].split("\n\n")[0].split())


class HelpCommand(TyperCommand):
    """A Typer command whose ``--help`` is :func:`print_help`'s."""

    def format_help(self, ctx, formatter) -> None:  # noqa: D401 - click hook
        print_help(self, ctx)


class HelpGroup(TyperGroup):
    """A Typer group whose ``--help`` is :func:`print_help`'s."""

    def format_help(self, ctx, formatter) -> None:  # noqa: D401 - click hook
        print_help(self, ctx)


def use_help(command):
    """``command`` and the commands under it with :func:`print_help`'s ``--help``: Typer builds
    a sub-app (``data``, ``cache`` ...) with its own classes, which are given these subclasses
    (they add nothing else, so the objects stay what they were)."""
    if type(command) is TyperGroup:
        command.__class__ = HelpGroup
    elif type(command) is TyperCommand:
        command.__class__ = HelpCommand
    for sub in getattr(command, "commands", {}).values():
        use_help(sub)
    return command
