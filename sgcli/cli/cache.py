"""``sgcli cache``: list and verify cache files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer
from rich.padding import Padding
from rich.table import Table
from rich.text import Text

from sgcli.cli._console import console
from sgcli.cli.options import DEFAULT_CACHE, CacheOpt, DebugOpt, QuietOpt
from sgcli.datasets.registry import recorded_sources
from sgcli.errors import SgcliError
from sgcli.store.inspect import candidate_attrs, list_caches, verify_cache
from sgcli.store.shards import find_shard_sets

app = typer.Typer(help="List and verify cache files.", no_args_is_help=True)


@app.command("ls")
def ls(
    cache: CacheOpt = DEFAULT_CACHE,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON for machines.")] = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Every cache file with its configuration, frame and row counts and completeness, and each shard's state."""
    entries = list_caches(cache)
    shard_sets = find_shard_sets(cache)
    if as_json:
        sets = [{"schema": "sgcli.shard-set", **s.to_json()} for s in shard_sets]
        typer.echo(json.dumps([e.to_json() for e in entries] + sets, indent=2))
        return
    table = Table(title=f"caches in {cache}")
    for column in ("file", "schema", "dataset", "by", "config", "frames", "rows", "complete", "MB"):
        table.add_column(column, justify="right" if column in ("frames", "rows", "MB") else "left")
    rows = [
        (
            str(Path(e.path).relative_to(cache)), e.schema, e.dataset, e.producer, e.config_hash,
            str(e.frames), str(e.rows), "yes" if e.complete else "no", f"{e.bytes / 1e6:.2f}",
        )
        for e in entries
    ]  # fmt: skip
    for row in rows:
        table.add_row(*row)
    if console.measure(table, options=console.options.update_width(10_000)).maximum <= console.width:
        console.print(table)
    else:
        # Too narrow for the table (an 80-column terminal): each file on its line, whole, and its
        # details indented below it, rather than every cell cut.
        console.print(f"caches in {cache}", markup=False, highlight=False)
        for file, schema, dataset, by, config, frames, n_rows, complete, mb in rows:
            details = [schema, dataset] + ([f"by {by}"] if by else []) + ([f"config {config}"] if config else [])
            counts = f"{n_rows} episodes" if schema.startswith("sgcli.episodes/") else f"{frames} frames, {n_rows} rows"
            details += [counts, "complete" if complete == "yes" else "NOT complete", f"{mb} MB"]
            console.print(file, markup=False, highlight=False)
            console.print(Padding(Text(", ".join(details)), (0, 0, 0, 4), expand=False), soft_wrap=False)
    if shard_sets:
        _print_shard_sets(cache, shard_sets)


def _print_shard_sets(cache: Path, shard_sets) -> None:
    table = Table(title="shard sets (complete: file written; partial: a run going on or killed, resumable)")
    for column in ("table", "shards", "complete", "partial (frames)", "missing"):
        table.add_column(column)
    for s in shard_sets:
        partial = ", ".join(f"{x.index} ({x.frames})" for x in s.shards if x.state == "partial")
        table.add_row(
            str(Path(s.path).relative_to(cache)),
            str(s.count),
            f"{len(s.in_state('complete'))}/{s.count}" + ("" if s.complete else " [yellow]incomplete[/]"),
            partial,
            ", ".join(map(str, s.in_state("missing"))),
        )
    console.print(table)


@app.command("verify")
def verify(
    path: Annotated[Path, typer.Argument(help="A cache file: candidates, embeddings, episodes or index .h5, heads .pt, results .json.")],
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Check a cache file of any kind, and say which stage rewrites it if it is unsound."""
    if not path.is_file():
        raise SgcliError(f"{path}: no such file; `sgcli cache ls` lists the caches")
    if path.suffix == ".pt":
        from sgcli.grasp.checkpoint import HeadsCheckpoint

        checkpoint = HeadsCheckpoint.load(path)  # an unreadable one raises, naming train-heads
        epochs = ", ".join(f"{h} {n} epochs" for h, n in checkpoint.epochs.items())
        console.print(f"[green]ok[/] {path} (heads checkpoint, preset {checkpoint.preset.name}: {epochs})", highlight=False)
        return
    check = verify_cache(path, recorded_sources(candidate_attrs(path)))
    if not check.ok:
        for p in check.problems:
            console.print("[red]x[/] ", end="")
            console.print(p, markup=False, highlight=False)
        raise SgcliError(f"{path}: {len(check.problems)} problem(s) in this {check.kind} file; {check.advice}")
    console.print("[green]ok[/] ", end="")
    console.print(f"{path} ({check.kind}: {check.summary})", markup=False, highlight=False)
