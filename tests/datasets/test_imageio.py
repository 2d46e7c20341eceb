"""Reading images: OpenCV's pixels, a damaged file is one DataError, and nothing (libpng's own
lines included) reaches stderr."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest

from sgcli.datasets.imageio import decode_image, read_depth_mm, read_label, read_rgb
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


def test_reads_in_threads_leave_descriptor_2_to_the_other_threads(tmp_path, capfd):
    """The index decodes labels in a thread pool while other threads may print: their lines
    reach stderr whole and in time, and the damaged files add nothing (borrowing descriptor 2
    to hide libpng's lines once lost a line written inside libpng's two writes)."""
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
        results = list(pool.map(read, range(400)))
    os.write(2, b"after\n")
    assert results == [bool(i % 2) for i in range(400)]
    assert capfd.readouterr().err == "another thread's line\n" * 58 + "after\n"


def _written(path, image) -> None:
    assert cv2.imwrite(str(path), image)


@pytest.mark.parametrize(
    "kind", ["grey8", "grey16", "colour", "colour_alpha", "one_bit", "palette", "palette_alpha"]
)
def test_pixels_are_opencvs_in_both_modes(tmp_path, kind):
    """decode_image is cv2.imread (IMREAD_COLOR / IMREAD_UNCHANGED) in RGB order, mode by mode."""
    from PIL import Image

    generator = np.random.default_rng(2)
    path = tmp_path / f"{kind}.png"
    if kind == "grey8":
        _written(path, generator.integers(0, 256, (30, 40), dtype=np.uint8))
    elif kind == "grey16":
        _written(path, generator.integers(0, 65536, (30, 40), dtype=np.uint16))
    elif kind == "colour":
        _written(path, generator.integers(0, 256, (30, 40, 3), dtype=np.uint8))
    elif kind == "colour_alpha":
        _written(path, generator.integers(0, 256, (30, 40, 4), dtype=np.uint8))
    elif kind == "one_bit":
        Image.fromarray(generator.integers(0, 2, (30, 40)).astype(bool)).save(path)
    else:
        palette = Image.fromarray(generator.integers(0, 5, (30, 40), dtype=np.uint8), mode="P")
        palette.putpalette(generator.integers(0, 256, 256 * 3, dtype=np.uint8).tolist())
        palette.save(path, **({"transparency": 2} if kind == "palette_alpha" else {}))
    colour = cv2.imread(str(path), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(decode_image(path, colour=True), colour[..., ::-1])
    unchanged = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if unchanged.ndim == 3:  # BGR(A) -> RGB(A)
        unchanged = unchanged[..., [2, 1, 0, *range(3, unchanged.shape[2])]]
    ours = decode_image(path, colour=False)
    assert ours.dtype == unchanged.dtype
    np.testing.assert_array_equal(ours, unchanged)


def test_the_real_frames_read_as_opencv_reads_them():
    from pathlib import Path

    realdata = Path(__file__).resolve().parents[2].parent / "shared" / "realdata"
    if not realdata.is_dir():
        pytest.skip("../shared/realdata is not beside the project")
    for path in sorted(realdata.rglob("*.png")):
        unchanged = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if unchanged.ndim == 3:
            unchanged = unchanged[..., ::-1]
        np.testing.assert_array_equal(decode_image(path, colour=False), unchanged)
        np.testing.assert_array_equal(read_rgb(path), cv2.imread(str(path))[..., ::-1])


def test_a_sixteen_bit_colour_label_is_refused_not_cut_to_eight_bits(tmp_path):
    path = tmp_path / "label.png"
    _written(path, np.full((10, 12, 3), 300, np.uint16))  # ids above 255 in three equal channels
    with pytest.raises(DataError, match="16-bit colour png; save labels"):
        read_label(path)
    assert read_rgb(path).dtype == np.uint8  # a picture keeps OpenCV's high byte


def test_a_jpeg_picture_is_turned_by_its_exif_orientation_as_opencv_turns_it(tmp_path):
    """Support pictures from a phone: the EXIF orientation applies to colour reads (IMREAD_COLOR)."""
    from PIL import Image

    image = np.zeros((30, 50, 3), np.uint8)
    image[:10, :20] = (255, 0, 0)
    image[10:, 20:] = (0, 200, 50)
    picture = Image.fromarray(image)
    exif = picture.getexif()
    exif[0x0112] = 6  # rotated 90 degrees clockwise
    path = tmp_path / "phone.jpg"
    picture.save(path, exif=exif, quality=95)
    ours = read_rgb(path)
    assert ours.shape == (50, 30, 3)
    np.testing.assert_array_equal(ours, cv2.imread(str(path))[..., ::-1])
