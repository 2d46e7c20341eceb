"""Reusable support sets: a folder of pictures of one target, each with its mask.

``sgcli support add NAME IMAGE (--mask M.png | --box x,y,w,h)`` builds
``<dir>/<NAME>/`` (``--dir``, else ``SGCLI_SUPPORTS``, else ``./supports``)::

    support.json      {"name": ..., "pictures": [{"image": "000.png", "mask": "000.mask.png", "source": ...}]}
    000.png           the picture (RGB)
    000.mask.png      its mask (0 / 255)

A box becomes a mask by SAM's box prompt when a SAM checkpoint is given, and
otherwise by GrabCut seeded by the box (:func:`grabcut_box_mask`, no weights;
``source`` in ``support.json`` says which). ``--support NAME`` (or a folder
path) loads the set; ``--support image.png:mask.png`` takes one pair directly.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np

from sgcli.datasets.imageio import decode_image, read_rgb, write_png
from sgcli.errors import ConfigError, DataError, SgcliError, warn
from sgcli.segment.grabcut import grabcut_foreground
from sgcli.store.atomic import atomic_write_text, check_writable
from sgcli.structures.supports import SupportPicture


def supports_dir(option: Path | None) -> Path:
    return Path(option) if option is not None else Path(os.environ.get("SGCLI_SUPPORTS", "supports"))


def parse_box(text: str) -> tuple[float, float, float, float]:
    try:
        x, y, w, h = (float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--box {text!r}: expected x,y,w,h in pixels, e.g. 120,80,60,40") from None
    if w <= 0 or h <= 0:
        raise ConfigError(f"--box {text!r}: width and height must be positive")
    return x, y, w, h


#: GrabCut iterations of a box support without SAM
GRABCUT_ITERATIONS = 5


def box_rectangle(shape: tuple[int, int], box: tuple[float, float, float, float]) -> np.ndarray:
    """(H, W) bool: the box itself, clipped to the image."""
    x, y, w, h = box
    out = np.zeros(shape, bool)
    out[max(0, int(round(y))) : int(round(y + h)), max(0, int(round(x))) : int(round(x + w))] = True
    return out


def grabcut_box_mask(rgb: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    """A weight-free mask of the object in a box: OpenCV's GrabCut seeded by the box.

    Outside the box is background, inside "probably foreground"; GrabCut
    (Rother et al. 2004) fits colour models of both and cuts the box along
    colour edges. The largest connected part is kept and its holes filled
    (an object is one piece). The same box gives the same mask
    (``sgcli.segment.grabcut`` seeds OpenCV's RNG). When the
    cut leaves less than 5 % of the box (a box on a uniform colour), the box
    itself is the mask.

    Args:
        rgb: (H, W, 3) uint8; box: x, y, w, h in pixels.

    Returns:
        (H, W) bool.
    """
    rect = box_rectangle(rgb.shape[:2], box)
    if rect.sum() < 16 or rect.all():
        return rect
    ys, xs = np.nonzero(rect)
    x0, y0 = int(xs.min()), int(ys.min())
    w, h = int(xs.max()) - x0 + 1, int(ys.max()) - y0 + 1
    # GrabCut on a window around the box: the background model needs the box's surroundings
    pad = max(w, h) // 2 + 8
    H, W = rect.shape
    wx0, wy0 = max(0, x0 - pad), max(0, y0 - pad)
    wx1, wy1 = min(W, x0 + w + pad), min(H, y0 + h + pad)
    fg = grabcut_foreground(rgb[wy0:wy1, wx0:wx1], rect=(x0 - wx0, y0 - wy0, w, h), iterations=GRABCUT_ITERATIONS)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    if n <= 1 or stats[1:, cv2.CC_STAT_AREA].max() < 0.05 * w * h:
        return rect
    fg = comp == 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    contours, _ = cv2.findContours(fg.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    filled = np.zeros(fg.shape, np.uint8)
    cv2.drawContours(filled, contours, -1, 1, thickness=cv2.FILLED)
    out = np.zeros(rect.shape, bool)
    out[wy0:wy1, wx0:wx1] = filled.astype(bool)
    return out & rect


#: a box support's mask covering at least this share of its box is the box, not an object in it
BOX_FILLED = 0.9


def box_mask_warning(mask: np.ndarray, box: tuple[float, float, float, float], shape: tuple[int, int]) -> str | None:
    """One line when a box support's mask is (nearly) its whole box: GrabCut found no object
    boundary inside it (a box of empty table, or one drawn tight with no background to model), so
    the support would show the background as much as the object. None otherwise."""
    rect = box_rectangle(shape, box)
    if not rect.any():
        return None
    share = float((mask & rect).sum()) / float(rect.sum())
    if share < BOX_FILLED:
        return None
    shown = ",".join(f"{v:g}" for v in box)
    return (
        f"box {shown}: its mask covers {100 * share:.0f} % of the box, so it is the box, not an object in it "
        "(empty table, or a box with no margin); draw the box around the object with some background, "
        "or pass --mask"
    )


def read_mask(path: Path) -> np.ndarray:
    """A mask image (any non-zero pixel, in any channel, is the target) -> (H, W) bool."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: mask file not found")
    image = decode_image(path, colour=False)
    if image is None:
        raise DataError(f"{path}: not a readable image; pass a png mask (non-zero = target)")
    if image.ndim == 3:
        image = image[..., :3].max(axis=2)  # colour masks: white or coloured target on black
    return image > 0


