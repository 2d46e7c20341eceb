"""Seconds per frame of the classic segmentator, on one CPU core (OpenCV set to one thread).

Frames: the real GraspNet Kinect frame of ``../shared/realdata`` (1280x720,
RGB-D), synthetic 640x480 RGB-D frames (generated into a temporary folder) and
the real OCID frame (640x480, no depth: the colour-only path). Each figure is
the median of ``--repeats`` runs of ``propose`` (wall clock and process CPU
time), the filter excluded.

Usage::

    python benchmarks/bench_classic.py [--repeats 5] [--shared ../shared]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.imageio import read_depth_mm, read_label, read_rgb
from sgcli.datasets.synth import SynthConfig, generate_synthetic
from sgcli.segment.candidate_filter import filter_candidates
from sgcli.segment.classic import ClassicSegmentator
from sgcli.structures.frame import Frame

REPO = Path(__file__).resolve().parents[1]


def time_frames(
    segmentator: ClassicSegmentator, frames: list[Frame], repeats: int
) -> tuple[float, float, int, int]:
    """Median wall and CPU seconds per frame over ``repeats`` passes, and proposal counts."""
    wall, cpu = [], []
    n_props = n_kept = 0
    for _ in range(repeats):
        for frame in frames:
            t_wall, t_cpu = time.perf_counter(), time.process_time()
            proposals = segmentator.propose(frame)
            wall.append(time.perf_counter() - t_wall)
            cpu.append(time.process_time() - t_cpu)
            n_props += len(proposals)
            n_kept += len(filter_candidates(proposals).keep)
    runs = repeats * len(frames)
    return statistics.median(wall), statistics.median(cpu), n_props // runs, n_kept // runs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--shared",
        type=Path,
        default=Path(os.environ.get("SGCLI_SHARED", REPO.parent / "shared")),
        help="folder holding realdata/ (default ../shared or $SGCLI_SHARED)",
    )
    parser.add_argument("--synth-frames", type=int, default=4, help="synthetic frames timed")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    segmentator = ClassicSegmentator()
    real = args.shared / "realdata"

    folder = real / "graspnet-kinect"
    depth = read_depth_mm(folder / "depth.png")
    graspnet = Frame(
        "graspnet-kinect",
        read_rgb(folder / "color.png"),
        depth,
        np.zeros(depth.shape, np.int32),
        {},
        scipy.io.loadmat(folder / "meta.mat")["intrinsic_matrix"].astype(np.float64),
    )
    ocid_rgb = read_rgb(real / "ocid" / "example_rgb_2018-08-21-11-40-54.png")
    ocid = Frame(
        "ocid",
        ocid_rgb,
        None,
        read_label(real / "ocid" / "example_mask_2018-08-21-11-40-54.png"),
        {},
        None,
    )
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "graspnet"
        generate_synthetic(
            root, SynthConfig(scenes=args.synth_frames, frames=1, width=640, height=480, seed=0)
        )
        dataset = GraspNetDataset(root)
        synth = [
            dataset.load(f"{scene.name}/kinect/0000")
            for scene in sorted((root / "scenes").iterdir())
        ]

    segmentator.propose(synth[0])  # warm-up: imports, allocator
    rows = [
        ("GraspNet real 1280x720 RGB-D", [graspnet]),
        (f"synthetic 640x480 RGB-D ({len(synth)} frames)", synth),
        ("OCID real 640x480 RGB only", [ocid]),
    ]
    print(f"classic segmentator, one thread, median of {args.repeats} runs per frame")
    print(f"{'frames':<40} {'wall s':>8} {'cpu s':>8} {'props':>6} {'kept':>6}")
    for name, frames in rows:
        wall, cpu, n_props, n_kept = time_frames(segmentator, frames, args.repeats)
        print(f"{name:<40} {wall:8.3f} {cpu:8.3f} {n_props:6d} {n_kept:6d}")


if __name__ == "__main__":
    main()
