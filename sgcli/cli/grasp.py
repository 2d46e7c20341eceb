"""``sgcli grasp`` (one frame for a robot) and ``sgcli support add`` (reusable support sets)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console
from sgcli.datasets.camera import read_depth, read_intrinsics
from sgcli.datasets.imageio import read_rgb
from sgcli.errors import SgcliError

#: exit code when the target is not in the scene (multi-instance threshold)
NOT_FOUND = 3

support_app = typer.Typer(help="Reusable support sets (pictures of a target with masks).", no_args_is_help=True)


def grasp(
    rgb: Annotated[Path, typer.Option(help="Scene colour image (png).")],
    depth: Annotated[Path, typer.Option(help="Registered depth: uint16 png in mm, or .npy in metres.")],
    intrinsics: Annotated[Path, typer.Option(help="K.json, GraspNet meta.mat or camK.npy.")],
    support: Annotated[list[str], typer.Option(help="image.png:mask.png, or a support set name / folder (repeatable).")],
    out: Annotated[Path, typer.Option(help="The grasp as JSON.")] = Path("grasp.json"),
    overlay: Annotated[Path | None, typer.Option(help="Also write a PNG of the decision.")] = None,
    segmentator: Annotated[str, typer.Option(help="classic or sam.")] = "classic",
    scorer: Annotated[str, typer.Option(help="handcrafted, pmf or dino.")] = "handcrafted",
    heads: Annotated[Path | None, typer.Option(help="Heads checkpoint (without: the mask's minor axis).")] = None,
    threshold: Annotated[float | None, typer.Option(help="Similarity below which the target is 'not found' (exit 3).")] = None,
    sam_checkpoint: Annotated[Path | None, typer.Option(help="SAM checkpoint for --segmentator sam.")] = None,
    sam_model: Annotated[str, typer.Option(help="vit_h, vit_l or vit_b.")] = "vit_h",
    checkpoint: Annotated[Path | None, typer.Option(help="PMF / DINO checkpoint for --scorer pmf|dino.")] = None,
    supports_dir: Annotated[Path | None, typer.Option("--supports-dir", help="Where named support sets live (else SGCLI_SUPPORTS, else ./supports).")] = None,
    depth_factor: Annotated[float, typer.Option(help="Depth png units per metre.")] = 1000.0,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
) -> None:
    """Find the target shown by the supports in one RGB-D frame and return a grasp (exit 0; 3 = not found)."""
    from sgcli.pipeline import Pipeline
    from sgcli.support import load_supports

    image = read_rgb(rgb)
    depth_m = read_depth(depth, depth_factor)
    K = read_intrinsics(intrinsics)
    if depth_m.shape != image.shape[:2]:
        raise SgcliError(
            f"{depth}: depth of size {depth_m.shape[::-1]} but {rgb} is {image.shape[1::-1]}; pass the registered depth"
        )
    supports = [s for spec in support for s in load_supports(spec, supports_dir)]
    pipeline = Pipeline(
        segmentator,
        scorer,
        heads,
        threshold,
        device,
        segmentator_options={"sam_checkpoint": sam_checkpoint, "model": sam_model},
        scorer_options={"checkpoint": checkpoint},
    )
    result = pipeline.grasp(image, depth_m, K, supports)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(json.dumps(result.to_json(), indent=2))
    os.replace(tmp, out)
    if overlay is not None:
        from sgcli.datasets.imageio import write_png
        from sgcli.report.drawing import grasp_overlay
        from sgcli.structures import rle as rle_utils

        mask = rle_utils.decode_one(result.mask_rle) if result.mask_rle is not None else None
        write_png(overlay, grasp_overlay(image, mask, result.grasp_px))
    if not result.found:
        console.print(f"target not found ({len(result.candidates)} candidates); wrote {out}")
        raise typer.Exit(NOT_FOUND)
    g = result.grasp_px
    where = (
        f", centre {result.position_m.round(3).tolist()} m, opening {result.opening_m:.3f} m"
        if result.position_m is not None
        else ", no valid depth at the centre"
    )
    console.print(
        f"grasp at ({g[0]:.1f}, {g[1]:.1f}) px, {g[2]:+.2f} rad, {g[3]:.1f} px wide ({result.grasp_source}), "
        f"similarity {result.similarity:.3f}{where}; wrote {out}"
    )


@support_app.command("add")
def support_add(
    name: Annotated[str, typer.Argument(help="Name of the support set, e.g. mug.")],
    image: Annotated[Path, typer.Argument(help="A picture of the target.")],
    mask: Annotated[Path | None, typer.Option(help="The target's mask (png, non-zero = target).")] = None,
    box: Annotated[str | None, typer.Option(help="x,y,w,h box around the target (SAM box prompt with --sam-checkpoint).")] = None,
    sam_checkpoint: Annotated[Path | None, typer.Option(help="SAM checkpoint for the box prompt.")] = None,
    sam_model: Annotated[str, typer.Option(help="vit_h, vit_l or vit_b.")] = "vit_h",
    supports_dir: Annotated[Path | None, typer.Option("--dir", help="Support sets folder (else SGCLI_SUPPORTS, else ./supports).")] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
) -> None:
    """Add a picture (and its mask) to a reusable support set."""
    from sgcli.support import add_support, parse_box
    from sgcli.support import supports_dir as resolve

    folder = add_support(
        resolve(supports_dir), name, image, mask, parse_box(box) if box else None, sam_checkpoint, sam_model, device
    )
    n = len(json.loads((folder / "support.json").read_text())["pictures"])
    console.print(f"{folder}: {n} picture(s); use it with --support {name}")
