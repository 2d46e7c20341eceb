"""The bad-input corpus (issue 14): inputs a new user gets wrong, over every command.

Each case damages a copy of one finished workspace (a synthetic dataset, its cache through
``propose``, ``score``, ``train-heads`` and ``evaluate``, a support set and one RGB-D frame
for ``grasp``), runs one command and asserts what every bad input must give: exit code 2,
exactly one line on stderr, no traceback, and not one file of the workspace created, changed
or removed. Then the run the message asks for (the fixed value, the file repaired, or
``--force``) must work. Commands run in-process through typer's CliRunner.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
import scipy.io
import torch
from typer.testing import CliRunner

from sgcli.cli import app

runner = CliRunner()
GN = "graspnet"
FRAME = "scenes/scene_0000/kinect"
CANDIDATES = "cache/graspnet-kinect/candidates-classic.h5"
RUN = "cache/graspnet-kinect/classic+handcrafted"
EPISODES = f"{RUN}/episodes-train-1shot-s0.h5"
EMBEDDINGS = f"{RUN}/embeddings.h5"
SUPPORT_EMB = "cache/graspnet-kinect/supports-handcrafted.h5"
INDEX = "cache/index/graspnet-kinect.h5"
HEADS = f"{RUN}/heads-cpu.pt"
RESULTS = f"{RUN}/results/results-train-s0.json"
LONG = "x" * 300  # a file name longer than any file system takes


def invoke(ws: Path, args: list) -> object:
    return runner.invoke(app, ["--quiet", *[str(a).replace("WS", str(ws)) for a in args]])


#: warnings Python's default filters hide from a command-line run (``python -m sgcli``)
HIDDEN_BY_DEFAULT = (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning)


def invoke_as_a_user_sees_it(ws: Path, args: list, capfd) -> tuple[object, list[str]]:
    """``invoke``, and every line a terminal would show on stderr: the CLI's own lines, what C
    libraries (libpng) wrote to file descriptor 2, and the Python warnings a command-line run
    prints (CliRunner captures neither of the last two)."""
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = invoke(ws, args)
    library = capfd.readouterr().err.strip().splitlines()
    python = [f"{w.category.__name__}: {w.message}" for w in caught if not issubclass(w.category, HIDDEN_BY_DEFAULT)]
    return result, [*result.stderr.strip().splitlines(), *library, *python]


@pytest.fixture(scope="module")
def workspace(tmp_path_factory, one_thread) -> Path:
    ws = tmp_path_factory.mktemp("ws")
    common = ["--root", "WS/ds", "--cache", "WS/cache"]
    steps = [
        ["synth", "WS/ds", "--scenes", 4, "--frames", 2, "--classes", 8, "--size", "96x72", "--seed", 3],
        ["propose", GN, *common],
        ["score", GN, *common, "--split", "train", "-n", 6],
        ["train-heads", GN, *common, "--epochs", 1, "--validation-fraction", 0],
        ["evaluate", GN, *common, "--split", "train"],
        ["support", "add", "mug", f"WS/ds/{FRAME}/rgb/0000.png", "--mask", "WS/mask.png", "--supports-dir", "WS/supports"],
    ]
    for args in steps:
        if args[0] == "support":
            label = __import__("cv2").imread(str(ws / "ds" / FRAME / "label" / "0000.png"), -1)
            __import__("cv2").imwrite(str(ws / "mask.png"), ((label == label.max()) * 255).astype(np.uint8))
        result = invoke(ws, args)
        assert result.exit_code == 0, (args, result.output)
    return ws


def tree(folder: Path, skip: str | None = None) -> dict[str, str]:
    """Every file and folder under ``folder`` with a digest of its bytes (but those under ``skip``)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if skip is not None and rel.startswith(skip):
            continue
        out[rel] = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
    return out


@dataclass
class Case:
    """One bad input: ``damage`` prepares it in the workspace copy, ``bad`` is the command, ``good``
    the corrected command, ``repair`` what the message asks for before ``good``."""

    id: str
    kind: str
    bad: list
    good: list | None = None  # None: the bad command after ``repair``
    damage: Callable[[Path], None] | None = None
    repair: Callable[[Path], None] | None = None
    needle: str = ""  # a word the one line must hold (the file or option)
    #: the instance index may be brought up to date first (it re-reads frames whose labels changed)
    updates_index: bool = False
    immutable: bool = False  # ``damage`` makes a folder immutable (chattr +i; skipped where it cannot)


# ---- damage helpers -------------------------------------------------------------------------
def truncate(rel: str, keep: int = 400):
    def damage(ws: Path) -> None:
        path = ws / rel
        path.write_bytes(path.read_bytes()[:keep])

    return damage


def foreign_h5(rel: str):
    def damage(ws: Path) -> None:
        (ws / rel).unlink()
        with h5py.File(ws / rel, "w") as f:
            f["something"] = np.arange(3)

    return damage


def drop_dataset(rel: str, name: str):
    def damage(ws: Path) -> None:
        with h5py.File(ws / rel, "a") as f:
            del f[name]

    return damage


def write(rel: str, content: bytes | str):
    def damage(ws: Path) -> None:
        path = ws / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content.encode() if isinstance(content, str) else content)

    return damage


