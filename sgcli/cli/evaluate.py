"""``sgcli evaluate``: the paper's metrics from the cached stages, as tables and files."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console, err_console, progress_bar, warn_collapsed
from sgcli.cli._runs import parse_ints, split_folds
from sgcli.cli.options import (
    DEFAULT_CACHE,
    CacheOpt,
    CameraOpt,
    DatasetArg,
    DebugOpt,
    DeviceOpt,
    EmbedderOpt,
    GraspAssignmentOpt,
    JsonOpt,
    QuietOpt,
    RootOpt,
    SegmentatorOpt,
    SplitFileOpt,
    SupportModeOpt,
    choice,
)
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.geometry.matching import IOU_MODES
from sgcli.report import write_report
from sgcli.report.tables import comparison_lines, terminal_tables
from sgcli.stages.evaluate import (
    MIOU_CLASSES,
    SKIPPED_PAIRS,
    EvaluateRequest,
    check_evaluate,
    run_evaluate,
)
from sgcli.store.atomic import check_writable


def evaluate(
    dataset: DatasetArg,
    split: Annotated[str, typer.Option(help="Split(s) to evaluate: similar, or several: similar,novel (one results file each).")],
    fold: Annotated[str | None, typer.Option(help="Fold(s) of the folded split(s): 0, 0,1 or all.")] = None,
    shots: Annotated[str, typer.Option(help="Shot counts, e.g. 1 or 1,5.")] = "1",
    seed: Annotated[int, typer.Option(help="Seed of the episodes files.")] = 0,
    heads: Annotated[Path | None, typer.Option(help="Heads checkpoint: adds A_sem and A_semGR.")] = None,
    segmentator: SegmentatorOpt = "classic",
    embedder: EmbedderOpt = "handcrafted",
    support_mode: SupportModeOpt = None,
    finetune_steps: Annotated[int, typer.Option(help="Evaluate the episodes `score --finetune-steps N` wrote (0: the cached-embedding ones).")] = 0,
    iou_mode: Annotated[choice(IOU_MODES), typer.Option(help="Grasp IoU: exact (polygons), raster (GG-CNN's pixel counting, unclipped as GG-CNN) or raster-clip (pixels clipped to the frame).")] = "exact",
    miou_classes: Annotated[choice(MIOU_CLASSES), typer.Option(help="mIoU over all the split's classes, one without episode scoring 0 (PFENet), or over the classes seen.")] = "all",
    skipped_pairs: Annotated[choice(SKIPPED_PAIRS), typer.Option(help="Pairs OCID's enumeration skips for a grasp-less instance: COCO misses (GSMR-CNN) or drop them.")] = "miss",
    out: Annotated[Path | None, typer.Option("--out", "--output", help="Results folder (default: results/ beside the episodes in the cache).", show_default=False)] = None,
    report: Annotated[Path | None, typer.Option(help="Also write an HTML report here (several splits: a folder per split): metrics, per-class charts, pictures of sampled and worst episodes.")] = None,
    device: DeviceOpt = "cpu",
    root: RootOpt = None,
    camera: CameraOpt = "kinect",
    split_file: SplitFileOpt = None,
    grasp_assignment: GraspAssignmentOpt = None,
    cache: CacheOpt = DEFAULT_CACHE,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """mIoU, FB-IoU, COCO AP / AP50 / AR1, A_sem and A_semGR of scored episodes."""
    reader = open_dataset(dataset, resolve_root(dataset, root), camera=camera, split_file=split_file, grasp_assignment=grasp_assignment)
    shot_list = parse_ints(shots, "shots")
    splits = split_folds(reader, split, fold)
    first = EvaluateRequest(
        reader, cache, splits[0][0], tuple(splits[0][1]), tuple(shot_list), seed, segmentator, embedder,
        heads, out, iou_mode, device, support_mode, finetune_steps, miou_classes, skipped_pairs,
    )  # fmt: skip
    requests = [first] + [first.for_split(s, tuple(f)) for s, f in splits[1:]]
    for request in requests:  # every split's episodes there before the first is evaluated
        check_evaluate(request)
    if report is not None:
        check_writable(report, "--report")
    if heads is not None:
        warn_collapsed(heads)
    say = err_console if as_json else console  # --json: stdout holds the JSON only
    documents = []
    for request in requests:
        with progress_bar("evaluate") as progress:
            runs, results_json = run_evaluate(request, progress)
        for r in runs:
            for w in r.extra["warnings"]:
                err_console.print(f"warning: {r.split} fold {r.fold}, {r.shots}-shot: {w}", highlight=False, soft_wrap=True)
        if as_json:
            documents.append({"results_json": str(results_json), **json.loads(results_json.read_text())})
        else:
            title = f"{dataset} {request.split}: {segmentator} + {embedder} (%, seed {seed})"
            rows = [r.to_json() for r in runs]
            for table in terminal_tables(rows, title):
                console.print(table.to_rich(console.width))
            for line in comparison_lines(rows):
                console.print(line, markup=False, highlight=False)
        say.print(f"results: {results_json} (Markdown, per-episode files and COCO json beside it)", markup=False, highlight=False)
        if report is not None:
            folder = report if len(requests) == 1 else report / request.split
            with progress_bar("report") as progress:
                page = write_report(reader, results_json, request.run, folder, seed=seed, progress=progress)
            say.print(f"report: {page}", markup=False, highlight=False)
    if as_json:  # one split: its object, as always; several: a list of them, in --split's order
        typer.echo(json.dumps(documents[0] if len(documents) == 1 else documents, indent=2))
