"""``sgcli support add``: reusable support sets (pictures of a target with its mask)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console
from sgcli.cli.options import (
    DEFAULT_SUPPORTS,
    DebugOpt,
    DeviceOpt,
    QuietOpt,
    SamModelOpt,
    SupportsDirOpt,
)

app = typer.Typer(help="Reusable support sets (pictures of a target with masks).", no_args_is_help=True)


@app.command("add")
def support_add(
    name: Annotated[str, typer.Argument(help="Name of the support set, e.g. mug.")],
    image: Annotated[Path, typer.Argument(help="A picture of the target.")],
    mask: Annotated[Path | None, typer.Option(help="The target's mask (png, non-zero = target).")] = None,
    box: Annotated[str | None, typer.Option(help="x,y,w,h box around the target (SAM box prompt with --sam-checkpoint).")] = None,
    sam_checkpoint: Annotated[Path | None, typer.Option(help="SAM checkpoint for the box prompt.")] = None,
    sam_model: SamModelOpt = "vit_h",
    supports_dir: SupportsDirOpt = DEFAULT_SUPPORTS,
    device: DeviceOpt = "cpu",
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Add a picture (and its mask) to a reusable support set."""
    from sgcli.support import add_support, parse_box

    folder = add_support(
        supports_dir, name, image, mask, parse_box(box) if box else None, sam_checkpoint, sam_model, device
    )
    n = len(json.loads((folder / "support.json").read_text())["pictures"])
    console.print(f"{folder}: {n} picture(s); use it with --support {name}")
