"""``sgcli evaluate``: the paper's metrics from the cached stages, as tables and files."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import cache_dir, console, progress_bar
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.errors import ConfigError
from sgcli.report import write_report
from sgcli.report.tables import metrics_table
from sgcli.stages.evaluate import EvaluateRequest, run_evaluate


def parse_ints(text: str, what: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--{what} {text!r}: expected integers separated by commas, e.g. 1,5") from None


def evaluate(
    dataset: Annotated[str, typer.Argument(help="graspnet or ocid.")],
    split: Annotated[str, typer.Option(help="Split to evaluate.")],
    fold: Annotated[str | None, typer.Option(help="Fold(s) of a folded split: 0, 0,1 or all.")] = None,
    shots: Annotated[str, typer.Option(help="Shot counts, e.g. 1 or 1,5.")] = "1",
    seed: Annotated[int, typer.Option(help="Seed of the episodes files.")] = 0,
    heads: Annotated[Path | None, typer.Option(help="Heads checkpoint: adds A_sem and A_semGR.")] = None,
    segmentator: Annotated[str, typer.Option(help="Whose candidates.")] = "classic",
    scorer: Annotated[str, typer.Option(help="Whose episodes.")] = "handcrafted",
    support_mode: Annotated[str | None, typer.Option(help="Support mode of the episodes (default: the split's).")] = None,
    finetune_steps: Annotated[int, typer.Option(help="Evaluate the episodes `score --finetune-steps N` wrote (0: the cached-embedding ones).")] = 0,
    iou_mode: Annotated[str, typer.Option(help="Grasp IoU: exact (polygons) or raster (GG-CNN's pixel counting).")] = "exact",
    output: Annotated[Path | None, typer.Option(help="Results folder (default: in the cache).")] = None,
    report: Annotated[Path | None, typer.Option(help="Also write an HTML report here: metrics, per-class charts, pictures of sampled and worst episodes.")] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda (heads).")] = "cpu",
    root: Annotated[Path | None, typer.Option(help="Dataset root (else GRASPNET_ROOT / OCID_ROOT).", show_default=False)] = None,
    camera: Annotated[str, typer.Option(help="GraspNet camera.")] = "kinect",
    split_file: Annotated[Path | None, typer.Option(help="JSON split file.")] = None,
    cache: Annotated[Path | None, typer.Option(help="Cache folder (else SGCLI_CACHE, else ./cache).", show_default=False)] = None,
) -> None:
    """mIoU, FB-IoU, COCO AP / AP50 / AR1, A_sem and A_semGR of scored episodes."""
    if iou_mode not in ("exact", "raster"):
        raise ConfigError(f"--iou-mode {iou_mode!r}: choose exact or raster")
    reader = open_dataset(dataset, resolve_root(dataset, root), camera=camera, split_file=split_file)
    n_folds = reader.folded_splits.get(split)
    if fold == "all":
        if n_folds is None:
            raise ConfigError(f"split {split!r} has no folds; drop --fold")
        folds = list(range(n_folds))
    elif fold is None:
        folds = [None]
    else:
        folds = parse_ints(fold, "fold")
    shot_list = parse_ints(shots, "shots")
    request = EvaluateRequest(
        reader, cache_dir(cache), split, tuple(folds), tuple(shot_list), seed, segmentator, scorer,
        heads, output, iou_mode, device, support_mode, finetune_steps,
    )  # fmt: skip
    with progress_bar("evaluate") as progress:
        runs, results_json = run_evaluate(request, progress)
    title = f"{dataset} {split}: {segmentator} + {scorer} (%, seed {seed})"
    table = metrics_table([r.to_json() for r in runs], title).to_rich()
    console.print(table)
    console.print(f"results: {results_json} (Markdown, per-episode files and COCO json beside it)")
    if report is not None:
        with progress_bar("report") as progress:
            page = write_report(reader, results_json, request.run, report, seed=seed, progress=progress)
        console.print(f"report: {page}")