def add_support(
    base: Path,
    name: str,
    image: Path,
    mask: Path | None = None,
    box: tuple[float, float, float, float] | None = None,
    sam_checkpoint: Path | None = None,
    sam_model: str = "vit_h",
    device: str = "cpu",
) -> Path:
    """Add one picture to the support set ``name``; returns the set's folder."""
    if (mask is None) == (box is None):
        raise ConfigError("give exactly one of --mask M.png or --box x,y,w,h")
    if not name or "/" in name or name.startswith("."):
        raise ConfigError(f"support name {name!r}: use a plain folder name such as 'mug'")
    rgb = read_rgb(image)
    if mask is not None:
        target = read_mask(mask)
        source = f"mask {Path(mask).name}"
    elif sam_checkpoint is not None:
        from sgcli.segment.sam import load_sam, segment_box

        target = segment_box(load_sam(sam_model, sam_checkpoint, device), rgb, box)
        source = f"SAM {sam_model} box prompt {list(box)}"
    else:
        target = grabcut_box_mask(rgb, box)
        source = f"GrabCut in box {list(box)} (no SAM checkpoint; {GRABCUT_ITERATIONS} iterations, OpenCV seed 0)"
    SupportPicture(rgb, target, str(image))  # validates size and emptiness
    if box is not None:
        message = box_mask_warning(target, box, rgb.shape[:2])
        if message:
            warn(message)
    folder = Path(base) / name
    index_path = folder / "support.json"
    index = read_index(index_path) if index_path.is_file() else {"name": name, "pictures": []}
    if any(_same_picture(folder, p, rgb, target) for p in index["pictures"]):
        return folder  # already there (a rerun after a kill after its commit adds nothing)
    check_writable(folder, "--supports-dir")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SgcliError(f"{folder}: cannot create the support set here ({exc}); pass a writable --supports-dir") from None
    n = len(index["pictures"])
    written = [folder / f"{n:03d}.png", folder / f"{n:03d}.mask.png"]
    try:
        write_png(written[0], rgb)
        write_png(written[1], target.astype(np.uint8) * 255)
        index["pictures"].append({"image": written[0].name, "mask": written[1].name, "source": source, "from": str(image)})
        atomic_write_text(index_path, json.dumps(index, indent=2))
    except SgcliError:  # a full disk: the set stays as it was, no picture outside its index
        for path in written:
            path.unlink(missing_ok=True)
        raise
    return folder


def _same_picture(folder: Path, entry: dict, rgb: np.ndarray, mask: np.ndarray) -> bool:
    """Whether a set's picture is this image with this mask."""
    try:
        return np.array_equal(read_rgb(folder / entry["image"]), rgb) and np.array_equal(
            read_mask(folder / entry["mask"]), mask
        )
    except DataError:
        return False


def read_index(path: Path) -> dict:
    """A set's ``support.json``, checked: a JSON object whose ``pictures`` lists image and mask names."""
    fix = f"fix it, or delete {Path(path).parent} and add its pictures again with `sgcli support add`"
    try:
        index = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(f"{path}: not a readable support.json ({' '.join(str(exc).split())}); {fix}") from None
    pictures = index.get("pictures") if isinstance(index, dict) else None
    if not isinstance(pictures, list) or not all(
        isinstance(p, dict) and isinstance(p.get("image"), str) and isinstance(p.get("mask"), str) for p in pictures
    ):
        raise DataError(f"{path}: no \"pictures\" list of {{\"image\": ..., \"mask\": ...}} entries; {fix}")
    return index


def load_supports(spec: str | Path, base: Path | None = None) -> list[SupportPicture]:
    """Supports from ``image.png:mask.png``, a support folder, or a set name under ``base``."""
    text = str(spec)
    if ":" in text and not Path(text).exists():
        image, mask = text.split(":", 1)
        return [SupportPicture(read_rgb(Path(image)), read_mask(Path(mask)), image)]
    folder = Path(text) if Path(text).is_dir() else supports_dir(base) / text
    index_path = folder / "support.json"
    if not index_path.is_file():
        raise DataError(
            f"{folder}: no support set here (no support.json); create it with `sgcli support add {Path(text).name} IMAGE --mask M.png`"
        )
    index = read_index(index_path)
    return [
        SupportPicture(read_rgb(folder / p["image"]), read_mask(folder / p["mask"]), str(folder / p["image"]))
        for p in index["pictures"]
    ]
