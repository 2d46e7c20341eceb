"""A disk that fills during ``propose`` (issue 14): one line and exit 2, never HDF5's chained
tracebacks or a crashed interpreter, no ``.tmp`` left behind; after space is freed the run
resumes and writes the file an undisturbed run writes.

The full disk is a small tmpfs mounted over a folder, which needs root; elsewhere it is skipped.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

CANDIDATES = "graspnet-kinect/candidates-classic.h5"


def sgcli(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sgcli", "--quiet", *map(str, args)], capture_output=True, text=True)


def mount_tmpfs(folder: Path, size: str, remount: bool = False) -> bool:
    options = f"remount,size={size}" if remount else f"size={size}"
    return subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True).returncode == 0


@pytest.fixture
def small_disk(tmp_path):
    folder = tmp_path / "small-disk"
    folder.mkdir()
    if not mount_tmpfs(folder, "48k"):
        pytest.skip("mounting a tmpfs needs root")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def one_clean_line(result: subprocess.CompletedProcess, needle: str) -> None:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr and "Exception ignored" not in result.stderr, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], result.stderr


def test_a_full_disk_is_one_line_and_the_run_resumes_once_space_is_free(tmp_path, small_disk):
    root = tmp_path / "ds"
    made = sgcli("synth", root, "--scenes", 2, "--frames", 2, "--classes", 8, "--size", "96x72", "--seed", 3)
    assert made.returncode == 0, made.stderr
    reference = sgcli("propose", "graspnet", "--root", root, "--cache", tmp_path / "ref")
    assert reference.returncode == 0, reference.stderr

    # the first chunk does not fit: plain file I/O meets the full disk
    one_clean_line(sgcli("propose", "graspnet", "--root", root, "--cache", small_disk), "no space left on the device")
    assert not list(small_disk.rglob("*.tmp"))
    assert not (small_disk / CANDIDATES).exists()

    # the chunks fit, the joined file would not: refused before HDF5 writes it
    assert mount_tmpfs(small_disk, "200k", remount=True)
    one_clean_line(sgcli("propose", "graspnet", "--root", root, "--cache", small_disk), "MiB free on its disk")
    assert not list(small_disk.rglob("*.tmp"))
    assert not (small_disk / CANDIDATES).exists()

    assert mount_tmpfs(small_disk, "16m", remount=True)
    resumed = sgcli("propose", "graspnet", "--root", root, "--cache", small_disk)
    assert resumed.returncode == 0, resumed.stderr
    assert (small_disk / CANDIDATES).read_bytes() == (tmp_path / "ref" / CANDIDATES).read_bytes()
    assert not list(small_disk.rglob("*.partial"))


def test_a_full_temporary_disk_during_evaluate_is_one_clear_error(small_disk, monkeypatch):
    # evaluate's COCO parts wait in unlinked temporary files: a full TMPDIR is an SgcliError
    # naming it (one line and exit 2 at the CLI), and nothing is left on that disk.
    import numpy as np

    from sgcli.errors import SgcliError
    from sgcli.metrics.coco import CocoCollector

    monkeypatch.setattr("tempfile.tempdir", str(small_disk))
    collector = CocoCollector()
    rng = np.random.default_rng(0)
    try:
        with pytest.raises(SgcliError, match="cannot hold the COCO files' parts.*TMPDIR"):
            for i in range(2000):
                mask = rng.random((120, 160)) > 0.5  # a noisy mask: a long RLE
                collector.add(f"frame{i}", 1, [mask], None, 0.0)
    finally:
        collector.close()  # (an open file keeps the tmpfs busy)
    assert not list(small_disk.iterdir())


def fill(folder: Path) -> None:
    """Take every free byte of the small disk (a filler file written until the disk refuses)."""
    import os

    fd = os.open(folder / "filler", os.O_WRONLY | os.O_CREAT)
    try:
        while os.write(fd, b"\0" * 512):
            pass
    except OSError:
        pass
    finally:
        os.close(fd)


def test_a_full_disk_under_every_writer_is_named_as_such(tmp_path, small_disk):
    # train-heads' checkpoint, evaluate's report, grasp's overlay and support add's pictures:
    # one line that says the disk is full (not libpng's "Write Error" or a folder's permissions),
    # exit 2, and nothing half-written left on the disk
    root, cache = tmp_path / "ds", tmp_path / "cache"
    common = ["--root", root, "--cache", cache]
    steps = [
        ("synth", root, "--scenes", 4, "--frames", 2, "--classes", 8, "--size", "96x72", "--seed", 3),
        ("propose", "graspnet", *common),
        ("score", "graspnet", *common, "--split", "train", "-n", 6),
        ("evaluate", "graspnet", *common, "--split", "train"),
    ]
    for step in steps:
        done = sgcli(*step)
        assert done.returncode == 0, (step, done.stderr)
    frame = root / "scenes/scene_0000/kinect"
    mask = tmp_path / "mask.png"
    import cv2

    label = cv2.imread(str(frame / "label/0000.png"), -1)
    cv2.imwrite(str(mask), ((label == label.max()) * 255).astype("uint8"))
    fill(small_disk)
    before = sorted(p.name for p in small_disk.iterdir())
    grasp_in = ["--rgb", frame / "rgb/0000.png", "--depth", frame / "depth/0000.png", "--intrinsics", frame / "meta/0000.mat"]
    support = ["--support", f"{frame / 'rgb/0001.png'}:{mask}"]
    commands = [
        ("train-heads", "graspnet", *common, "--epochs", 1, "--validation-fraction", 0, "--out", small_disk / "new.pt"),
        ("evaluate", "graspnet", *common, "--split", "train", "--report", small_disk / "report"),
        ("grasp", *grasp_in, *support, "--out", tmp_path / "grasp.json", "--overlay", small_disk / "o.png"),
        ("support", "add", "mug", frame / "rgb/0000.png", "--mask", mask, "--supports-dir", small_disk / "supports"),
    ]
    for command in commands:
        result = sgcli(*command)
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        # the one error line (evaluate warns of the split's empty class before it)
        errors = [line for line in result.stderr.strip().splitlines() if not line.startswith("warning: ")]
        assert len(errors) == 1 and "no space left on the device" in errors[0], result.stderr
        left = sorted(p.name for p in small_disk.rglob("*") if p.is_file() and p.name != "filler")
        assert not left, (command[0], left)
    assert sorted(p.name for p in small_disk.iterdir() if p.is_file()) == [n for n in before if n == "filler"]