def depth_file(rel: str, value: float):
    """A depth image at ``rel`` every pixel of which is ``value`` (.npy metres, else uint16 png mm)."""

    def damage(ws: Path) -> None:
        if rel.endswith(".npy"):
            np.save(ws / rel, np.full((72, 96), value, np.float32))
        else:
            cv2.imwrite(str(ws / rel), np.full((72, 96), value, np.uint16))

    return damage


def corrupt_png(source: str, rel: str | None = None):
    """``source`` (a png of the workspace) with bytes of its image data overwritten, at ``rel``
    (default: in place): libpng fails on it and, left alone, prints its own ``libpng error``."""

    def damage(ws: Path) -> None:
        data = bytearray((ws / source).read_bytes())
        start = data.index(b"IDAT") + 4 + 2  # past the chunk type and the zlib header
        data[start : start + 16] = bytes(16)
        (ws / (rel or source)).write_bytes(bytes(data))

    return damage


def chattr(flag: str, rel: str):
    """``chattr +i`` (immutable: unwritable even for root) or ``-i`` on a workspace folder."""

    def change(ws: Path) -> None:
        subprocess.run(["chattr", flag, str(ws / rel)], check=True, capture_output=True)

    return change


def chattr_works() -> bool:
    """Whether this filesystem and user can make a folder immutable (root on ext4, not tmpfs)."""
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        made = subprocess.run(["chattr", "+i", folder], capture_output=True).returncode == 0
        if made:
            subprocess.run(["chattr", "-i", folder], check=True)
            return True
    return False


def delete(*rels: str):
    def repair(ws: Path) -> None:
        for rel in rels:
            path = ws / rel
            shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)

    return repair


def heads_with(change: Callable[[dict], None], rel: str = "bad.pt"):
    def damage(ws: Path) -> None:
        data = torch.load(ws / HEADS, weights_only=True)
        change(data)
        torch.save(data, ws / rel)

    return damage


def other_architecture(data: dict) -> None:
    data["preset"]["quality"] = [2, 4]


def garbage_preset(data: dict) -> None:
    data["preset"] = {"name": "cpu", "quality": "wide", "angle": None, "width": 3}


def no_bins(data: dict) -> None:
    del data["bins"]


def other_dataset(data: dict) -> None:
    data["dataset"] = "ocid"


def repaint_rgbs(ws: Path) -> None:
    """Every colour image of the dataset replaced by other pixels (valid pngs of the same size)."""
    import cv2

    for path in (ws / "ds" / "scenes").glob("scene_*/kinect/rgb/*.png"):
        cv2.imwrite(str(path), 255 - cv2.imread(str(path)))


def meta_without_keys(ws: Path) -> None:
    for mat in (ws / "ds" / FRAME / "meta").glob("*.mat"):
        scipy.io.savemat(str(mat), {"unrelated": np.zeros(2)})
    (ws / "ds" / FRAME / "camK.npy").write_bytes(b"not a numpy file")


def meta_factor(value: float):
    def damage(ws: Path) -> None:
        mat = ws / "ds" / FRAME / "meta" / "0000.mat"
        meta = scipy.io.loadmat(str(mat))
        scipy.io.savemat(str(mat), {"intrinsic_matrix": meta["intrinsic_matrix"], "factor_depth": np.array([[value]])})

    return damage


def nan_rects(ws: Path) -> None:
    for rect in (ws / "ds" / "scenes").glob("scene_*/kinect/rect/*.npy"):
        rows = np.load(rect)
        rows[:, :5] = np.nan
        rows[::2, 0] = np.inf
        np.save(rect, rows)


def split_with_frames(ws: Path) -> None:
    splits = json.loads((ws / "ds" / "splits.json").read_text())
    splits["splits"]["train"]["frames"] = ["scene_0000/kinect/0000"]
    (ws / "splits.json").write_text(json.dumps(splits))


def edit_split(split: str, field: str, value):
    """The split file's ``split`` redefined after the workspace was scored."""

    def damage(ws: Path) -> None:
        path = ws / "ds" / "splits.json"
        splits = json.loads(path.read_text())
        splits["splits"][split][field] = value
        path.write_text(json.dumps(splits))

    return damage


def copy_file(source: str, target: str):
    def damage(ws: Path) -> None:
        shutil.copy2(ws / source, ws / target)

    return damage


def replace_keeping_mtime(rel: str, change: Callable[[Path], None]):
    """``rel`` rewritten by ``change`` to other contents of the same size, its modification time
    set back (as ``cp -p``, ``rsync -t`` and tar do): only its inode change time tells."""

    def damage(ws: Path) -> None:
        import os

        path = ws / rel
        before = path.stat()
        change(path)
        assert path.stat().st_size == before.st_size  # the case is what it says
        os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))

    return damage


