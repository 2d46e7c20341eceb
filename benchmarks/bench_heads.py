"""Training throughput of the grasp heads (samples per second on this machine) for both presets.

Times forward + backward + Adam step of each head on random inputs of the
preset's grid for a GraspNet frame (1280x720 -> long side 160 or 640), after
a warm-up step; the data pipeline is not included.

    .venv/bin/python benchmarks/bench_heads.py [--steps 3]
"""

from __future__ import annotations

import argparse
import time

import torch

from sgcli.grasp.bins import Bins
from sgcli.grasp.heads import HEADS, PRESETS, build_head
from sgcli.grasp.targets import WorkGrid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3)
    args = parser.parse_args()
    bins = Bins()
    classes = {"quality": 2, "angle": bins.n_angle, "width": bins.n_width_classes}
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU")
    for name, preset in PRESETS.items():
        grid = WorkGrid.for_frame(720, 1280, preset.long_side)
        shape = (preset.batch_size, 2, grid.padded_height, grid.padded_width)
        total = 0.0
        for head in HEADS:
            torch.manual_seed(0)
            net = build_head(head, preset, classes[head])
            optim = torch.optim.Adam(net.parameters(), lr=preset.lr)
            x = torch.randn(shape)
            y = torch.randint(0, classes[head], (shape[0], shape[2], shape[3]))
            for step in range(args.steps + 1):
                if step == 1:
                    start = time.perf_counter()
                optim.zero_grad()
                torch.nn.functional.cross_entropy(net(x), y).backward()
                optim.step()
            seconds = (time.perf_counter() - start) / args.steps
            total += seconds
            params = sum(p.numel() for p in net.parameters())
            print(f"  {name:5s} {head:8s} {params:>10,} params, grid {shape[2]}x{shape[3]}: "
                  f"{shape[0] / seconds:7.1f} samples/s")
        print(f"  {name:5s} all three heads: {preset.batch_size / total:.1f} samples/s per head set")


if __name__ == "__main__":
    main()
