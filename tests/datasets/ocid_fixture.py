"""Build a small OCID-grasp tree around the real OCID frame in shared/realdata/ocid.

The real frame (640x480 RGB and its 13-instance mask, from gtziafas/OWG) has no
depth, no class labels and no grasps; everything else here is made up:

- ``ARID20/table/top/seq08``: the real frame and a left-right flipped copy;
- ``YCB10/table/top/cuboid/seq02``: a copy shifted right by 16 pixels;
- ``labels.txt`` per sequence mapping the 13 instances to OCID classes (GSMR
  test classes, train classes, one ignored class; two instances share class 8);
- ``seg_mask_labeled_combi`` consistent with labels.txt;
- uint16 depth: a plane at 1000 mm, objects nearer, an invalid (0) corner;
- per-class grasps centred on the most interior pixel of each instance, with a
  NaN rectangle in the middle of a file, an empty file, a missing file, one
  rectangle centred on another class's instance and one centred off the image.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from sgcli.datasets.imageio import read_label, read_rgb, write_png
from sgcli.structures.rectangles import format_ocid_text, to_corners

SEQ_A = "ARID20/table/top/seq08"
SEQ_B = "YCB10/table/top/cuboid/seq02"
NAME_A1 = "result_2018-08-21-11-40-54.png"  # the real frame
NAME_A2 = "result_2018-08-21-11-41-20.png"  # flipped left-right
NAME_B1 = "result_2018-08-21-14-44-31.png"  # shifted right by 16 px

#: class of instance k is LABELS[seq][k-1]
LABELS = {
    # 8, 2, 20, 3 are GSMR test classes; 5 is ignored by GSMR; the rest train classes.
    SEQ_A: [8, 2, 20, 18, 29, 4, 3, 5, 30, 9, 8, 25, 1],
    SEQ_B: [21, 19, 26, 10, 13, 27, 23, 24, 22, 6, 14, 31, 15],
}
#: class whose grasp file exists but is empty (SEQ_A: instance 8)
EMPTY_CLASS = 5
#: class with no grasp file at all (SEQ_A: instance 13)
MISSING_CLASS = 1
#: class whose file has a NaN rectangle between two valid ones (SEQ_A: instances 1 and 11)
NAN_CLASS = 8
#: class whose file also has a rectangle centred on an instance of another class
#: and one centred outside the image (both dropped)
STRAY_CLASS = 2

TRAINING = [(SEQ_A, NAME_A1), (SEQ_B, NAME_B1)]
VALIDATION = [(SEQ_A, NAME_A2)]

DEPTH_PLANE_MM = 1000
INVALID_CORNER = 12  # depth is 0 in the top-left INVALID_CORNER x INVALID_CORNER block


def real_ocid_dir() -> Path:
    """shared/realdata/ocid: under $SGCLI_SHARED if set, else beside the repository."""
    shared = os.environ.get("SGCLI_SHARED")
    base = Path(shared) if shared else Path(__file__).resolve().parents[2].parent / "shared"
    return base / "realdata" / "ocid"


def _real_files() -> tuple[Path, Path]:
    folder = real_ocid_dir()
    rgb = sorted(folder.glob("example_rgb_*.png"))
    mask = sorted(folder.glob("example_mask_*.png"))
    if not rgb or not mask:
        raise FileNotFoundError(f"{folder}: no example_rgb_*.png / example_mask_*.png")
    return rgb[0], mask[0]


def real_frame_available() -> bool:
    try:
        _real_files()
    except FileNotFoundError:
        return False
    return True


def _interior_pixel(mask: np.ndarray) -> tuple[int, int]:
    """(x, y) of the pixel of a bool mask farthest from its border."""
    dist = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, 5)
    y, x = np.unravel_index(int(np.argmax(dist)), dist.shape)
    return int(x), int(y)


def _rects_at(x: float, y: float, n: int, start: int) -> np.ndarray:
    """n rectangles (n, 5) centred near (x, y), sub-pixel offsets that round to (x, y)."""
    k = np.arange(n) + start
    return np.stack(
        [
            x + 0.3 * np.cos(k),
            y - 0.3 * np.sin(k),
            np.deg2rad((37 * k) % 180 - 90),
            18.0 + k % 5,
            9.0 + k % 3,
        ],
        axis=1,
    )


def _write_frame(
    root: Path,
    seq: str,
    name: str,
    rgb: np.ndarray,
    instances: np.ndarray,
    labels: list[int],
) -> dict:
    """Write one frame's images and grasp files; return what its reader must give back."""
    seq_dir = root / seq
    lut = np.zeros(len(labels) + 1, dtype=np.uint8)
    lut[1:] = labels
    write_png(seq_dir / "rgb" / name, rgb)
    write_png(seq_dir / "seg_mask_instances_combi" / name, instances.astype(np.uint8))
    write_png(seq_dir / "seg_mask_labeled_combi" / name, lut[instances])

    depth = np.full(instances.shape, DEPTH_PLANE_MM, dtype=np.uint16)
    depth[instances > 0] = (950 - 10 * instances[instances > 0]).astype(np.uint16)
    depth[:INVALID_CORNER, :INVALID_CORNER] = 0
    write_png(seq_dir / "depth" / name, depth)

    ids, areas = np.unique(instances, return_counts=True)
    present = [int(i) for i in ids if i > 0]
    centres = {i: _interior_pixel(instances == i) for i in present}
    n_grasps = {i: 0 for i in present}
    stem = Path(name).stem
    for class_id in sorted({labels[i - 1] for i in present}):
        if class_id == MISSING_CLASS:
            continue
        path = seq_dir / "Annotations_per_class" / stem / str(class_id) / f"{stem}.txt"
        path.parent.mkdir(parents=True, exist_ok=True)
        if class_id == EMPTY_CLASS:
            path.write_text("")
            continue
        chunks = []
        for instance_id in [i for i in present if labels[i - 1] == class_id]:
            n = instance_id % 3 + 2
            x, y = centres[instance_id]
            chunks.append(format_ocid_text(to_corners(_rects_at(x, y, n, instance_id))))
            n_grasps[instance_id] += n
            if class_id == NAN_CLASS and len(chunks) == 1:
                nan = to_corners(_rects_at(x, y, 1, 0))
                nan[0, 2, 0] = np.nan
                chunks.append(format_ocid_text(nan))
        if class_id == STRAY_CLASS:
            other = next(i for i in present if labels[i - 1] != class_id)
            chunks.append(format_ocid_text(to_corners(_rects_at(*centres[other], 1, 0))))
            chunks.append(format_ocid_text(to_corners(_rects_at(-30.0, 100.0, 1, 0))))
        path.write_text("".join(chunks))
    return {
        "seq": seq,
        "name": name,
        "classes": {i: labels[i - 1] for i in present},
        "areas": {int(i): int(a) for i, a in zip(ids, areas) if i > 0},
        "n_grasps": n_grasps,
        "centres": centres,
        "shape": instances.shape,
    }