def other_pixels_same_size(path: Path) -> None:
    """The png with one pixel changed, written at the same byte count: re-encoded at the
    strongest compression, then padded to the old size with a text chunk before IEND."""
    import struct
    import zlib

    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    image[image.shape[0] // 2, image.shape[1] // 2] += 1
    ok, encoded = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    data, size = encoded.tobytes(), path.stat().st_size
    filler = size - len(data) - 12 - len(b"pad\0")  # a chunk: length, type and CRC, then its text
    assert ok and filler >= 0, (len(data), size)
    body = b"tEXt" + b"pad\0" + b"x" * filler
    chunk = struct.pack(">I", len(body) - 4) + body + struct.pack(">I", zlib.crc32(body))
    path.write_bytes(data[:-12] + chunk + data[-12:])  # IEND is the last 12 bytes


def other_focal(path: Path) -> None:
    meta = scipy.io.loadmat(str(path))
    meta["intrinsic_matrix"] = meta["intrinsic_matrix"] * np.array([[1.1], [1.1], [1.0]])
    scipy.io.savemat(str(path), {k: v for k, v in meta.items() if not k.startswith("__")})


def unknown_depth_fill(data: dict) -> None:
    data["depth_fill"] = "zeros"


def trained_on_other_data(data: dict) -> None:
    data["trained_on"]["data"] = "0" * 32
    data["trained_on"]["episodes"]["split_definition"] = '{"classes": [9]}'


def garble_results(ws: Path) -> None:
    """The results JSON with figures no evaluation gives (a percentage where a share belongs, text)."""
    path = ws / RESULTS
    data = json.loads(path.read_text())
    data["runs"][0]["miou"], data["runs"][0]["ap"] = 57.3, "high"
    path.write_text(json.dumps(data))


def restore(rel: str):
    """Repair: copy the file back from the pristine workspace (``PRISTINE`` is set per case)."""

    def repair(ws: Path) -> None:
        source = PRISTINE[0] / rel
        target = ws / rel
        if target.is_dir():
            shutil.rmtree(target)
        elif target.exists():
            target.unlink()
        shutil.copytree(source, target) if source.is_dir() else shutil.copy2(source, target)

    return repair


PRISTINE: list[Path] = []

# ---- the commands ---------------------------------------------------------------------------
C = ["--root", "WS/ds", "--cache", "WS/cache"]
PROPOSE = ["propose", GN, *C]
SCORE = ["score", GN, *C, "--split", "train", "-n", 6]
TRAIN = ["train-heads", GN, *C, "--epochs", 1, "--validation-fraction", 0]
TRAIN_OUT = ["train-heads", GN, *C, "--epochs", 1, "--validation-fraction", 0, "--out", "WS/new.pt"]
EVALUATE = ["evaluate", GN, *C, "--split", "train"]
SHOW = ["show", GN, *C, "--split", "train", "--out", "WS/show.png"]
GRASP_IN = [
    "--rgb", f"WS/ds/{FRAME}/rgb/0000.png", "--depth", f"WS/ds/{FRAME}/depth/0000.png",
    "--intrinsics", f"WS/ds/{FRAME}/meta/0000.mat", "--supports-dir", "WS/supports",
]  # fmt: skip
GRASP = ["grasp", *GRASP_IN, "--support", "mug", "--out", "WS/grasp.json"]
ADD = ["support", "add", "mug", f"WS/ds/{FRAME}/rgb/0001.png", "--mask", "WS/mask.png", "--supports-dir", "WS/supports"]
VERIFY = ["cache", "verify", f"WS/{CANDIDATES}"]


def swap(command: list, option: str, value) -> list:
    """``command`` with ``option``'s value replaced (or appended)."""
    out = list(command)
    if option in out:
        out[out.index(option) + 1] = value
    else:
        out += [option, value]
    return out


def number_cases() -> list[Case]:
    """Numbers out of range: refused by the requests, readers and pipeline, not by Typer."""
    table = [
        ("train-lr-negative", TRAIN, "--lr", -1, "--lr"),
        ("train-lr-zero", TRAIN, "--lr", 0, "--lr"),
        ("train-lr-nan", TRAIN, "--lr", "nan", "--lr"),
        ("train-epochs-negative", TRAIN, "--epochs", -1, "--epochs"),
        ("train-epochs-zero", TRAIN, "--epochs", 0, "--epochs"),
        ("train-batch-zero", TRAIN, "--batch-size", 0, "--batch-size"),
        ("train-validation-above-one", TRAIN, "--validation-fraction", 1.5, "--validation-fraction"),
        ("train-shots-zero", TRAIN, "--shots", 0, "--shots"),
        ("propose-limit-negative", PROPOSE, "--limit", -3, "--limit"),
        ("propose-min-area-negative", PROPOSE, "--min-area", -1, "--min-area"),
        ("propose-min-inside-above-one", PROPOSE, "--min-inside", 2, "--min-inside"),
        ("score-min-area-negative", SCORE, "--min-area", -1, "--min-area"),
        ("score-min-area-one", SCORE, "--min-area", 1, "--min-area"),
        ("score-shots-zero", SCORE, "--shots", 0, "--shots"),
        ("score-episodes-negative", SCORE, "-n", -5, "--episodes"),
        ("score-threshold-above-one", [*SCORE, "--multi-instance"], "--threshold", 2, "--threshold"),
        ("score-batch-size-zero", SCORE, "--batch-size", 0, "--batch-size"),
        ("score-batch-size-negative", SCORE, "--batch-size", -4, "--batch-size"),
        ("score-crop-margin-negative", SCORE, "--crop-margin", -0.5, "--crop-margin"),
        ("evaluate-shots-zero", EVALUATE, "--shots", "0", "--shots"),
        ("grasp-threshold-above-one", GRASP, "--threshold", 5, "--threshold"),
        ("grasp-max-opening-zero", GRASP, "--max-opening", 0, "--max-opening"),
        ("grasp-finger-depth-negative", GRASP, "--finger-depth", -1, "--finger-depth"),
        ("grasp-depth-factor-zero", GRASP, "--depth-factor", 0, "depth factor"),
        ("grasp-depth-factor-negative", GRASP, "--depth-factor", -1000, "depth factor"),
        # issue 27: values of the wrong type are one line too, not Typer's usage box
        ("score-episodes-fractional", SCORE, "-n", 1.5, "--episodes"),
        ("train-epochs-fractional", TRAIN, "--epochs", 2.5, "--epochs"),
        ("train-lr-inf", TRAIN, "--lr", "inf", "--lr"),
        ("score-seed-negative", SCORE, "--seed", -1, "--seed -1"),
        ("propose-limit-zero", [*PROPOSE, "--force"], "--limit", 0, "--limit"),
        ("score-episodes-beyond-the-disk", SCORE, "-n", 99999999999999, "fewer episodes"),
    ]
    good = {"--threshold": 0.5}  # the commands that need the option get a valid value
    return [
        Case(name, "numbers", swap(cmd, opt, value), swap(cmd, opt, good[opt]) if opt in good and "--multi-instance" in cmd else cmd, needle=needle)
        for name, cmd, opt, value, needle in table
    ]


def cases() -> list[Case]:
    cache_cases = [
        Case("score-candidates-truncated", "caches", SCORE, PROPOSE + ["--force"], truncate(CANDIDATES), needle="candidates-classic.h5"),
        Case("evaluate-candidates-truncated", "caches", EVALUATE, None, truncate(CANDIDATES), restore(CANDIDATES), "candidates-classic.h5"),
        Case("train-candidates-truncated", "caches", TRAIN, None, truncate(CANDIDATES), restore(CANDIDATES), "candidates-classic.h5"),
        Case("propose-candidates-truncated", "caches", PROPOSE, PROPOSE + ["--force"], truncate(CANDIDATES), needle="candidates-classic.h5"),
        Case("score-candidates-foreign", "caches", SCORE, None, foreign_h5(CANDIDATES), restore(CANDIDATES), "not a sgcli.candidates/1"),
        Case("propose-candidates-foreign", "caches", PROPOSE, PROPOSE + ["--force"], foreign_h5(CANDIDATES), needle="--force"),
        Case("score-candidates-no-masks", "caches", SCORE, None, drop_dataset(CANDIDATES, "masks/rle"), restore(CANDIDATES), "masks/rle"),
        Case("verify-candidates-no-masks", "caches", VERIFY, None, drop_dataset(CANDIDATES, "masks/area"), restore(CANDIDATES), "candidates-classic.h5"),
        Case("verify-candidates-truncated", "caches", VERIFY, None, truncate(CANDIDATES), restore(CANDIDATES), "candidates-classic.h5"),
        Case("score-index-truncated", "caches", SCORE, None, truncate(INDEX), delete(INDEX), "graspnet-kinect.h5"),
        Case("evaluate-index-truncated", "caches", EVALUATE, None, truncate(INDEX), delete(INDEX), "graspnet-kinect.h5"),
        Case("score-index-foreign", "caches", SCORE, None, foreign_h5(INDEX), delete(INDEX), "graspnet-kinect.h5"),
        Case("evaluate-episodes-truncated", "caches", EVALUATE, SCORE, truncate(EPISODES), needle="episodes-train"),
        Case("train-episodes-truncated", "caches", TRAIN, None, truncate(EPISODES), restore(EPISODES), "episodes-train"),
        Case("evaluate-episodes-foreign", "caches", EVALUATE, None, foreign_h5(EPISODES), restore(EPISODES), "episodes-train"),
        Case("score-embeddings-truncated", "caches", SCORE, SCORE + ["--force"], truncate(EMBEDDINGS), needle="embeddings.h5"),
        Case("score-support-embeddings-truncated", "caches", SCORE, SCORE + ["--force"], truncate(SUPPORT_EMB), needle="supports-handcrafted.h5"),
        Case("propose-partial-attrs-corrupt", "caches", PROPOSE, PROPOSE + ["--force"],
             write(CANDIDATES + ".partial/attrs.json", '{"schema": "sgcli.cand'), needle="attrs.json"),  # fmt: skip
        Case("propose-partial-chunks-without-attrs", "caches", PROPOSE, PROPOSE + ["--force"],
             write(CANDIDATES + ".partial/chunk-000001.h5", b"\x89HDF"), needle="attrs.json"),  # fmt: skip
        Case("evaluate-heads-truncated", "checkpoints", [*EVALUATE, "--heads", f"WS/{HEADS}"], EVALUATE, truncate(HEADS, 300), needle="heads-cpu.pt"),
        Case("show-frames-changed", "caches", SHOW, None, repaint_rgbs, restore("ds"), "computed from other data"),
        Case("show-frames-changed-heads", "caches", [*SHOW, "--heads", f"WS/{HEADS}"], None, repaint_rgbs, restore("ds"), "--force"),
        Case("score-partial-is-a-file", "caches", SCORE, None, write(EMBEDDINGS + ".partial", "x"), delete(EMBEDDINGS + ".partial"), "partial"),
    ]
    unwritable = [
        Case("propose-cache-under-file", "places", swap(PROPOSE, "--cache", "WS/afile/cache"), PROPOSE, write("afile", "x"), needle="--cache"),
        Case("score-cache-under-file", "places", swap(SCORE, "--cache", "WS/afile/cache"), SCORE, write("afile", "x"), needle="afile"),
        Case("train-out-under-file", "places", [*TRAIN, "--out", "WS/afile/heads.pt"], TRAIN_OUT, write("afile", "x"), needle="--out"),
        Case("evaluate-out-under-file", "places", [*EVALUATE, "--out", "WS/afile/res"], [*EVALUATE, "--out", "WS/res"], write("afile", "x"), needle="--out"),
        Case("evaluate-output-under-file", "places", [*EVALUATE, "--output", "WS/afile/res"], [*EVALUATE, "--output", "WS/res"], write("afile", "x"), needle="--out"),
        Case("evaluate-report-under-file", "places", [*EVALUATE, "--report", "WS/afile/rep"], EVALUATE, write("afile", "x"), needle="--report"),
        Case("grasp-out-under-file", "places", swap(GRASP, "--out", "WS/afile/g.json"), GRASP, write("afile", "x"), needle="--out"),
        Case("grasp-overlay-under-file", "places", [*GRASP, "--overlay", "WS/afile/o.png"], [*GRASP, "--overlay", "WS/o.png"], write("afile", "x"), needle="--overlay"),
        Case("grasp-overlay-not-an-image", "places", [*GRASP, "--overlay", "WS/o.txt"], [*GRASP, "--overlay", "WS/o.png"], needle="--overlay"),
        Case("support-dir-under-file", "places", swap(ADD, "--supports-dir", "WS/afile/s"), ADD, write("afile", "x"), needle="--supports-dir"),
        Case("show-out-under-file", "places", swap(SHOW, "--out", "WS/afile/s.png"), SHOW, write("afile", "x"), needle="--out"),
        Case("show-out-not-an-image", "places", swap(SHOW, "--out", "WS/s.txt"), SHOW, needle="--out"),
        Case("synth-root-under-file", "places", ["synth", "WS/afile/ds", "--scenes", 2, "--frames", 1, "--size", "64x64"],
             ["synth", "WS/ds2", "--scenes", 2, "--frames", 1, "--size", "64x64"], write("afile", "x"), needle="afile"),  # fmt: skip
    ]
    immutable = [
        Case(f"{name}-immutable", "places", command, None, chattr("+i", rel), chattr("-i", rel), needle, immutable=True)
        for name, command, rel, needle in [
            ("propose-cache", PROPOSE + ["--force"], "cache/graspnet-kinect", "--cache"),
            ("score-run-folder", SCORE, RUN, "--cache"),
            ("train-run-folder", swap(TRAIN, "--epochs", 2), RUN, "--cache"),
            ("evaluate-results", EVALUATE, f"{RUN}/results", "results"),
            ("add-support-set", ADD, "supports/mug", "--supports-dir"),
        ]
    ]
    checkpoints = [
        Case("evaluate-heads-other-architecture", "checkpoints", [*EVALUATE, "--heads", "WS/bad.pt"], EVALUATE, heads_with(other_architecture), needle="bad.pt"),
        Case("evaluate-heads-garbage-preset", "checkpoints", [*EVALUATE, "--heads", "WS/bad.pt"], EVALUATE, heads_with(garbage_preset), needle="bad.pt"),
        Case("evaluate-heads-no-bins", "checkpoints", [*EVALUATE, "--heads", "WS/bad.pt"], EVALUATE, heads_with(no_bins), needle="bins"),
        Case("evaluate-heads-other-dataset", "checkpoints", [*EVALUATE, "--heads", "WS/bad.pt"], EVALUATE, heads_with(other_dataset), needle="ocid"),
        Case("grasp-heads-other-architecture", "checkpoints", [*GRASP, "--heads", "WS/bad.pt"], GRASP, heads_with(other_architecture), needle="bad.pt"),
        Case("grasp-heads-garbage-preset", "checkpoints", [*GRASP, "--heads", "WS/bad.pt"], GRASP, heads_with(garbage_preset), needle="bad.pt"),
        Case("grasp-heads-no-bins", "checkpoints", [*GRASP, "--heads", "WS/bad.pt"], GRASP, heads_with(no_bins), needle="bins"),
        Case("grasp-heads-unknown-depth-fill", "checkpoints", [*GRASP, "--heads", "WS/bad.pt"], GRASP, heads_with(unknown_depth_fill), needle="depth_fill"),
        Case("grasp-heads-text-file", "checkpoints", [*GRASP, "--heads", "WS/bad.pt"], GRASP, write("bad.pt", "not a checkpoint"), needle="bad.pt"),
        Case("train-resume-other-architecture", "checkpoints", [*TRAIN, "--out", "WS/bad.pt"], TRAIN_OUT, heads_with(other_architecture), needle="bad.pt"),
    ]
    dataset_files = [
        Case("propose-meta-without-keys-camk-garbage", "dataset", PROPOSE + ["--force"], None, meta_without_keys, restore("ds"), "camK.npy"),
        Case("propose-factor-depth-zero", "dataset", PROPOSE + ["--force"], None, meta_factor(0.0), restore("ds"), "factor_depth"),
        Case("propose-factor-depth-nan", "dataset", PROPOSE + ["--force"], None, meta_factor(float("nan")), restore("ds"), "factor_depth"),
        Case("train-rects-nan-everywhere", "dataset", TRAIN, None, nan_rects, restore("ds"), "grasps", updates_index=True),
        Case("propose-object-id-list-not-integers", "dataset", PROPOSE, None,
             write("ds/scenes/scene_0000/object_id_list.txt", "1\nmug\n"), restore("ds"), "object_id_list.txt"),  # fmt: skip
        Case("score-split-file-with-frames", "dataset", [*SCORE, "--split-file", "WS/splits.json"], SCORE, split_with_frames, needle="frames"),
        Case("grasp-depth-npy-corrupt", "dataset", swap(GRASP, "--depth", "WS/d.npy"), GRASP, write("d.npy", b"\x93NUMPY garbage"), needle="d.npy"),
        *(Case(f"grasp-depth-{name}", "dataset", swap(GRASP, "--depth", f"WS/{rel}"), GRASP, depth_file(rel, value), needle=rel)
          for name, rel, value in (("npy-all-nan", "d.npy", float("nan")), ("npy-all-inf", "d.npy", float("inf")),
                                   ("npy-all-negative", "d.npy", -0.5), ("png-all-zero", "z.png", 0))),  # fmt: skip
        Case("grasp-intrinsics-json-garbage", "dataset", swap(GRASP, "--intrinsics", "WS/K.json"), GRASP, write("K.json", "[[1, 2], [3]]"), needle="K.json"),
        Case("grasp-intrinsics-zero-focal", "dataset", swap(GRASP, "--intrinsics", "WS/K.json"), GRASP,
             write("K.json", '{"fx": 0, "fy": 0, "cx": 48, "cy": 36}'), needle="K.json"),  # fmt: skip
        Case("grasp-rgb-not-an-image", "dataset", swap(GRASP, "--rgb", "WS/x.png"), GRASP, write("x.png", "text"), needle="x.png"),
        Case("grasp-rgb-png-corrupt", "dataset", swap(GRASP, "--rgb", "WS/c.png"), GRASP, corrupt_png(f"ds/{FRAME}/rgb/0000.png", "c.png"), needle="c.png"),
        Case("grasp-depth-png-corrupt", "dataset", swap(GRASP, "--depth", "WS/c.png"), GRASP, corrupt_png(f"ds/{FRAME}/depth/0000.png", "c.png"), needle="c.png"),
        Case("propose-rgb-png-corrupt", "dataset", PROPOSE + ["--force"], None, corrupt_png(f"ds/{FRAME}/rgb/0001.png"), restore("ds"), "0001.png"),
        Case("score-label-png-corrupt", "dataset", SCORE, None, corrupt_png(f"ds/{FRAME}/label/0001.png"), restore("ds"), "0001.png", updates_index=True),
        Case("propose-rgb-not-an-image", "dataset", PROPOSE + ["--force"], None, write(f"ds/{FRAME}/rgb/0001.png", "text"), restore("ds"), "0001.png"),
    ]
    support_sets = [
        Case("grasp-support-json-malformed", "supports", GRASP, None, write("supports/mug/support.json", "{not json"), restore("supports"), "support.json"),
        Case("grasp-support-json-no-pictures", "supports", GRASP, None, write("supports/mug/support.json", '{"name": "mug"}'), restore("supports"), "pictures"),
        Case("add-support-json-malformed", "supports", ADD, None, write("supports/mug/support.json", "{not json"), restore("supports"), "support.json"),
        Case("add-support-json-no-pictures", "supports", ADD, None, write("supports/mug/support.json", '{"name": "mug"}'), restore("supports"), "pictures"),
        Case("grasp-support-pictures-not-a-list", "supports", GRASP, None,
             write("supports/mug/support.json", '{"pictures": {"image": "000.png"}}'), restore("supports"), "pictures"),  # fmt: skip
        Case("grasp-support-mask-missing", "supports", swap(GRASP, "--support", f"WS/ds/{FRAME}/rgb/0000.png:WS/none.png"), GRASP, needle="none.png"),
        Case("grasp-support-picture-png-corrupt", "supports", GRASP, None, corrupt_png("supports/mug/000.png"), restore("supports"), "000.png"),
        Case("grasp-support-mask-png-corrupt", "supports", swap(GRASP, "--support", f"WS/ds/{FRAME}/rgb/0000.png:WS/c.png"), GRASP,
             corrupt_png("mask.png", "c.png"), needle="c.png"),  # fmt: skip
        Case("add-picture-png-corrupt", "supports", ADD, None, corrupt_png(f"ds/{FRAME}/rgb/0001.png"), restore("ds"), "0001.png"),
        Case("add-mask-png-corrupt", "supports", swap(ADD, "--mask", "WS/c.png"), ADD, corrupt_png("mask.png", "c.png"), needle="c.png"),
        Case("add-mask-empty-file", "supports", swap(ADD, "--mask", "WS/small.png"), ADD, write("small.png", b""), needle="small.png"),
    ]
    # issue 27: results that know what they were computed from
    stale = [
        Case("evaluate-split-classes-edited", "stale", EVALUATE, None, edit_split("train", "classes", [0, 1]),
             restore("ds"), "split file changed"),  # fmt: skip
        Case("train-split-scene-moved", "stale", TRAIN, None, edit_split("train", "scenes", [0]), restore("ds"),
             "split file changed"),  # fmt: skip
        Case("evaluate-episodes-copied-over-another-seed", "stale", [*EVALUATE, "--seed", 1], EVALUATE,
             copy_file(EPISODES, f"{RUN}/episodes-train-1shot-s1.h5"), delete(f"{RUN}/episodes-train-1shot-s1.h5"),
             "seed 0 (asked: 1)"),  # fmt: skip
        Case("score-meta-replaced-mtime-kept", "stale", SCORE, None,
             replace_keeping_mtime(f"ds/{FRAME}/meta/0001.mat", other_focal), restore("ds"), "computed from other data"),  # fmt: skip
        Case("score-depth-replaced-mtime-kept", "stale", SCORE, None,
             replace_keeping_mtime(f"ds/{FRAME}/depth/0001.png", other_pixels_same_size), restore("ds"),
             "computed from other data"),  # fmt: skip
        Case("train-resume-other-data", "stale", [*TRAIN_OUT[:-1], "WS/bad.pt", "--epochs", 2],
             [*TRAIN_OUT[:-1], "WS/bad.pt", "--epochs", 2, "--force"], heads_with(trained_on_other_data),
             needle="--force"),  # fmt: skip
    ]
    stale += [
        Case("evaluate-embeddings-truncated", "caches", EVALUATE, None, truncate(EMBEDDINGS), restore(EMBEDDINGS), "embeddings"),
        Case("verify-results-garbled", "caches", ["cache", "verify", f"WS/{RESULTS}"], None, garble_results,
             restore(RESULTS), "results"),  # fmt: skip
        Case("train-out-name-too-long", "places", [*TRAIN, "--out", f"WS/{LONG}.pt"], TRAIN_OUT, needle="shorter --out"),
        Case("evaluate-out-name-too-long", "places", [*EVALUATE, "--out", f"WS/{LONG}"], EVALUATE, needle="shorter --out"),
        Case("grasp-out-name-too-long", "places", swap(GRASP, "--out", f"WS/{LONG}.json"), GRASP, needle="shorter --out"),
        # units and geometry where they enter
        Case("grasp-depth-factor-contradicts-meta", "dataset", swap(GRASP, "--depth-factor", 10000), GRASP, needle="factor_depth"),
        Case("grasp-principal-point-outside", "dataset", swap(GRASP, "--intrinsics", "WS/K.json"), GRASP,
             write("K.json", '{"fx": 100, "fy": 100, "cx": 3000, "cy": -500}'), needle="principal point"),  # fmt: skip
        Case("grasp-intrinsics-transposed", "dataset", swap(GRASP, "--intrinsics", "WS/K.json"), GRASP,
             write("K.json", "[[100, 0, 0], [0, 100, 0], [48, 36, 1]]"), needle="transposed"),  # fmt: skip
        Case("grasp-intrinsics-last-row", "dataset", swap(GRASP, "--intrinsics", "WS/K.json"), GRASP,
             write("K.json", "[[100, 0, 48], [0, 100, 36], [0, 0, 0]]"), needle="K.json"),  # fmt: skip
        Case("grasp-depth-npy-in-millimetres", "dataset", swap(GRASP, "--depth", "WS/d.npy"), GRASP,
             depth_file("d.npy", 350.0), needle="median depth"),  # fmt: skip
    ]
    return cache_cases + unwritable + immutable + checkpoints + dataset_files + support_sets + number_cases() + stale


CASES = cases()
CHATTR_WORKS = chattr_works()
KINDS = sorted({c.kind for c in CASES})


def test_the_corpus_covers_every_kind_and_command():
    assert len(CASES) >= 60 and len({c.id for c in CASES}) == len(CASES)
    assert KINDS == ["caches", "checkpoints", "dataset", "numbers", "places", "stale", "supports"]
    commands = {c.bad[0] if c.bad[0] not in ("support", "cache") else " ".join(c.bad[:2]) for c in CASES}
    assert commands == {"synth", "propose", "score", "train-heads", "evaluate", "show", "grasp", "support add", "cache verify"}


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(workspace, tmp_path, capfd, case):
    if case.immutable and not CHATTR_WORKS:
        pytest.skip("chattr +i does not work here (needs root on a filesystem with attributes)")
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws, symlinks=True)
    PRISTINE[:] = [workspace]
    try:
        check_bad_input(ws, case, capfd)
    finally:
        if case.immutable:  # whatever failed, leave a folder pytest can remove
            subprocess.run(["chattr", "-R", "-i", str(ws)], capture_output=True)


