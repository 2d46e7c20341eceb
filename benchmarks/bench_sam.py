"""The ``sam`` backend against segment-anything's ``SamAutomaticMaskGenerator``: time and agreement.

Both run on the same full-size vit_b (``sam_model_registry["vit_b"]``,
randomly initialised from a seed: no weights are downloaded), on the same
frame (the real GraspNet frame in ``../shared/realdata``, resized to
``--size`` on its long side; a synthetic tabletop if it is missing), with
the same settings. Random weights give image-wide noise that NMS collapses
to a few masks, which would flatter the backend (it encodes only NMS's
survivors), so the decoder is shaped as in the tests
(``tests/segment/test_sam.py::shape_sam``): each point gives nested blobs
around it, and the filters and NMS keep a realistic share.

Both implementations call ``SamPredictor.set_image`` once per frame and
``model.mask_decoder`` once per point batch with the same inputs, so those
cost both the same: the encoder is timed once, the decoder in one recording
run of the official generator, and then both are timed with the ViT trunk's
output cached for this image (the neck and preprocessing still run) and the
decoder's outputs replayed call by call: what remains is exactly the work
that differs (upsampling, filters, NMS, RLE, outputs). That part is timed at
the run's thread count and single-threaded (steadier on a busy host);
post-encoder and end-to-end add the shared encoder and decoder times
(``--end-to-end`` measures end-to-end directly instead). Peak memory is the
rise of the process's peak RSS during each replayed run
(``/proc/self/clear_refs``), where Linux allows it. On a CPU the vit_b mask
decoder (a two-way transformer over 64x64 image tokens for every prompt)
dominates post-encoder time; on a GPU it does not.

    .venv/bin/python benchmarks/bench_sam.py --points-per-side 16 --size 640 --repeats 1
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(__file__).resolve().parents[2] / "shared"
FRAME = SHARED / "realdata" / "graspnet-kinect" / "color.png"
sys.path.insert(0, str(REPO))

from segment_anything import (  # noqa: E402
    SamAutomaticMaskGenerator,
    SamPredictor,
    sam_model_registry,
)

from sgcli.segment.sam import SamConfig, SamSegmentator  # noqa: E402
from sgcli.structures import rle as rle_utils  # noqa: E402
from sgcli.structures.frame import Frame  # noqa: E402
from tests.segment.test_sam import shape_sam  # noqa: E402


class TrunkCache(torch.nn.Module):
    """SAM's image encoder with its ViT trunk's output remembered for the last input.

    The neck (the last two convolutions, which ``shape_sam`` changes) runs on
    every call, so the cached output is always that of the current weights.
    """

    def __init__(self, encoder: torch.nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.img_size = encoder.img_size
        self.patch_embed = encoder.patch_embed
        self.neck = encoder.neck
        self.enabled = True
        self._input: torch.Tensor | None = None
        self._trunk: torch.Tensor | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.enabled and self._input is not None and torch.equal(x, self._input)):
            trunk = self.encoder.patch_embed(x)
            if self.encoder.pos_embed is not None:
                trunk = trunk + self.encoder.pos_embed
            for block in self.encoder.blocks:
                trunk = block(trunk)
            self._input, self._trunk = x.clone(), trunk
        return self.encoder.neck(self._trunk.permute(0, 3, 1, 2))


class DecoderCache(torch.nn.Module):
    """SAM's mask decoder, timed; after :meth:`record`, replaying its outputs call by call.

    Both implementations call ``model.mask_decoder`` once per point batch, with
    the same inputs in the same order; replaying takes the decoder's cost (the
    same for both) out of their timings. Each replayed call checks that its
    prompt embeddings are the recorded ones.
    """

    def __init__(self, decoder: torch.nn.Module) -> None:
        super().__init__()
        self.decoder = decoder
        self.seconds = 0.0
        self.replaying = False
        self.calls: list[tuple[torch.Tensor, tuple]] = []
        self.position = 0

    def record(self) -> None:
        self.replaying, self.calls, self.seconds = False, [], 0.0

    def replay(self) -> None:
        self.replaying, self.position = True, 0

    def forward(self, **kwargs):
        sparse = kwargs["sparse_prompt_embeddings"]
        if self.replaying:
            recorded, outputs = self.calls[self.position]
            if not torch.equal(recorded, sparse):
                raise RuntimeError("the decoder is called with other prompts than recorded")
            self.position += 1
            return outputs
        start = time.perf_counter()
        outputs = self.decoder(**kwargs)
        self.seconds += time.perf_counter() - start
        self.calls.append((sparse.clone(), outputs))
        return outputs


def load_frame(long_side: int) -> tuple[np.ndarray, str]:
    """(H, W, 3) uint8 RGB, long side ``long_side``: the real frame, or a synthetic one."""
    bgr = cv2.imread(str(FRAME), cv2.IMREAD_COLOR)
    if bgr is not None:
        h, w = bgr.shape[:2]
        scale = long_side / max(h, w)
        size = (round(w * scale), round(h * scale))
        rgb = cv2.cvtColor(cv2.resize(bgr, size, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        return rgb, f"{FRAME.relative_to(SHARED.parent)} resized to {size[0]}x{size[1]}"
    rng = np.random.default_rng(0)
    h, w = long_side * 3 // 4, long_side
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[:] = (150, 120, 90)  # table
    yy, xx = np.mgrid[:h, :w]
    for _ in range(8):  # objects: discs and boxes of random colours
        cy, cx, r = rng.integers(h // 8, h - h // 8), rng.integers(w // 8, w - w // 8), h // 10
        colour = rng.integers(0, 256, 3)
        if rng.random() < 0.5:
            rgb[(yy - cy) ** 2 + (xx - cx) ** 2 < r**2] = colour
        else:
            rgb[cy - r : cy + r, cx - r // 2 : cx + r // 2] = colour
    noise = rng.integers(-8, 9, rgb.shape)
    return np.clip(rgb.astype(int) + noise, 0, 255).astype(np.uint8), f"synthetic {w}x{h}"


def reset_peak_rss() -> bool:
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def peak_rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def timed(fn, can_reset: bool):
    """(result, seconds, peak RSS rise in MB or NaN)."""
    before = rss_mb()
    if can_reset:
        reset_peak_rss()
    start = time.perf_counter()
    result = fn()
    seconds = time.perf_counter() - start
    rise = peak_rss_mb() - before if can_reset else float("nan")
    return result, seconds, rise


def agreement(proposals, anns: list[dict]) -> tuple[int, int, float, float]:
    """(masks equal at the same rank, total, max |dIoU|, max |dstability|)."""
    total = max(len(anns), len(proposals))
    n = min(len(anns), len(proposals))
    if n == 0:
        return 0, total, 0.0, 0.0
    ours = rle_utils.decode(proposals.rles[:n])
    equal = sum(bool(np.array_equal(ours[i], anns[i]["segmentation"])) for i in range(n))
    d_iou = np.abs(proposals.scores[:n] - [a["predicted_iou"] for a in anns[:n]]).max()
    d_stab = np.nanmax(np.abs(proposals.stability[:n] - [a["stability_score"] for a in anns[:n]]))
    return equal, total, float(d_iou), float(d_stab)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points-per-side", type=int, default=16)
    parser.add_argument("--size", type=int, default=640, help="long side of the frame, pixels")
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--points-per-batch", type=int, default=64)
    parser.add_argument("--pred-iou-thresh", type=float, default=0.25)
    parser.add_argument("--stability-score-thresh", type=float, default=0.9)
    parser.add_argument("--box-nms-thresh", type=float, default=0.7)
    parser.add_argument(
        "--threads", type=int, default=None, help="torch threads (default: torch's)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--end-to-end", action="store_true", help="also time with the encoder")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    rgb, source = load_frame(args.size)
    frame = Frame("bench", rgb, None, np.zeros(rgb.shape[:2], np.int32), {}, None)
    torch.manual_seed(args.seed)
    sam = sam_model_registry["vit_b"](checkpoint=None).eval()
    cache = TrunkCache(sam.image_encoder)
    sam.image_encoder = cache
    settings = dict(
        points_per_side=args.points_per_side,
        points_per_batch=args.points_per_batch,
        pred_iou_thresh=args.pred_iou_thresh,
        stability_score_thresh=args.stability_score_thresh,
        box_nms_thresh=args.box_nms_thresh,
    )
    print(f"frame: {source}; vit_b (random, seed {args.seed}, shaped decoder); {settings}")
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, CPU")

    start = time.perf_counter()
    SamPredictor(sam).set_image(rgb)  # the encoder, once; fills the trunk cache
    encoder_s = time.perf_counter() - start
    shape_sam(sam, calibration_image=rgb)
    decoder = DecoderCache(sam.mask_decoder)
    sam.mask_decoder = decoder
    official = SamAutomaticMaskGenerator(sam, output_mode="binary_mask", **settings)
    ours = SamSegmentator(SamConfig(None, **settings), model=sam)
    calls = {"official": lambda: official.generate(rgb), "sgcli": lambda: ours.propose(frame)}
    names = tuple(calls)
    can_reset = reset_peak_rss()

    decoder.record()  # one official run with the decoder, recording its outputs
    _, recorded_s, _ = timed(calls["official"], False)
    decoder_s = decoder.seconds
    # after the decoder, at the run's thread count and single-threaded (steadier on a busy host)
    thread_counts = list(dict.fromkeys([torch.get_num_threads(), 1]))
    runs = {(t, k): [] for t in thread_counts for k in names}
    memory: dict[str, list] = {k: [] for k in names}
    results = {}
    threads = torch.get_num_threads()
    for count in thread_counts:
        torch.set_num_threads(count)
        for _ in range(args.repeats):
            for name in names:
                decoder.replay()
                results[name], seconds, rise = timed(calls[name], can_reset)
                runs[count, name].append(seconds)
                memory[name].append(rise)
    torch.set_num_threads(threads)
    measured: dict[str, list] = {k: [] for k in names}
    if args.end_to_end:
        cache.enabled = False
        decoder.record()
        for _ in range(args.repeats):
            for name in names:
                decoder.calls = []
                measured[name].append(timed(calls[name], False)[1])
        cache.enabled = True
    anns, proposals = results["official"], results["sgcli"]

    rest = {k: statistics.median(runs[threads, k]) for k in names}
    post = {k: decoder_s + v for k, v in rest.items()}
    full = {k: encoder_s + v for k, v in post.items()}
    equal, total, d_iou, d_stab = agreement(proposals, anns)

    def line(label: str, values: dict) -> str:
        ratio = values["official"] / values["sgcli"]
        return (
            f"{label}: official {values['official']:.2f} s, sgcli {values['sgcli']:.2f} s, "
            f"ratio {ratio:.2f}x"
        )

    print(f"image encoder (SamPredictor.set_image, the same in both): {encoder_s:.2f} s")
    print(
        f"mask decoder (the same calls in both): {decoder_s:.2f} s "
        f"(official run recording it: {recorded_s:.2f} s)"
    )
    print(f"masks: official {len(anns)}, sgcli {len(proposals)}")
    for count in thread_counts:
        label = f"after the decoder (upsampling, filters, NMS, RLE), {count} thread(s)"
        values = {k: statistics.median(runs[count, k]) for k in names}
        print(line(f"{label}, median of {args.repeats}", values))
    print(line(f"post-encoder = decoder + after the decoder ({threads} threads)", post))
    print(line(f"end-to-end = encoder + decoder + after the decoder ({threads} threads)", full))
    if args.end_to_end:
        print(line("end-to-end, measured", {k: statistics.median(v) for k, v in measured.items()}))
    print(
        f"agreement: {equal}/{total} masks equal at the same rank; "
        f"max |d predicted IoU| {d_iou:.2e}, max |d stability| {d_stab:.2e}"
    )
    if can_reset:
        print(
            "peak RSS rise after the decoder (max over repeats): "
            f"official {max(memory['official']):.0f} MB, sgcli {max(memory['sgcli']):.0f} MB"
        )
    else:
        print("peak memory: /proc/self/clear_refs not writable here; not measured")


if __name__ == "__main__":
    main()
