"""``sgcli grasp``: one RGB-D frame for a robot, the grasp on the target the supports show."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from sgcli.cli._console import console, err_console, warn_collapsed
from sgcli.cli.options import (
    DEFAULT_SUPPORTS,
    DebugOpt,
    DeviceOpt,
    EmbedderOpt,
    HubnessOpt,
    JsonOpt,
    QuietOpt,
    SamModelOpt,
    SegmentatorOpt,
    SupportsDirOpt,
)
from sgcli.datasets.camera import (
    check_intrinsics,
    read_depth,
    read_intrinsics,
    resolve_depth_factor,
)
from sgcli.datasets.imageio import check_image_suffix, read_rgb
from sgcli.errors import SgcliError
from sgcli.store.atomic import atomic_write_text, check_writable

#: exit code when there is no grasp in metres: the target is not in the scene (multi-instance
#: threshold), no grasp of it fits the gripper, or none has valid depth
NOT_FOUND = 3

def grasp(
    rgb: Annotated[Path, typer.Option(help="Scene colour image (png).")],
    depth: Annotated[Path, typer.Option(help="Registered depth: uint16 png in mm, or .npy in metres.")],
    intrinsics: Annotated[Path, typer.Option(help="K.json, GraspNet meta.mat or camK.npy.")],
    support: Annotated[list[str], typer.Option(help="image.png:mask.png, or a support set name / folder (repeatable).")],
    out: Annotated[Path, typer.Option(help="The grasp as JSON (-: on stdout, the summary line on stderr).")] = Path("grasp.json"),
    overlay: Annotated[Path | None, typer.Option(help="Also write a PNG of the decision.")] = None,
    segmentator: SegmentatorOpt = "classic",
    embedder: EmbedderOpt = "handcrafted",
    heads: Annotated[Path | None, typer.Option(help="Heads checkpoint (without: --grasp-rule).")] = None,
    grasp_rule: Annotated[str, typer.Option(help="Without heads: search (every part of the mask) or axis (through its centre).", metavar="<search|axis>")] = "search",
    threshold: Annotated[float | None, typer.Option(help="Similarity below which the target is 'not found' (exit 3).")] = None,
    hubness: HubnessOpt = "none",
    max_opening: Annotated[float, typer.Option(help="Gripper stroke in metres: wider grasps are passed over for the next-best (none fits: exit 3).")] = 0.08,
    finger_depth: Annotated[float, typer.Option(help="Metres the fingertips may reach below the object's top; grasp depth = min(height / 2, this).")] = 0.03,
    sam_checkpoint: Annotated[Path | None, typer.Option(help="SAM checkpoint for --segmentator sam.")] = None,
    sam_model: SamModelOpt = "vit_h",
    checkpoint: Annotated[Path | None, typer.Option(help="PMF / DINO checkpoint for --embedder pmf|dino.")] = None,
    supports_dir: SupportsDirOpt = DEFAULT_SUPPORTS,
    depth_factor: Annotated[float | None, typer.Option(help="Depth png units per metre (default: the meta.mat's factor_depth, else 1000).")] = None,
    device: DeviceOpt = "cpu",
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Find the target shown by the supports in one RGB-D frame and return a grasp in metres (exit 0; 3 = not found, no valid depth at its grasps, or none fits the gripper)."""
    from sgcli.pipeline import Pipeline
    from sgcli.support import load_supports

    check_writable(out, "--out")  # both outputs are refused before either is written
    if overlay is not None:
        check_image_suffix(overlay, "--overlay")
        check_writable(overlay, "--overlay")
    image = read_rgb(rgb)
    K = read_intrinsics(intrinsics)
    depth_m = read_depth(depth, resolve_depth_factor(depth_factor, intrinsics))
    if depth_m.shape != image.shape[:2]:
        raise SgcliError(
            f"{depth}: depth of size {depth_m.shape[::-1]} but {rgb} is {image.shape[1::-1]}; pass the registered depth"
        )
    check_intrinsics(K, intrinsics, image.shape[:2])
    supports = [s for spec in support for s in load_supports(spec, supports_dir)]
    if heads is not None:
        warn_collapsed(heads)
    pipeline = Pipeline(
        segmentator,
        embedder,
        heads,
        threshold,
        device,
        segmentator_options={"sam_checkpoint": sam_checkpoint, "model": sam_model},
        embedder_options={"checkpoint": checkpoint},
        max_opening=max_opening,
        finger_depth=finger_depth,
        hubness=hubness,
        grasp_rule=grasp_rule,
    )
    result = pipeline.grasp(image, depth_m, K, supports)
    payload = json.dumps(result.to_json(), indent=2)
    to_stdout = str(out) == "-"
    if not to_stdout:
        atomic_write_text(out, payload)
    if to_stdout or as_json:
        typer.echo(payload)
    # With the JSON on stdout, the human line goes to stderr so stdout stays one JSON document.
    say = err_console if to_stdout or as_json else console
    wrote = "wrote the JSON to stdout" if to_stdout else f"wrote {out}"
    if overlay is not None:
        from sgcli.datasets.imageio import write_png
        from sgcli.report.drawing import grasp_overlay
        from sgcli.structures import rle as rle_utils

        mask = rle_utils.decode_one(result.mask_rle) if result.mask_rle is not None else None
        write_png(overlay, grasp_overlay(image, mask, result.grasp_px))
    if not result.found:
        say.print(f"not found: {result.reason} ({len(result.candidates)} candidates); {wrote}", markup=False, soft_wrap=True)
        raise typer.Exit(NOT_FOUND)
    g = result.grasp_px
    where = (  # found: always a grasp in metres (without depth at its grasps the target is not found)
        f", grasp point {result.position_m.round(3).tolist()} m ({result.grasp_depth_m:.3f} m below the top), "
        f"opening {result.opening_m:.3f} m, approach {result.approach_source}"
    )
    if result.grasp_rank:
        where += f"; ranked grasp {result.grasp_rank} (the better ones open wider than {max_opening:.3f} m)"
    say.print(
        f"grasp at ({g[0]:.1f}, {g[1]:.1f}) px, {g[2]:+.2f} rad, {g[3]:.1f} px wide ({result.grasp_source}), "
        f"similarity {result.similarity:.3f}{where}; {wrote}",
        markup=False,
        highlight=False,
    )
