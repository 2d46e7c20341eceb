"""SAM's mask decoder alone: official vs ``decode_prompts``, per op, per batch size and thread count.

A randomly initialised decoder of Meta's released size (vit_b/l/h share it) on
64x64 image tokens (a 1024-pixel input), random image embedding and random
point prompts; no weights are read. Three modes:

- default: the official ``MaskDecoder.forward``, ``decode_prompts`` on all B
  prompts at once and ``decode_prompts`` with the CPU groups
  (``CPU_CHUNK_BYTES``), each on the same B prompts, with user / system CPU
  seconds, minor page faults and logit identity with the official decoder;
- ``--profile``: torch.profiler's per-op table of one ``decode_prompts`` call;
- ``--sweep 16,32,64,128,256 --threads 1,2``: ``decode_prompts`` (CPU groups)
  over ``--prompts`` prompts, decoded ``points_per_batch`` at a time.

The masks of every prompt are computed (no IoU threshold): the mask branch's
share is then the largest it can be.

    .venv/bin/python benchmarks/bench_sam_decoder.py --batch 64 [--chunks 4,8,32]
    .venv/bin/python benchmarks/bench_sam_decoder.py --profile --batch 64
    .venv/bin/python benchmarks/bench_sam_decoder.py --sweep 16,32,64,128,256 --threads 1,2 --prompts 256
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sgcli.segment.sam_decoder import CPU_CHUNK_BYTES, decode_prompts  # noqa: E402
from tests.segment.test_sam_decoder import image_embedding, prompts, released_size_decoder  # noqa: E402


class Usage:
    """User and system CPU seconds, minor faults and wall seconds of a block."""

    def __enter__(self):
        self.start, self.wall = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
        return self

    def __exit__(self, *exc):
        end = resource.getrusage(resource.RUSAGE_SELF)
        self.user = end.ru_utime - self.start.ru_utime
        self.system = end.ru_stime - self.start.ru_stime
        self.faults = end.ru_minflt - self.start.ru_minflt
        self.wall = time.perf_counter() - self.wall

    def __str__(self) -> str:
        return (f"CPU {self.user + self.system:6.2f} s (user {self.user:5.2f}, system {self.system:5.2f}), "
                f"{self.faults:8d} minor faults, wall {self.wall:6.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=64, help="prompts per call (default mode, --profile)")
    parser.add_argument("--tokens", type=int, default=64, help="image tokens per side (64: SAM's 1024 px)")
    parser.add_argument("--profile", action="store_true")
    parser.add_argument("--sweep", type=lambda s: [int(b) for b in s.split(",")], default=None)
    parser.add_argument("--threads", type=lambda s: [int(t) for t in s.split(",")], default=[1])
    parser.add_argument("--prompts", type=int, default=256, help="prompts decoded per --sweep point")
    parser.add_argument("--chunks", type=lambda s: [float(v) for v in s.split(",")], default=[],
                        help="default mode: also decode_prompts with these chunk_bytes, in MiB")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(args.threads[0])
    prompt_encoder, decoder = released_size_decoder(tokens=args.tokens, seed=args.seed)
    embedding = image_embedding(prompt_encoder, args.seed)
    image_pe = prompt_encoder.get_dense_pe()
    count = max(args.prompts, max(args.sweep)) if args.sweep else args.batch
    with torch.inference_mode():
        sparse, dense = prompts(prompt_encoder, count, args.seed)
        # warm up: the allocator's heap and mmap threshold, the kernels' first calls
        decode_prompts(decoder, embedding, image_pe, sparse[:8], dense[:1], chunk_bytes=CPU_CHUNK_BYTES)
        print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), {args.tokens}x{args.tokens} tokens")
        if args.profile:
            profile(decoder, embedding, image_pe, sparse, dense)
        elif args.sweep:
            sweep(args, decoder, embedding, image_pe, sparse, dense)
        else:
            compare(decoder, embedding, image_pe, sparse, dense, args.chunks)


def compare(decoder, embedding, image_pe, sparse, dense, chunks_mib) -> None:
    batch = len(sparse)
    with Usage() as usage:
        low_res, iou_preds = decoder(embedding, image_pe, sparse, dense.expand(batch, -1, -1, -1), True)
    print(f"official MaskDecoder, {batch} prompts:         {usage}")
    runs = [("all at once", None), ("CPU groups", CPU_CHUNK_BYTES)]
    runs += [(f"{mib:g} MiB", int(mib * 2**20)) for mib in chunks_mib]
    for name, chunk_bytes in runs:
        with Usage() as usage:
            out = decode_prompts(decoder, embedding, image_pe, sparse, dense[:1], chunk_bytes=chunk_bytes)
        same = torch.equal(out.low_res, low_res) and torch.equal(out.iou_preds, iou_preds)
        print(f"decode_prompts, {name:11s}, {batch} prompts: {usage}; logits and IoUs equal: {same}")


def profile(decoder, embedding, image_pe, sparse, dense) -> None:
    from torch.profiler import ProfilerActivity
    from torch.profiler import profile as torch_profile

    with torch_profile(activities=[ProfilerActivity.CPU], record_shapes=True) as prof:
        decode_prompts(decoder, embedding, image_pe, sparse, dense[:1], chunk_bytes=CPU_CHUNK_BYTES)
    print(prof.key_averages(group_by_input_shape=True).table(
        sort_by="self_cpu_time_total", row_limit=40, max_name_column_width=28, max_shapes_column_width=60))


def sweep(args, decoder, embedding, image_pe, sparse, dense) -> None:
    total = args.prompts
    for threads in args.threads:
        torch.set_num_threads(threads)
        for batch in args.sweep:
            with Usage() as usage:
                for start in range(0, total, batch):
                    part = sparse[start : min(start + batch, total)]
                    decode_prompts(decoder, embedding, image_pe, part, dense[:1], chunk_bytes=CPU_CHUNK_BYTES)
            per = 100 / total
            print(f"points_per_batch {batch:4d}, {threads} thread(s): per 100 prompts CPU "
                  f"{(usage.user + usage.system) * per:6.2f} s (system {usage.system * per:5.2f}), "
                  f"wall {usage.wall * per:6.2f} s", flush=True)


if __name__ == "__main__":
    main()
