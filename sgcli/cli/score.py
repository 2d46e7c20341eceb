"""``sgcli score``: rank each episode's candidates against its support prototype."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console, progress_bar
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
    HubnessOpt,
    QuietOpt,
    RootOpt,
    SegmentatorOpt,
    SplitFileOpt,
    SupportModeOpt,
    refuse_foreign_options,
)
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.errors import ConfigError
from sgcli.fewshot.crops import CropConfig
from sgcli.fewshot.finetune import FinetuneConfig
from sgcli.fewshot.registry import build_embedder
from sgcli.stages.score import ScoreRequest, check_score, run_calibration, run_score

MODEL = "Scorer options"


def score(
    ctx: typer.Context,
    dataset: DatasetArg,
    split: Annotated[str, typer.Option(help="Split(s) whose episodes are scored: similar, or several: 10i,similar,novel.")],
    fold: Annotated[str | None, typer.Option(help="Fold(s) of the folded split(s): 0, 0,1 or all (10i: 0..3).")] = None,
    shots: Annotated[str, typer.Option(help="Supports per episode (k); several runs: 1,5.")] = "1",
    episodes: Annotated[int | None, typer.Option("--episodes", "-n", help="Number of episodes (enumerated splits: all by default).")] = None,
    seed: Annotated[int, typer.Option(help="Episode sampling seed.")] = 0,
    embedder: EmbedderOpt = "handcrafted",
    segmentator: SegmentatorOpt = "classic",
    root: RootOpt = None,
    camera: CameraOpt = "kinect",
    split_file: SplitFileOpt = None,
    grasp_assignment: GraspAssignmentOpt = None,
    support_mode: SupportModeOpt = None,
    min_area: Annotated[float | None, typer.Option(help="Fraction of the frame a query class and support must cover.")] = None,
    multi_instance: Annotated[bool, typer.Option(help="Keep every candidate above --threshold; 'absent' when none.")] = False,
    threshold: Annotated[float | None, typer.Option(help="Cosine similarity threshold of --multi-instance.")] = None,
    hubness: HubnessOpt = "none",
    calibrate: Annotated[bool, typer.Option(help="Pick --threshold on this (validation) split and print its precision/recall.")] = False,
    checkpoint: Annotated[Path | None, typer.Option(help="PMF best.pth or DINO backbone .pth.", rich_help_panel=MODEL)] = None,
    arch: Annotated[str | None, typer.Option(help="ViT arch (default: read from the checkpoint).", rich_help_panel=MODEL)] = None,
    input_size: Annotated[int | None, typer.Option(help="Crop size (default: PMF 128, DINO 224).", rich_help_panel=MODEL)] = None,
    batch_size: Annotated[int, typer.Option(help="Crops per forward pass.", rich_help_panel=MODEL)] = 64,
    device: DeviceOpt = "cpu",
    crop_margin: Annotated[float, typer.Option(help="Crop margin, fraction of the box's longer side.", rich_help_panel=MODEL)] = 0.1,
    finetune_steps: Annotated[int, typer.Option(help="PMF-style fine-tuning steps per episode on its supports (0 = off; ViT embedders; no cache).", rich_help_panel=MODEL)] = 0,
    finetune_lr: Annotated[float, typer.Option(help="Fine-tuning learning rate.", rich_help_panel=MODEL)] = 1e-5,
    cache: CacheOpt = DEFAULT_CACHE,
    force: Annotated[bool, typer.Option(help="Replace embedding caches of another configuration.")] = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Embed candidates and supports once (cached), then choose the best candidate per episode."""
    if multi_instance and threshold is None:
        raise ConfigError("--multi-instance needs --threshold T (find one with `sgcli score --calibrate`)")
    vit = "pmf / dino" if embedder not in ("pmf", "dino") else embedder
    refuse_foreign_options(ctx, embedder, dict.fromkeys(("checkpoint", "arch", "input_size", "finetune_steps"), vit))
    reader = open_dataset(dataset, resolve_root(dataset, root), camera=camera, split_file=split_file, grasp_assignment=grasp_assignment)
    backend = build_embedder(
        embedder, checkpoint=checkpoint, arch=arch, input_size=input_size, batch_size=batch_size, device=device
    )
    shot_list = parse_ints(shots, "shots")
    splits = split_folds(reader, split, fold)
    requests = [
        ScoreRequest(
            reader, backend, cache, run_split, run_fold, run_shots, episodes, seed, segmentator,
            CropConfig(margin=crop_margin), support_mode, min_area, threshold if multi_instance else None,
            force, FinetuneConfig(steps=finetune_steps, lr=finetune_lr), hubness,
        )  # fmt: skip
        for run_split, folds in splits for run_fold in folds for run_shots in shot_list
    ]
    for request in requests:  # every run's inputs there before the first writes anything
        check_score(request)
    for request in requests:  # one embedder for every run: the model loads once
        split_part = "" if len(splits) == 1 else f"{request.split}, "
        fold_part = "" if request.fold is None else f"fold {request.fold}, "  # an unfolded split has none
        label = "" if len(requests) == 1 else f"{split_part}{fold_part}{request.shots}-shot: "
        if calibrate:
            with progress_bar(f"embed {embedder}") as progress:
                result = run_calibration(request, progress)
            console.print(
                f"{label}threshold {result.threshold:.4f}: 'target present' precision {result.precision:.3f}, "
                f"recall {result.recall:.3f}, F1 {result.f1:.3f} on {result.positives} episodes with the target "
                f"and {result.negatives} without; use --multi-instance --threshold {result.threshold:.4f}"
            )
            continue
        with progress_bar(f"embed {embedder}") as progress:
            summary = run_score(request, progress)
        console.print(
            f"{label}{summary.episodes_path}: {summary.episodes} episodes ({summary.chosen_rate:.0%} with a candidate); "
            f"embedded {summary.crops_embedded} crops of {summary.frames_embedded} frames in {summary.embed_seconds:.1f} s, "
            f"ranked in {summary.rank_seconds:.2f} s"
        )
