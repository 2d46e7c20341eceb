"""``sgcli train-heads``: train the quality, angle and width heads on the train split's episodes."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console, err_console, progress_bar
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
    choice,
)
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.grasp.bins import WIDTH_CLASSES
from sgcli.grasp.heads import HEADS, LR_SCHEDULES, PRESETS, UPSAMPLE
from sgcli.grasp.targets import DEPTH_FILLS, MAPS, PATCHES, SELECTIONS
from sgcli.grasp.train import AUGMENTATIONS, HEATMAP_SOURCES, KEEP, LOSS_REGIONS
from sgcli.stages.train_heads import TrainHeadsRequest, run_train_heads


def train_heads_command(
    dataset: DatasetArg,
    split: Annotated[str, typer.Option(help="Split whose episodes train the heads.")] = "train",
    preset: Annotated[choice(PRESETS), typer.Option(help="Channel widths and grid size.")] = "cpu",
    epochs: Annotated[int, typer.Option(help="Train each head to this many epochs (resumes a checkpoint).")] = 10,
    heads: Annotated[str, typer.Option(help="Comma-separated heads to train.")] = ",".join(HEADS),
    heatmap: Annotated[choice(HEATMAP_SOURCES), typer.Option(help="H_q source (gt: the ground-truth mask).")] = "candidate",
    shots: Annotated[int, typer.Option(help="Shots of the episodes file to train on.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the episodes file, and of training.")] = 0,
    segmentator: SegmentatorOpt = "classic",
    embedder: EmbedderOpt = "handcrafted",
    out: Annotated[Path | None, typer.Option(help="Checkpoint path (default: in the cache).")] = None,
    batch_size: Annotated[int | None, typer.Option(help="Batch size (default: the preset's).")] = None,
    lr: Annotated[float | None, typer.Option(help="Adam learning rate (default: the preset's).")] = None,
    loss_region: Annotated[choice(LOSS_REGIONS), typer.Option(help="Where the angle and width losses count (labelled: every pixel under a drawn grasp, every object's; graspable: the target's only, where the decoder reads them; all: FSG-Net's, every pixel with class weights, background included).")] = "labelled",
    keep: Annotated[choice(KEEP), typer.Option(help="Whose weights each head keeps (best: the best epoch on the held-out frames).")] = "last",
    validation_fraction: Annotated[float, typer.Option(help="Share of the split's frames held out for the per-epoch figures and the best epoch.")] = 0.1,
    width_classes: Annotated[str, typer.Option(help=f"Width classes: {' or '.join(WIDTH_CLASSES)} (fsg: FSG-Net's, class 0 = background and [0, 10); sgcli: class 0 = background only).")] = "fsg",
    patch: Annotated[str, typer.Option(help=f"Target patch of a grasp: {' or '.join(PATCHES)} (fsg: opening/6 x jaw/2; sgcli: opening/3 x jaw/2).")] = "fsg",
    grasp_maps: Annotated[str, typer.Option(help=f"Angle and width maps from the grasps of: {' or '.join(MAPS)} (all: every object's, FSG-Net's).")] = "all",
    selection: Annotated[str, typer.Option(help=f"Grasps drawn per object: {' or '.join(SELECTIONS)} (stride: FSG-Net's score filter and stride subsample of 300; top: the 300 best).")] = "stride",
    augment: Annotated[str, typer.Option(help=f"Augmentation: {', '.join(AUGMENTATIONS)} (fsg: zoom 1-1.35 and rotation +-5 degrees; flip: flips and translation; rotate: flips, zoom and any rotation).")] = "fsg",
    upsample: Annotated[str | None, typer.Option(help=f"Decoder upsampling: {' or '.join(UPSAMPLE)} (default: the preset's, bilinear as FSG-Net).")] = None,
    lr_schedule: Annotated[str | None, typer.Option(help=f"Learning rate over the epochs: {' or '.join(LR_SCHEDULES)} (default: the preset's; cpu: cosine, paper: constant).")] = None,
    depth_fill: Annotated[choice(DEPTH_FILLS), typer.Option(help="Missing depth in the heads' input: inpaint (GG-CNN's Navier-Stokes inpainting) or median (the frame's median, before the option).")] = "inpaint",
    force: Annotated[bool, typer.Option(help="Train afresh over an existing checkpoint instead of resuming it.")] = False,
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
    """Train the three UNet heads on depth + the chosen candidate's heatmap (never runs a segmentator)."""
    reader = open_dataset(dataset, resolve_root(dataset, root), camera=camera, split_file=split_file, grasp_assignment=grasp_assignment)
    chosen = tuple(h.strip() for h in heads.split(",") if h.strip())
    request = TrainHeadsRequest(
        reader, cache, split, preset, epochs, chosen, heatmap, shots, seed, segmentator,
        embedder, out, batch_size, lr, device, loss_region, validation_fraction, keep,
        width_classes, patch, grasp_maps, selection, augment, upsample, lr_schedule, force, depth_fill,
    )  # fmt: skip
    say = err_console if as_json else console  # --json: stdout holds the JSON only
    with progress_bar("train") as bar:
        # One bar over the epochs (each batch trains every head; a resumed run starts part-way).
        def progress(head, epoch, step, steps, loss):
            bar(epoch * steps + step, epochs * steps, f"epoch {epoch + 1}/{epochs} {head} loss {loss:.4f}")

        def epoch_report(head, epoch, figures, collapse):
            shown = ", ".join(f"{k} {v:.3f}" for k, v in figures.items())
            note = f" [collapsed: {collapse}]" if collapse else ""
            say.print(f"{head:8s} epoch {epoch + 1}/{epochs}: held out {shown}{note}", highlight=False, markup=False)

        summary = run_train_heads(request, progress, epoch_report)
    checkpoint = summary.checkpoint
    warning = checkpoint.warning()
    if as_json:
        per_head = {
            head: {
                "epochs": checkpoint.epochs.get(head, 0),
                "losses": checkpoint.losses.get(head, []),
                "best_epoch": checkpoint.best_epoch.get(head),
                "validation": checkpoint.validation.get(head, []),
                "collapsed": checkpoint.collapsed.get(head),
            }
            for head in chosen
        }
        payload = {"checkpoint": str(summary.path), "samples": summary.samples, "preset": preset,
                   "heatmap": heatmap, "heads": per_head, "warning": warning or None}  # fmt: skip
        typer.echo(json.dumps(payload, indent=2))
    for head in chosen:
        losses = checkpoint.losses.get(head, [])
        trend = f"{losses[0]:.4f} -> {losses[-1]:.4f}" if losses else "no epoch run"
        best = checkpoint.best_epoch.get(head)
        say.print(f"{head:8s} {checkpoint.epochs.get(head, 0)} epochs, loss {trend}, best held-out epoch {best}")
    say.print(f"{summary.path}: {summary.samples} samples, preset {preset}, heatmap {heatmap}", markup=False, highlight=False)
    if warning:
        err_console.print(f"warning: {warning}", highlight=False, soft_wrap=True, markup=False)
