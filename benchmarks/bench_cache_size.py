"""Bytes per stored candidate in candidates.h5 against the raw boolean mask.

Runs ``propose`` (classic) on synthetic frames at GraspNet's 1280x720 and
reports, per candidate: the whole file, the RLE mask alone, the gzip'd
heatmap alone, against a raw boolean mask (H*W bytes, as numpy stores it)
and a bit-packed one (H*W/8).

    .venv/bin/python benchmarks/bench_cache_size.py [--frames 4] [--size 1280x720]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import h5py

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.synth import SynthConfig, generate_synthetic, parse_size
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.classic import ClassicSegmentator
from sgcli.stages.propose import ProposeRequest, run_propose


def stored_bytes(f: h5py.File, name: str) -> int:
    return f[name].id.get_storage_size()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", type=int, default=2)
    parser.add_argument("--frames", type=int, default=2)
    parser.add_argument("--size", default="1280x720")
    args = parser.parse_args()
    width, height = parse_size(args.size)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        generate_synthetic(root, SynthConfig(scenes=args.scenes, frames=args.frames, width=width, height=height))
        dataset = GraspNetDataset(root)
        summary = run_propose(
            ProposeRequest(dataset, ClassicSegmentator(), FilterConfig(enabled=False), Path(tmp) / "c")
        )
        with h5py.File(summary.path) as f:
            n = len(f["masks/area"])
            rle = sum(len(c) for c in f["masks/rle"][:])
            heat = stored_bytes(f, "heatmaps")
    raw = width * height
    total = summary.bytes
    print(f"{n} candidates of {summary.frames} frames at {width}x{height} (classic, filter off)")
    print(f"  whole file: {total / n:,.0f} B/candidate = {raw / (total / n):,.0f}x smaller than a raw bool mask "
          f"({raw:,} B), {raw / 8 / (total / n):,.0f}x smaller than a bit-packed one ({raw // 8:,} B)")
    print(f"  RLE counts: {rle / n:,.0f} B/candidate ({raw / (rle / n):,.0f}x smaller than raw)")
    print(f"  heatmap (uint8 long side 256, gzip): {heat / n:,.0f} B/candidate")


if __name__ == "__main__":
    main()