def check_bad_input(ws: Path, case: Case, capfd) -> None:
    if case.damage is not None:
        case.damage(ws)
    skip = "cache/index" if case.updates_index else None
    before = tree(ws, skip)
    result, lines = invoke_as_a_user_sees_it(ws, case.bad, capfd)
    assert result.exit_code == 2, (result.exit_code, result.output, repr(result.exception))
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    assert "Traceback" not in result.output
    assert case.needle in lines[0], lines[0]
    assert tree(ws, skip) == before  # nothing created, changed or removed
    if case.repair is not None:
        case.repair(ws)
    good = invoke(ws, case.good or case.bad)
    assert good.exit_code == 0, (good.output, repr(good.exception))


def test_propose_resumes_over_a_truncated_chunk_in_one_line(workspace, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws, symlinks=True)
    final = ws / CANDIDATES
    partial = final.with_name(final.name + ".partial")
    partial.mkdir()
    with h5py.File(final, "r") as f:
        attrs = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in f.attrs.items() if k != "complete"}
    (partial / "attrs.json").write_text(json.dumps({k: bool(v) if isinstance(v, np.bool_) else v for k, v in attrs.items()}))
    shutil.copy(final, partial / "chunk-000001.h5")
    (partial / "chunk-000002.h5").write_bytes(final.read_bytes()[:500])  # cut short
    final.unlink()
    result = invoke(ws, PROPOSE)
    assert result.exit_code == 0, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("warning: ") and "chunk-000002.h5" in lines[0], lines
    assert "discarded, its frames are redone" in lines[0]
    assert not partial.exists()
    with h5py.File(final, "r") as a, h5py.File(workspace / CANDIDATES, "r") as b:
        assert list(a["frames/key"][:]) == list(b["frames/key"][:])
        np.testing.assert_array_equal(a["masks/area"][:], b["masks/area"][:])


