"""``sgcli synth``: write the synthetic GraspNet-layout dataset (the embedded default)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console, progress_bar
from sgcli.cli.options import DebugOpt, QuietOpt, choice
from sgcli.datasets.synth import (
    FAMILIES,
    GRASP_LABELS,
    SynthConfig,
    generate_synthetic,
    parse_size,
)


def synth(
    root: Annotated[Path, typer.Argument(help="Folder to write the dataset into (created).")],
    scenes: Annotated[int, typer.Option(help="Number of scenes.")] = 4,
    frames: Annotated[int, typer.Option(help="Frames per scene (the same objects re-arranged).")] = 4,
    classes: Annotated[int, typer.Option(help="Number of object classes (at least 6).")] = 8,
    size: Annotated[str, typer.Option(help="Image size WxH in pixels.")] = "320x240",
    seed: Annotated[int, typer.Option(help="Seed: the same seed writes the same dataset.")] = 0,
    families: Annotated[
        choice(FAMILIES),
        typer.Option(
            help="Shape families: basic (box, cylinder, dome, bar; novel prism, ring, L-block), "
            "parts (objects with parts: mug, bottle, tool, bowl; novel T-block, pan, cup) or mixed (both)."
        ),
    ] = "basic",
    grasp_labels: Annotated[
        choice(GRASP_LABELS),
        typer.Option(
            help="Grasp labels: family (each shape family's rule) or analytic (friction-cone "
            "analysis with a Franka-sized gripper, scored 1.1 - mu as GraspNet)."
        ),
    ] = "family",
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Write procedural RGB-D tabletop scenes in the GraspNet-1B layout, with a split file."""
    width, height = parse_size(size)
    config = SynthConfig(
        scenes=scenes, frames=frames, classes=classes, width=width, height=height, seed=seed,
        families=families, grasp_labels=grasp_labels,
    )  # fmt: skip
    with progress_bar("synth") as progress:
        summary = generate_synthetic(root, config, progress)
    console.print(
        f"wrote {summary.scenes} scenes x {summary.frames} frames ({width}x{height}) to {summary.root}: "
        f"{summary.classes} classes, {summary.instances} object instances, {summary.grasps} grasps, "
        f"{summary.bytes_written / 1e6:.1f} MB"
    )
    for name, scene_ids in summary.splits.items():
        console.print(f"  split {name:<8} scenes {', '.join(str(s) for s in scene_ids)}")
    console.print(f"read it with: sgcli data info graspnet --root {summary.root}")
