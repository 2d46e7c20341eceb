"""``sgcli data``: inspect a dataset (splits, counts) and the episodes sampled from it."""

from __future__ import annotations

import json
from typing import Annotated

import typer
from rich.table import Table

from sgcli.cli._console import QUICK_PASS_SECONDS, console, progress_bar
from sgcli.cli.options import (
    DEFAULT_CACHE,
    CacheOpt,
    CameraOpt,
    DatasetArg,
    DebugOpt,
    GraspAssignmentOpt,
    JsonOpt,
    QuietOpt,
    RootOpt,
    SplitFileOpt,
    SupportModeOpt,
)
from sgcli.datasets.episodes import split_episodes
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.datasets.summary import summarise

app = typer.Typer(help="Inspect datasets and sampled episodes.", no_args_is_help=True)



@app.command("info")
def info(
    dataset: DatasetArg,
    root: RootOpt = None,
    camera: CameraOpt = "kinect",
    split: Annotated[str | None, typer.Option(help="Only this split.")] = None,
    split_file: SplitFileOpt = None,
    grasp_assignment: GraspAssignmentOpt = None,
    cache: CacheOpt = DEFAULT_CACHE,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Scenes, frames, classes, instances and grasps of every split."""
    reader = open_dataset(
        dataset, resolve_root(dataset, root), camera=camera, split_file=split_file, grasp_assignment=grasp_assignment
    )
    # the instance index is cached in --cache: a later call reads only new or changed label files
    with progress_bar("indexing labels", delay=QUICK_PASS_SECONDS) as progress:
        rows = summarise(reader, None if split is None else [split], cache, progress)
    if as_json:
        payload = {
            "dataset": dataset,
            "root": str(reader.root),
            "splits": [r.to_json() for r in rows],
        }
        typer.echo(json.dumps(payload, indent=2))
        return
    table = Table(title=f"{dataset} at {reader.root}")
    for column in ("split", "fold", "scenes", "frames", "classes", "instances", "grasps"):
        table.add_column(column, justify="left" if column == "split" else "right")
    for r in rows:
        table.add_row(
            r.split,
            "" if r.fold is None else str(r.fold),
            str(r.scenes),
            str(r.frames),
            str(len(r.classes)),
            str(r.instances),
            str(r.grasps),
        )
    console.print(table)


@app.command("episodes")
def episodes(
    dataset: DatasetArg,
    split: Annotated[str, typer.Option(help="Split to sample from.")],
    root: RootOpt = None,
    camera: CameraOpt = "kinect",
    fold: Annotated[int | None, typer.Option(help="Fold of a folded split (10i: 0..3).")] = None,
    shots: Annotated[int, typer.Option(help="Supports per episode (k).")] = 1,
    n: Annotated[int | None, typer.Option( "-n", "--episodes", help="Number of episodes (enumerated splits: a seeded subset)." ),] = None,
    seed: Annotated[int, typer.Option(help="Sampling seed.")] = 0,
    support_mode: SupportModeOpt = None,
    min_area: Annotated[float | None, typer.Option( help="Fraction of the frame a query class and a support must cover (default: the split's)." ),] = None,
    split_file: SplitFileOpt = None,
    grasp_assignment: GraspAssignmentOpt = None,
    cache: CacheOpt = DEFAULT_CACHE,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Print the seeded episodes of a split: query, class and supports."""
    reader = open_dataset(
        dataset, resolve_root(dataset, root), camera=camera, split_file=split_file, grasp_assignment=grasp_assignment
    )
    with progress_bar("indexing labels", delay=QUICK_PASS_SECONDS) as progress:
        sampled = split_episodes(
            reader, split, fold, shots, n, seed, cache, support_mode, min_area, progress
        )
    if as_json:
        typer.echo(json.dumps([e.to_json() for e in sampled], indent=2))
        return
    table = Table(
        title=f"{len(sampled)} episodes of {dataset} {split}"
        + ("" if fold is None else f" fold {fold}")
    )
    for column in ("#", "query", "class", "supports (frame#instance)"):
        table.add_column(column)
    for i, e in enumerate(sampled):
        table.add_row(
            str(i),
            e.query,
            str(e.class_id),
            ", ".join(str(s) for s in e.supports),
        )
    console.print(table)