# ---- heads of other data: one warning line, not an error (docs/grasp.md) --------------------
def heads_warnings(result) -> list[str]:
    return [line for line in result.stderr.splitlines() if "heads trained on" in line]


def test_heads_record_what_they_were_trained_on(workspace):
    recorded = torch.load(workspace / HEADS, weights_only=True)["trained_on"]
    assert recorded["root"] == str((workspace / "ds").resolve())
    assert recorded["frames"] and recorded["frames"] == sorted(recorded["frames"]) and len(recorded["sources"]) == 32


def test_evaluate_warns_in_one_line_with_heads_of_other_data(workspace, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws, symlinks=True)
    other = ["--root", "WS/ds2", "--cache", "WS/cache2"]
    for args in (
        ["synth", "WS/ds2", "--scenes", 4, "--frames", 2, "--classes", 8, "--size", "96x72", "--seed", 4],
        ["propose", GN, *other],
        ["score", GN, *other, "--split", "train", "-n", 6],
    ):
        assert invoke(ws, args).exit_code == 0, args
    result = invoke(ws, ["evaluate", GN, *other, "--split", "train", "--heads", f"WS/{HEADS}"])
    assert result.exit_code == 0, result.output
    (line,) = heads_warnings(result)
    assert line.startswith("warning: ") and str((ws / "ds").resolve()) in line and str((ws / "ds2").resolve()) in line
    assert "sgcli train-heads graspnet --root" in line


