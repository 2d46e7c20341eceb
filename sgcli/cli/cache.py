"""``sgcli cache``: list and verify cache files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from sgcli.cli._console import console
from sgcli.cli.options import DEFAULT_CACHE, CacheOpt, DebugOpt, QuietOpt
from sgcli.datasets.registry import recorded_sources
from sgcli.errors import SgcliError
from sgcli.store.inspect import candidate_attrs, list_caches, verify_candidates

app = typer.Typer(help="List and verify cache files.", no_args_is_help=True)


@app.command("ls")
def ls(
    cache: CacheOpt = DEFAULT_CACHE,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for machines.")] = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Every cache file with its configuration, frame and row counts and completeness."""
    entries = list_caches(cache)
    if as_json:
        typer.echo(json.dumps([e.to_json() for e in entries], indent=2))
        return
    table = Table(title=f"caches in {cache}")
    for column in ("file", "schema", "dataset", "by", "config", "frames", "rows", "complete", "MB"):
        table.add_column(column, justify="right" if column in ("frames", "rows", "MB") else "left")
    for e in entries:
        table.add_row(
            str(Path(e.path).relative_to(cache)),
            e.schema,
            e.dataset,
            e.producer,
            e.config_hash,
            str(e.frames),
            str(e.rows),
            "yes" if e.complete else "[yellow]no[/]",
            f"{e.bytes / 1e6:.2f}",
        )
    console.print(table)


@app.command("verify")
def verify(
    path: Annotated[Path, typer.Argument(help="A candidates .h5 file.")],
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Check a candidates file: offsets, mask decoding, areas, boxes, heatmaps."""
    if not path.is_file():
        raise SgcliError(f"{path}: no such file; `sgcli cache ls` lists the caches")
    problems = verify_candidates(path, recorded_sources(candidate_attrs(path)))
    if problems:
        for p in problems:
            console.print(f"[red]x[/] {p}")
        raise SgcliError(f"{path}: {len(problems)} problem(s); delete it and rerun `sgcli propose`")
    console.print(f"[green]ok[/] {path}")
