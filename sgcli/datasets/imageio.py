"""Reading dataset images with checks that turn bad files into one clear line.

OpenCV decodes pngs with libpng, whose default handlers print ``libpng error: ...`` (a damaged
file) or ``libpng warning: ...`` (e.g. an incorrect sRGB profile in a file that reads fine)
straight to file descriptor 2, before sgcli's own one line. :func:`imread_quietly` keeps those
lines off the terminal: the damaged file becomes sgcli's ``DataError``, and the warnings about
readable files say nothing the user can act on.
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np

from sgcli.errors import DataError

_quiet_lock = threading.Lock()
_quiet_readers = 0  # reads inside the redirection: the first one opens it, the last one closes it
_quiet_saved: tuple[int, object] | None = None  # the real descriptor 2 and the file standing in


@contextmanager
def _libpng_quiet() -> Iterator[None]:
    """Descriptor 2 into a temporary file while OpenCV decodes; then back, and every captured
    line that is not libpng's written out (another thread's output is delayed, never lost).

    Threads decode at once (the instance index reads labels in a pool), so the redirection is
    counted: it opens with the first reader and closes with the last one.
    """
    global _quiet_readers, _quiet_saved
    with _quiet_lock:
        if _quiet_readers == 0:
            try:
                sys.stderr.flush()
                capture = tempfile.TemporaryFile()
                saved = os.dup(2)
                os.dup2(capture.fileno(), 2)
                _quiet_saved = (saved, capture)
            except (OSError, ValueError):  # no descriptor 2 to borrow: this read prints as is
                _quiet_saved = None
        _quiet_readers += 1
    try:
        yield
    finally:
        with _quiet_lock:
            _quiet_readers -= 1
            if _quiet_readers == 0 and _quiet_saved is not None:
                saved, capture = _quiet_saved
                _quiet_saved = None
                os.dup2(saved, 2)
                os.close(saved)
                capture.seek(0)
                kept = [line for line in capture.read().splitlines(keepends=True) if not line.startswith(b"libpng ")]
                capture.close()
                if kept:
                    os.write(2, b"".join(kept))


def imread_quietly(path: Path, flags: int) -> np.ndarray | None:
    """``cv2.imread`` without libpng's own lines on stderr (None for an unreadable file)."""
    with _libpng_quiet():
        return cv2.imread(str(path), flags)


def _read(path: Path, flags: int) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: file not found; check the dataset root and its layout")
    image = imread_quietly(path, flags)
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
    image = _read(path, cv2.IMREAD_COLOR)
    if image.dtype != np.uint8:
        raise DataError(
            f"{path}: colour image of dtype {image.dtype}, expected 8-bit; replace the file"
        )
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


def read_depth_mm(path: Path, factor: float = 1000.0) -> np.ndarray:
    """A uint16 depth png (millimetres by default) -> (H, W) float32 metres, 0 -> NaN.

    Read unchanged: PIL would decode 16-bit pngs as int32.
    """
    check_depth_factor(factor, path)
    image = _read(path, cv2.IMREAD_UNCHANGED)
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
    image = _read(path, cv2.IMREAD_UNCHANGED)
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
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise DataError(f"{path}: cannot create its folder ({exc}); pass a writable path") from None
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    if not cv2.imwrite(str(path), image):
        raise DataError(f"{path}: could not write the image; check the folder is writable")