def test_evaluate_says_nothing_for_a_moved_copy_or_an_old_checkpoint(workspace, tmp_path):
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws, symlinks=True)
    shutil.move(ws / "ds", ws / "moved")  # the same bytes at another root
    moved = ["evaluate", GN, "--root", "WS/moved", "--cache", "WS/cache", "--split", "train"]
    result = invoke(ws, [*moved, "--heads", f"WS/{HEADS}"])
    assert result.exit_code == 0, result.output
    assert heads_warnings(result) == []
    ws_again = tmp_path / "ws2"
    shutil.copytree(workspace, ws_again, symlinks=True)
    heads_with(lambda data: data.pop("trained_on"), "old.pt")(ws_again)  # written before trained_on
    result = invoke(ws_again, ["evaluate", GN, *C, "--split", "train", "--heads", "WS/old.pt"])
    assert result.exit_code == 0, result.output
    assert heads_warnings(result) == []


def test_a_resumed_checkpoint_keeps_its_record_and_appends_its_runs(workspace, tmp_path):
    # issue 27: trained_on names the data the heads were created on and is never rewritten; every
    # run that trains them more is appended to ``history``; --force starts a new record
    ws = tmp_path / "ws"
    shutil.copytree(workspace, ws, symlinks=True)
    first = torch.load(ws / HEADS, weights_only=True)
    assert first["trained_on"]["episodes"]["file"] == Path(EPISODES).name
    assert first["trained_on"]["episodes"]["split_definition"]  # the split as it was scored
    assert [h["epochs"] for h in first["history"]] == [1]
    assert invoke(ws, swap(TRAIN, "--epochs", 2)).exit_code == 0
    resumed = torch.load(ws / HEADS, weights_only=True)
    assert resumed["trained_on"] == {**first["trained_on"], "root": resumed["trained_on"]["root"]}
    assert [h["epochs"] for h in resumed["history"]] == [1, 2]
    assert resumed["epochs"]["quality"] == 2
    assert invoke(ws, [*swap(TRAIN, "--epochs", 1), "--force"]).exit_code == 0
    fresh = torch.load(ws / HEADS, weights_only=True)
    assert [h["epochs"] for h in fresh["history"]] == [1] and fresh["epochs"]["quality"] == 1


def test_resume_difference_names_what_changed():
    from sgcli.grasp.checkpoint import resume_difference

    record = {"dataset": "graspnet", "root": "/a", "sources": "s", "data": "d",
              "episodes": {"file": "e.h5", "split": "train", "shots": 1, "seed": 0, "sources": "c", "split_definition": "x"}}  # fmt: skip
    assert resume_difference(record, {**record, "root": "/moved"}) is None  # a moved copy: the same data
    other = {**record, "data": "D", "episodes": {**record["episodes"], "shots": 5, "sources": "C"}}
    why = resume_difference(record, other)
    assert "shots 1 -> 5" in why and "candidates changed" in why and "training frames" in why
    assert resume_difference(record, {**record, "dataset": "ocid"}) == "dataset 'graspnet' -> 'ocid'"
