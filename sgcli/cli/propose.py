"""``sgcli propose``: zero-shot candidate masks for every frame, filtered, into the cache."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console, progress_bar
from sgcli.cli.options import (
    DEFAULT_CACHE,
    CacheOpt,
    CameraOpt,
    DatasetArg,
    DebugOpt,
    DeviceOpt,
    GraspAssignmentOpt,
    QuietOpt,
    RootOpt,
    SamEncoderAutocast,
    SamModel,
    SegmentatorOpt,
    SplitFileOpt,
    choice,
    refuse_foreign_options,
)
from sgcli.cluster.env import shard_from_env, stop_on_sigterm
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.segment.candidate_filter import PLANE_FILLS, FilterConfig
from sgcli.segment.registry import SAM_FAMILY, build_segmentator
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.store.ragged import parse_shard

SAM = "SAM options"
FILTER = "Candidate filter"


def propose(
    ctx: typer.Context,
    dataset: DatasetArg,
    segmentator: SegmentatorOpt = "classic",
    root: RootOpt = None,
    camera: CameraOpt = "kinect",
    split: Annotated[str | None, typer.Option(help="Only the frames of this split (default: all).")] = None,
    fold: Annotated[int | None, typer.Option(help="Fold of a folded split.")] = None,
    split_file: SplitFileOpt = None,
    grasp_assignment: GraspAssignmentOpt = None,
    limit: Annotated[int | None, typer.Option(help="Only the first N frames.")] = None,
    shard: Annotated[str | None, typer.Option(help="Process shard K of N (K/N, K from 0): one file per shard (default: in a SLURM job array 0-(N-1), its task of N).", show_default=False)] = None,
    cache: CacheOpt = DEFAULT_CACHE,
    force: Annotated[bool, typer.Option(help="Replace a cache written with another configuration.")] = False,
    device: DeviceOpt = "cpu",
    sam_checkpoint: Annotated[Path | None, typer.Option(help="SAM checkpoint (sam_vit_h_4b8939.pth ...).", rich_help_panel=SAM)] = None,
    sam_model: Annotated[SamModel, typer.Option(help="SAM's model size (its checkpoint's).", rich_help_panel=SAM)] = "vit_h",
    points_per_side: Annotated[int, typer.Option(help="Point-prompt grid size.", rich_help_panel=SAM)] = 32,
    points_per_batch: Annotated[int, typer.Option(help="Prompts per forward pass.", rich_help_panel=SAM)] = 64,
    pred_iou_thresh: Annotated[float, typer.Option(help="Keep masks with predicted IoU above this.", rich_help_panel=SAM)] = 0.88,
    stability_score_thresh: Annotated[float, typer.Option(help="Keep masks with stability above this.", rich_help_panel=SAM)] = 0.95,
    stability_score_offset: Annotated[float, typer.Option(help="Logit offset of the stability score.", rich_help_panel=SAM)] = 1.0,
    box_nms_thresh: Annotated[float, typer.Option(help="Box IoU of the non-maximum suppression.", rich_help_panel=SAM)] = 0.7,
    sam_encoder_autocast: Annotated[SamEncoderAutocast, typer.Option(help="Image encoder under torch.autocast (--device cuda only; not bit-identical to SAM's float32 masks).", rich_help_panel=SAM)] = "off",
    predictions: Annotated[Path | None, typer.Option(help="coco-json: COCO results file of masks.")] = None,
    images_json: Annotated[Path | None, typer.Option(help="coco-json: COCO file whose images map ids to file names.")] = None,
    min_area: Annotated[float, typer.Option(help="Drop candidates under this fraction of the image.", rich_help_panel=FILTER)] = 0.003,
    min_inside: Annotated[float, typer.Option(help="Drop candidates with less of their pixels inside the filled plane.", rich_help_panel=FILTER)] = 0.5,
    plane_fill: Annotated[choice(PLANE_FILLS), typer.Option(help="How the plane mask is filled.", rich_help_panel=FILTER)] = "convex-hull",
    flat_min_area: Annotated[float | None, typer.Option(help="Keep flat objects standing on the plane down to this fraction of the image (default: the segmentator's, 0.001 for classic, 0 = off for sam and coco-json).", rich_help_panel=FILTER, show_default=False)] = None,
    no_filter: Annotated[bool, typer.Option("--no-filter", help="Keep every proposal (no plane removed).", rich_help_panel=FILTER)] = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Propose candidate masks with a zero-shot segmentator, filter them, cache them."""
    sam_options = ("sam_checkpoint", "sam_model", "points_per_side", "points_per_batch", "pred_iou_thresh",
                   "stability_score_thresh", "stability_score_offset", "box_nms_thresh",
                   "sam_encoder_autocast")  # fmt: skip
    # sam2 and mobile-sam share --sam-checkpoint and the grid options; --sam-model and
    # --sam-encoder-autocast stay sam's
    family = segmentator if segmentator in SAM_FAMILY else "sam"
    refuse_foreign_options(
        ctx,
        segmentator, {**dict.fromkeys(sam_options, family), "sam_model": "sam", "sam_encoder_autocast": "sam",
                      "predictions": "coco-json", "images_json": "coco-json"}
    )  # fmt: skip
    grid = {"points_per_side": points_per_side, "points_per_batch": points_per_batch, "pred_iou_thresh": pred_iou_thresh,
            "stability_score_thresh": stability_score_thresh, "stability_score_offset": stability_score_offset,
            "box_nms_thresh": box_nms_thresh}  # fmt: skip
    if segmentator != "sam":  # the others keep their own generator's defaults (sam2: pred_iou_thresh 0.8)
        grid = {k: v for k, v in grid.items() if getattr(ctx.get_parameter_source(k), "name", "") == "COMMANDLINE"}
    shard_kn = parse_shard(shard) if shard is not None else shard_from_env()
    filter_config = FilterConfig(min_area, min_inside, plane_fill, enabled=not no_filter, flat_min_area=flat_min_area)
    reader = open_dataset(dataset, resolve_root(dataset, root), camera=camera, split_file=split_file, grasp_assignment=grasp_assignment)
    backend = build_segmentator(
        segmentator,
        reader,
        sam_checkpoint=sam_checkpoint,
        model=sam_model,
        **grid,
        encoder_autocast=sam_encoder_autocast,
        device=device,
        predictions=predictions,
        images_json=images_json,
    )
    with progress_bar(f"propose {segmentator}") as progress, stop_on_sigterm():
        request = ProposeRequest(reader, backend, filter_config, cache, split, fold, shard_kn, limit, force)
        summary = run_propose(request, progress)
    # the figures of every frame the run covers, as the file holds them (cached frames included)
    frames = max(summary.frames, 1)
    if summary.frames and not summary.frames_new:
        done = f"{summary.frames} frames, all cached (reused, none segmented again)"
    elif summary.frames_cached:
        done = f"{summary.frames} frames ({summary.frames_new} new, {summary.frames_cached} cached)"
    else:
        done = f"{summary.frames} frames ({summary.frames_new} new)"
    speed = f"{summary.seconds_per_frame:.2f} s/frame, " if summary.frames_new else ""
    console.print(
        f"{summary.path}: {done}, {summary.kept_all / frames:.1f} candidates/frame kept of "
        f"{summary.raw_all / frames:.1f} proposed, {speed}{summary.bytes / 1e6:.2f} MB",
        markup=False, highlight=False,
    )  # fmt: skip
