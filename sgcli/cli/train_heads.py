"""``sgcli train-heads``: train the quality, angle and width heads on the train split's episodes."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import cache_dir, console, progress_bar
from sgcli.datasets.registry import open_dataset, resolve_root
from sgcli.grasp.heads import HEADS, PRESETS
from sgcli.grasp.train import HEATMAP_SOURCES
from sgcli.stages.train_heads import TrainHeadsRequest, run_train_heads


def train_heads_command(
    dataset: Annotated[str, typer.Argument(help="graspnet or ocid.")],
    split: Annotated[str, typer.Option(help="Split whose episodes train the heads.")] = "train",
    preset: Annotated[str, typer.Option(help=f"Channel widths and grid size: {', '.join(PRESETS)}.")] = "cpu",
    epochs: Annotated[int, typer.Option(help="Train each head to this many epochs (resumes a checkpoint).")] = 10,
    heads: Annotated[str, typer.Option(help="Comma-separated heads to train.")] = ",".join(HEADS),
    heatmap: Annotated[str, typer.Option(help=f"H_q source: {' or '.join(HEATMAP_SOURCES)} (gt: the ground-truth mask).")] = "candidate",
    shots: Annotated[int, typer.Option(help="Shots of the episodes file to train on.")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the episodes file, and of training.")] = 0,
    segmentator: Annotated[str, typer.Option(help="Whose candidates (heatmaps).")] = "classic",
    scorer: Annotated[str, typer.Option(help="Whose choices (episodes file).")] = "handcrafted",
    out: Annotated[Path | None, typer.Option(help="Checkpoint path (default: in the cache).")] = None,
    batch_size: Annotated[int | None, typer.Option(help="Batch size (default: the preset's).")] = None,
    lr: Annotated[float | None, typer.Option(help="Adam learning rate (default: the preset's).")] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    root: Annotated[Path | None, typer.Option(help="Dataset root (else GRASPNET_ROOT / OCID_ROOT).", show_default=False)] = None,
    camera: Annotated[str, typer.Option(help="GraspNet camera.")] = "kinect",
    split_file: Annotated[Path | None, typer.Option(help="JSON split file.")] = None,
    cache: Annotated[Path | None, typer.Option(help="Cache folder (else SGCLI_CACHE, else ./cache).", show_default=False)] = None,
) -> None:
    """Train the three UNet heads on depth + the chosen candidate's heatmap (never runs a segmentator)."""
    reader = open_dataset(dataset, resolve_root(dataset, root), camera=camera, split_file=split_file)
    chosen = tuple(h.strip() for h in heads.split(",") if h.strip())
    request = TrainHeadsRequest(
        reader, cache_dir(cache), split, preset, epochs, chosen, heatmap, shots, seed, segmentator,
        scorer, out, batch_size, lr, device,
    )  # fmt: skip
    with progress_bar("train") as bar:
        # One bar over every head and epoch (a resumed run starts part-way along it).
        head_index = {h: i for i, h in enumerate(chosen)}

        def progress(head, epoch, step, steps, loss):
            done = (head_index[head] * epochs + epoch) * steps + step
            bar(done, len(chosen) * epochs * steps, f"{head} epoch {epoch + 1}/{epochs} loss {loss:.4f}")

        summary = run_train_heads(request, progress)
    checkpoint = summary.checkpoint
    for head in chosen:
        losses = checkpoint.losses.get(head, [])
        trend = f"{losses[0]:.4f} -> {losses[-1]:.4f}" if losses else "no epoch run"
        console.print(f"{head:8s} {checkpoint.epochs.get(head, 0)} epochs, loss {trend}")
    console.print(f"{summary.path}: {summary.samples} samples, preset {preset}, heatmap {heatmap}")
