"""Reading dataset images with checks that turn bad files into one clear line.

Images are decoded with Pillow, never with ``cv2.imread``: OpenCV decodes pngs with libpng, whose
default handlers print ``libpng error: ...`` (a damaged file) or ``libpng warning: ...`` (an
incorrect sRGB profile in a file that reads fine) straight to file descriptor 2, before sgcli's
own one line, and silencing them means borrowing descriptor 2 from every thread of the process
(a line another thread wrote inside libpng's message was lost that way). Pillow's decoders write
nothing to stderr; a damaged file is an exception that becomes sgcli's ``DataError``. Pixels are
OpenCV's own (png is lossless: identical arrays); :func:`decode_image` documents the modes.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from PIL import Image, ImageOps

from sgcli.errors import DataError

#: what Pillow raises on a file it cannot decode (truncated or damaged data, not an image at all)
_DECODE_ERRORS = (OSError, SyntaxError, ValueError, EOFError, Image.DecompressionBombError)
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_colour_sixteen_bit(path: Path) -> bool:
    """A png of 16-bit colour samples (IHDR: bit depth 16, colour type 2 or 6), which Pillow
    reduces to 8 bits where OpenCV keeps 16."""
    with open(path, "rb") as stream:
        head = stream.read(26)
    return head[:8] == _PNG_SIGNATURE and head[12:16] == b"IHDR" and head[24] == 16 and head[25] in (2, 6)


def decode_image(path: Path, colour: bool) -> np.ndarray | None:
    """Decode ``path``; None where it is not a readable image.

    ``colour=True`` is ``cv2.IMREAD_COLOR`` in RGB order: 8-bit RGB of any mode (alpha dropped,
    grey and palette expanded, 16-bit samples reduced to their high byte) with the EXIF
    orientation applied. ``colour=False`` is ``cv2.IMREAD_UNCHANGED``: grey as (H, W) uint8 or
    uint16 (1-bit as 0/255), colour as (H, W, 3|4) uint8 in RGB(A) order, palette expanded to its
    colours. A 16-bit colour png, which Pillow cannot hold, is refused rather than read at 8 bits.
    """
    try:
        with Image.open(path) as image:
            if colour:
                image = ImageOps.exif_transpose(image)
                if image.mode in ("I;16", "I;16B", "I;16L", "I"):
                    grey = np.asarray(image).astype(np.uint32) >> 8
                    return np.repeat(grey.astype(np.uint8)[..., None], 3, axis=2)
                return np.asarray(image.convert("RGB"))
            if image.mode in ("I;16", "I;16B", "I;16L"):
                return np.asarray(image).astype(np.uint16)
            if image.mode == "I":  # 32-bit grey (some writers' 16-bit files): keep what fits in 16 bits
                values = np.asarray(image)
                return values.astype(np.uint16) if values.min() >= 0 and values.max() <= 65535 else values
            if image.mode in ("1", "L"):
                return np.asarray(image.convert("L"))
            if image.mode in ("RGB", "RGBA"):
                # only a colour png can hold 16-bit samples: its header is read for those alone
                if image.format == "PNG" and _png_colour_sixteen_bit(path):
                    raise DataError(
                        f"{path}: 16-bit colour png; save labels, masks and depth as single-channel pngs"
                    )
                return np.asarray(image)
            has_alpha = image.mode in ("LA", "PA", "La") or "transparency" in image.info
            return np.asarray(image.convert("RGBA" if has_alpha else "RGB"))
    except _DECODE_ERRORS:
        return None


def _read(path: Path, colour: bool) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: file not found; check the dataset root and its layout")
    image = decode_image(path, colour)
    if image is None:
        raise DataError(f"{path}: not a readable image; re-extract or replace the file")
    return image


#: picture suffixes OpenCV writes
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def check_depth_factor(factor: float, source: Path | str = "--depth-factor") -> None:
    """Refuse a depth factor (png units per metre) that is not a positive finite number."""
    import math

    if not (isinstance(factor, int | float) and math.isfinite(factor) and factor > 0):
        raise DataError(
            f"{source}: depth factor {factor!r} (png units per metre) must be a positive number, "
            "e.g. 1000 for millimetres"
        )


def check_image_suffix(path: Path, option: str) -> None:
    """Refuse, before any work, a picture name OpenCV cannot write."""
    if Path(path).suffix.lower() not in IMAGE_SUFFIXES:
        raise DataError(f"{option} {path}: a picture must end in {', '.join(IMAGE_SUFFIXES)}; rename it")


def read_rgb(path: Path) -> np.ndarray:
    """An 8-bit colour image -> (H, W, 3) uint8 RGB."""
    return _read(path, colour=True)


def read_depth_mm(path: Path, factor: float = 1000.0) -> np.ndarray:
    """A uint16 depth png (millimetres by default) -> (H, W) float32 metres, 0 -> NaN.

    Read unchanged: the 16-bit samples as they are.
    """
    check_depth_factor(factor, path)
    image = _read(path, colour=False)
    if image.ndim != 2 or image.dtype != np.uint16:
        raise DataError(
            f"{path}: depth must be a single-channel uint16 png in millimetres, "
            f"got {image.dtype} with shape {image.shape}; re-export the depth image"
        )
    depth = image.astype(np.float32) / np.float32(factor)
    depth[image == 0] = np.nan
    return depth


def read_label(path: Path) -> np.ndarray:
    """A single-channel label png (8 or 16 bit) -> (H, W) int32."""
    image = _read(path, colour=False)
    if image.ndim == 3:
        # Some tools save label maps as 3 identical channels; anything else is not a label map.
        if not (
            np.array_equal(image[..., 0], image[..., 1])
            and np.array_equal(image[..., 0], image[..., 2])
        ):
            raise DataError(
                f"{path}: label image has differing colour channels, expected one id per pixel"
            )
        image = image[..., 0]
    if image.dtype not in (np.uint8, np.uint16):
        raise DataError(f"{path}: label image of dtype {image.dtype}, expected uint8 or uint16")
    return image.astype(np.int32)


def write_png(path: Path, image: np.ndarray) -> None:
    """Write a png (RGB uint8 (H, W, 3), or single-channel uint8/uint16)."""
    from sgcli.store.atomic import atomic_write_bytes

    path = Path(path)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    # encoded in memory and written by Python: a full disk is then one error that says so,
    # not libpng's "Write Error" on stderr and a half-written picture
    ok, encoded = cv2.imencode(path.suffix.lower() or ".png", image)
    if not ok:
        raise DataError(f"{path}: OpenCV cannot encode a {path.suffix} picture; name it .png")
    atomic_write_bytes(path, encoded.tobytes(), "output path")