def build_ocid_fixture(root: Path) -> dict:
    """Write the OCID-grasp tree under ``root``.

    Returns:
        ``{"root": root, "frames": {key: info}, "training": [keys], "validation":
        [keys], "sequences": [seq paths]}``, where ``info`` holds ``seq``,
        ``name``, ``classes`` (instance -> class), ``areas`` (instance -> pixels),
        ``n_grasps`` (instance -> grasps the reader must assign), ``centres``
        (instance -> (x, y) its grasps are centred on) and ``shape`` (H, W).
    """
    root = Path(root)
    rgb_path, mask_path = _real_files()
    rgb = read_rgb(rgb_path)
    instances = read_label(mask_path)

    shifted_rgb = np.zeros_like(rgb)
    shifted_rgb[:, 16:] = rgb[:, :-16]
    shifted = np.zeros_like(instances)
    shifted[:, 16:] = instances[:, :-16]
    images = {
        (SEQ_A, NAME_A1): (rgb, instances),
        (SEQ_A, NAME_A2): (
            np.ascontiguousarray(rgb[:, ::-1]),
            np.ascontiguousarray(instances[:, ::-1]),
        ),
        (SEQ_B, NAME_B1): (shifted_rgb, shifted),
    }
    frames = {}
    for (seq, name), (image, mask) in images.items():
        frames[f"{seq}/{name}"] = _write_frame(root, seq, name, image, mask, LABELS[seq])

    # labels.txt: whitespace and a trailing comma, as the reader must tolerate.
    (root / SEQ_A / "labels.txt").write_text(", ".join(map(str, LABELS[SEQ_A])) + ",\n")
    (root / SEQ_B / "labels.txt").write_text(",".join(map(str, LABELS[SEQ_B])) + "\n")

    split_dir = root / "data_split"
    split_dir.mkdir(parents=True, exist_ok=True)
    (split_dir / "training_0.txt").write_text(
        "".join(f"{seq},{name}\n" for seq, name in TRAINING) + "\n"
    )
    # A blank line, surrounding spaces and a duplicate line: listed once.
    seq, name = VALIDATION[0]
    (split_dir / "validation_0.txt").write_text(f"\n  {seq},{name}  \n{seq},{name}\n")
    return {
        "root": root,
        "frames": frames,
        "training": [f"{s}/{n}" for s, n in TRAINING],
        "validation": [f"{s}/{n}" for s, n in VALIDATION],
        "sequences": [SEQ_A, SEQ_B],
    }
