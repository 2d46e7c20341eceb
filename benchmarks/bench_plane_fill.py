"""The candidate filter's "outside the plane": convex-hull fill against hole fill (issue 12 item 8).

The paper keeps a proposal when half its pixels lie in the table plane with
its holes filled, and does not say how the holes are filled. ``convex-hull``
fills the plane mask's convex hull, ``holes`` only its enclosed holes (an
object at the table's edge cuts a notch, not a hole, so ``holes`` drops it).

For each fill mode and each frame source this prints the proposals kept, the
recall of the ground-truth instances (an instance is found when a kept
candidate has mask IoU >= 0.5 with it, also at >= 0.75) and the share of
frames whose kept set differs between the modes. Proposals are the classic
segmentator's (the weight-free default; no SAM weights here):

- synthetic RGB-D frames (their instance masks as ground truth; tables whose
  edge is in view, so objects near it notch the plane);
- the real OCID frame of ``../shared/realdata`` (its instance mask);
- the real GraspNet Kinect frame: no label image ships with it, so its
  ground truth is each object's pose centre (``meta.mat``) projected through
  the intrinsics: an object is found when a kept candidate holds that pixel.

Usage::

    python benchmarks/bench_plane_fill.py [--synth-scenes 24] [--shared ../shared]
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np
import scipy.io

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.imageio import read_depth_mm, read_label, read_rgb
from sgcli.datasets.synth import SynthConfig, generate_synthetic
from sgcli.metrics.segmentation import mask_iou
from sgcli.segment.candidate_filter import PLANE_FILLS, FilterConfig, filter_candidates
from sgcli.segment.classic import ClassicSegmentator
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame

REPO = Path(__file__).resolve().parents[1]


def kept_masks(proposals, fill: str) -> tuple[np.ndarray, list[np.ndarray]]:
    keep = filter_candidates(proposals, FilterConfig(plane_fill=fill)).keep
    masks = list(rle_utils.decode([proposals.rles[i] for i in keep])) if len(keep) else []
    return keep, masks


def instance_recall(masks: list[np.ndarray], frame: Frame) -> tuple[int, int, int]:
    """(found at IoU >= 0.5, found at >= 0.75, instances) against the frame's instance masks."""
    ids = [i for i in sorted(frame.instance_classes) if frame.instance_mask(i).any()]
    at50 = at75 = 0
    for i in ids:
        gt = frame.instance_mask(i)
        best = max((mask_iou(m, gt) for m in masks), default=0.0)
        at50 += best >= 0.5
        at75 += best >= 0.75
    return at50, at75, len(ids)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--synth-scenes", type=int, default=24)
    parser.add_argument(
        "--shared",
        type=Path,
        default=Path(os.environ.get("SGCLI_SHARED", REPO.parent / "shared")),
        help="folder holding realdata/ (default ../shared or $SGCLI_SHARED)",
    )
    args = parser.parse_args()
    segmentator = ClassicSegmentator()
    real = args.shared / "realdata"

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "graspnet"
        generate_synthetic(root, SynthConfig(scenes=args.synth_scenes, frames=1, width=320, height=240, seed=0))
        dataset = GraspNetDataset(root)
        synth = [dataset.load(f"{scene.name}/kinect/0000") for scene in sorted((root / "scenes").iterdir())]
    label = read_label(real / "ocid" / "example_mask_2018-08-21-11-40-54.png")
    ocid = Frame(
        "ocid",
        read_rgb(real / "ocid" / "example_rgb_2018-08-21-11-40-54.png"),
        None,
        label,
        {int(i): 1 for i in np.unique(label) if i > 0},
        None,
    )

    print(f"{'frames':<34} {'fill':<12} {'kept':>6} {'recall@.5':>10} {'recall@.75':>11} {'differs':>8}")
    for name, frames in ((f"synthetic RGB-D ({len(synth)} frames)", synth), ("OCID real RGB (1 frame)", [ocid])):
        proposals = [segmentator.propose(f) for f in frames]
        keeps = {}
        for fill in PLANE_FILLS:
            kept = at50 = at75 = total = 0
            keeps[fill] = []
            for frame, props in zip(frames, proposals):
                keep, masks = kept_masks(props, fill)
                keeps[fill].append(set(keep.tolist()))
                a, b, n = instance_recall(masks, frame)
                kept, at50, at75, total = kept + len(keep), at50 + a, at75 + b, total + n
            differs = np.mean([a != b for a, b in zip(*keeps.values())]) if len(keeps) == 2 else float("nan")
            print(
                f"{name:<34} {fill:<12} {kept:6d} {at50:>5d}/{total:<4d} {at75:>6d}/{total:<4d} "
                f"{'' if fill == PLANE_FILLS[0] else f'{100 * differs:6.0f} %':>8}"
            )

    folder = real / "graspnet-kinect"
    meta = scipy.io.loadmat(folder / "meta.mat")
    K = meta["intrinsic_matrix"].astype(np.float64)
    depth = read_depth_mm(folder / "depth.png")
    kinect = Frame("graspnet-kinect", read_rgb(folder / "color.png"), depth, np.zeros(depth.shape, np.int32), {}, K)
    poses = meta["poses"]  # (3, 4, n): object-to-camera transforms
    centres = []
    for j in range(poses.shape[2]):
        t = poses[:3, 3, j]
        centres.append((int(round(K[0, 0] * t[0] / t[2] + K[0, 2])), int(round(K[1, 1] * t[1] / t[2] + K[1, 2]))))
    props = segmentator.propose(kinect)
    for fill in PLANE_FILLS:
        keep, masks = kept_masks(props, fill)
        found = sum(any(m[v, u] for m in masks) for u, v in centres)
        print(f"{'GraspNet real RGB-D (pose centres)':<34} {fill:<12} {len(keep):6d} {found:>5d}/{len(centres):<4d}")


if __name__ == "__main__":
    main()
