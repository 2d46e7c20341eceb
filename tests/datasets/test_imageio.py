"""Reading pngs: a damaged file is one DataError, and libpng's own lines never reach stderr."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest

from sgcli.datasets.imageio import read_depth_mm, read_rgb
from sgcli.errors import DataError


def _corrupt_png(path, image) -> None:
    cv2.imwrite(str(path), image)
    data = bytearray(path.read_bytes())
    start = data.index(b"IDAT") + 6
    data[start : start + 16] = bytes(16)
    path.write_bytes(bytes(data))


def test_a_damaged_png_is_one_error_and_libpng_prints_nothing(tmp_path, capfd):
    rgb, depth = tmp_path / "rgb.png", tmp_path / "depth.png"
    generator = np.random.default_rng(0)
    _corrupt_png(rgb, generator.integers(0, 255, (40, 50, 3), dtype=np.uint8))
    _corrupt_png(depth, generator.integers(1, 5000, (40, 50), dtype=np.uint16))
    capfd.readouterr()
    assert cv2.imread(str(rgb)) is None
    assert "libpng" in capfd.readouterr().err  # what OpenCV alone prints
    for path, read in ((rgb, read_rgb), (depth, read_depth_mm)):
        with pytest.raises(DataError, match=path.name):
            read(path)
    assert capfd.readouterr().err == ""


def test_reads_in_threads_keep_other_output_and_restore_stderr(tmp_path, capfd):
    """The index decodes labels in a thread pool: the counted redirection must end with the
    last reader, keep what others wrote meanwhile, and give descriptor 2 back."""
    good, bad = tmp_path / "good.png", tmp_path / "bad.png"
    image = np.random.default_rng(1).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    cv2.imwrite(str(good), image)
    _corrupt_png(bad, image)

    def read(i: int) -> bool:
        if i % 7 == 0:
            os.write(2, b"another thread's line\n")
        try:
            return read_rgb(good if i % 2 else bad) is not None
        except DataError:
            return False

    capfd.readouterr()
    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(read, range(40)))
    os.write(2, b"after\n")
    assert results == [bool(i % 2) for i in range(40)]
    err = capfd.readouterr().err
    assert "libpng" not in err
    assert err.count("another thread's line\n") == 6 and err.endswith("after\n")
