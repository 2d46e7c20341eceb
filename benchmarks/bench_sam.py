"""SAM automatic mask generation: official generator, sgcli before, sgcli after; time and identity.

One run, one frame, one model instance, the same settings for all three:

- **official**: segment-anything's ``SamAutomaticMaskGenerator``;
- **before**: sgcli's rewrite of the work after the decoder (issue 11) with
  the official ``MaskDecoder.forward`` for every batch (``BeforeSegmentator``
  below: ``SamSegmentator`` with its ``_decode`` put back to the official
  decoder, which is what ``sgcli`` ran before issue 16);
- **after**: ``SamSegmentator`` as it is (``sgcli.segment.sam_decoder``: the
  shared image-side work once, the mask branch only for prompts with an
  output above ``pred_iou_thresh``).

Each is split into encoder / decoder / post-processing seconds (CPU seconds
of the process, ``time.process_time``, on a CPU; wall seconds after
``torch.cuda.synchronize`` on a GPU). The encoder (``SamPredictor.set_image``,
the same code in all three) runs once in full and is charged to each; its ViT
trunk's output is then cached for this image, so the three runs repeat only
the neck (and its time is left out of their decoder and post-processing).
"before" calls the official decoder with the same inputs as the official
generator, call by call, so by default it replays the official run's decoder
outputs and is charged the official decoder's time (``--rerun-before`` runs
it again). Post-processing is the rest of each run (prompt encoding,
upsampling, filters, NMS, RLE). With ``--encoder-autocast`` the one full
encoder run (charged to all three) is under autocast, and only "after" runs
the neck under it too: its masks differ from the official ones, as documented.

The model is a full-size vit_b (``sam_model_registry["vit_b"]``), randomly
initialised from a seed (no weights are downloaded). Random weights give
image-wide noise that NMS collapses to a few masks, so the decoder is shaped
as in the tests (``tests/segment/test_sam.py::shape_sam``): each point gives
nested blobs around it, and the filters and NMS keep a realistic share. The
decoder's cost does not depend on its weights' values; the share of prompts
whose masks are computed ("prompts upscaled") does, and is printed.

With ``--backends sam,sam2,mobile-sam`` it compares the SAM-family
backends instead, on the same frame and grid: SAM 1 ViT-B (``sam``), SAM 2.1
(``sam2``, the sizes of ``--sam2-models``, built from the sam2 package's
configs) and MobileSAM (``mobile-sam``), each randomly initialised from the
seed and shaped as in its tests (``shape_sam``, ``shape_sam2``), each run
through its official generator and through sgcli's backend: encoder, decoder
and post-processing seconds (the encoder is ``set_image``; the decoder SAM's
``MaskDecoder`` / sgcli's ``decode_prompts`` / SAM 2's ``sam_mask_decoder``
with its prompt encoder; post-processing the rest of the run), the peak RSS
rise of each run, the candidates kept and how many equal the official masks
at the same rank. SAM 2's predicted IoU is a sigmoid (about 0.48-0.58 on the
shaped model), so its IoU threshold is ``--sam2-pred-iou-thresh`` (0.5: about
half of the outputs pass, as 0.25 does for the shaped SAM decoders).

    .venv/bin/python benchmarks/bench_sam.py --points-per-side 16
    .venv/bin/python benchmarks/bench_sam.py --sweep 16,32,64,128 --threads 1,2
    .venv/bin/python benchmarks/bench_sam.py --device cuda --encoder-autocast bf16
    .venv/bin/python benchmarks/bench_sam.py --backends sam,sam2,mobile-sam --threads 1
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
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

from sgcli.segment import sam as sam_module  # noqa: E402
from sgcli.segment.sam import SamConfig, SamSegmentator  # noqa: E402
from sgcli.segment.sam_decoder import DecodedPrompts  # noqa: E402
from sgcli.structures import rle as rle_utils  # noqa: E402
from sgcli.structures.frame import Frame  # noqa: E402
from tests.segment.test_sam import shape_sam, tiny_sam  # noqa: E402

PHASES = ("encoder", "decoder", "post")


class Clock:
    """CPU seconds of the process (CPU) or wall seconds after a synchronize (CUDA)."""

    def __init__(self, device: torch.device) -> None:
        self.cuda = device.type == "cuda"

    def __call__(self) -> float:
        if self.cuda:
            torch.cuda.synchronize()
            return time.perf_counter()
        return time.process_time()


class Timed(torch.nn.Module):
    """A module whose calls add their seconds to ``seconds``."""

    def __init__(self, module: torch.nn.Module, clock: Clock) -> None:
        super().__init__()
        self.module, self.clock, self.seconds = module, clock, 0.0

    def forward(self, *args, **kwargs):
        start = self.clock()
        try:
            return self.module(*args, **kwargs)
        finally:
            self.seconds += self.clock() - start


class TrunkCache(torch.nn.Module):
    """SAM's image encoder with its ViT trunk's output remembered for the last input.

    The neck (the last convolutions, which ``shape_sam`` changes) runs on
    every call, so the output is always that of the current weights.
    """

    def __init__(self, encoder: torch.nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.img_size = encoder.img_size
        self.patch_embed = encoder.patch_embed
        self.neck = encoder.neck
        self._input: torch.Tensor | None = None
        self._trunk: torch.Tensor | None = None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self._input is None or x.shape != self._input.shape or not torch.equal(x, self._input):
            trunk = self.encoder.patch_embed(x)
            if self.encoder.pos_embed is not None:
                trunk = trunk + self.encoder.pos_embed
            for block in self.encoder.blocks:
                trunk = block(trunk)
            self._input, self._trunk = x.clone(), trunk.float()  # float32 after an autocast
        return self.encoder.neck(self._trunk.permute(0, 3, 1, 2))


class OfficialDecoder(torch.nn.Module):
    """``MaskDecoder.forward``, timed; after :meth:`record`, it replays the outputs call by call.

    Each replayed call checks that its prompt embeddings are the recorded ones.
    """

    def __init__(self, decoder: torch.nn.Module, clock: Clock) -> None:
        super().__init__()
        self.decoder, self.clock = decoder, clock
        self.seconds, self.replaying, self.position = 0.0, False, 0
        self.calls: list[tuple[torch.Tensor, tuple]] = []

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
        start = self.clock()
        outputs = self.decoder(**kwargs)
        self.seconds += self.clock() - start
        self.calls.append((sparse.clone(), outputs))
        return outputs


class BeforeSegmentator(SamSegmentator):
    """sgcli before issue 16: the official decoder on every prompt of every batch."""

    def _decode(self, points, geometry, image_pe) -> DecodedPrompts:
        sparse, dense = self._prompt_embeddings(points, geometry)
        low_res, iou_preds = self.model.mask_decoder(
            image_embeddings=self.predictor.features,
            image_pe=image_pe,
            sparse_prompt_embeddings=sparse,
            dense_prompt_embeddings=dense,
            multimask_output=True,
        )
        return DecodedPrompts(iou_preds, torch.arange(len(iou_preds), device=iou_preds.device), low_res)


def load_frame(long_side: int) -> tuple[np.ndarray, str]:
    """(H, W, 3) uint8 RGB: the real frame (long side ``long_side``, 0 = as it is) or a synthetic one."""
    bgr = cv2.imread(str(FRAME), cv2.IMREAD_COLOR)
    if bgr is not None:
        h, w = bgr.shape[:2]
        if long_side and long_side != max(h, w):
            scale = long_side / max(h, w)
            bgr = cv2.resize(bgr, (round(w * scale), round(h * scale)), interpolation=cv2.INTER_AREA)
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        return rgb, f"{FRAME.relative_to(SHARED.parent)} at {rgb.shape[1]}x{rgb.shape[0]}"
    rng = np.random.default_rng(0)
    long_side = long_side or 1280
    h, w = long_side * 9 // 16, long_side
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


def _status_mb(field: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field):
            return int(line.split()[1]) / 1024
    return float("nan")


def agreement(proposals, anns: list[dict]) -> tuple[int, int, float]:
    """(masks equal at the same rank, total, max |d predicted IoU|)."""
    total = max(len(anns), len(proposals))
    n = min(len(anns), len(proposals))
    if n == 0:
        return 0, total, 0.0
    ours = rle_utils.decode(proposals.rles[:n])
    equal = sum(bool(np.array_equal(ours[i], anns[i]["segmentation"])) for i in range(n))
    d_iou = np.abs(proposals.scores[:n] - [a["predicted_iou"] for a in anns[:n]]).max()
    return equal, total, float(d_iou)


class Bench:
    """The model, the frame and the three implementations, with their timers."""

    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.device = torch.device(args.device)
        self.clock = Clock(self.device)
        self.rgb, self.source = load_frame(args.size)
        self.frame = Frame("bench", self.rgb, None, np.zeros(self.rgb.shape[:2], np.int32), {}, None)
        torch.manual_seed(args.seed)
        if args.model == "tiny":  # the tests' SAM: a smoke test of this script, not a timing
            sam = tiny_sam(seed=args.seed).to(self.device).eval()
        else:
            sam = sam_model_registry["vit_b"](checkpoint=None).to(self.device).eval()
        self.trunk = TrunkCache(sam.image_encoder)
        self.encoder = Timed(self.trunk, self.clock)
        self.encoder.img_size = self.trunk.img_size
        self.encoder.neck = self.trunk.neck  # what shape_sam sets
        sam.image_encoder = self.encoder
        self.sam = sam
        self.settings = dict(
            points_per_side=args.points_per_side,
            points_per_batch=args.points_per_batch,
            pred_iou_thresh=args.pred_iou_thresh,
            stability_score_thresh=args.stability_score_thresh,
            box_nms_thresh=args.box_nms_thresh,
        )
        start = self.clock()
        with self._autocast():
            SamPredictor(sam).set_image(self.rgb)  # the encoder in full, once
        self.encoder_s = self.clock() - start
        shape_sam(sam, calibration_image=self.rgb)
        self.raw_decoder = sam.mask_decoder
        self.official_decoder = OfficialDecoder(self.raw_decoder, self.clock)
        self.upscaled = 0
        self.prompts = 0
        self._count_upscaled()

    def _autocast(self):
        dtype = sam_module.ENCODER_AUTOCAST[self.args.encoder_autocast]
        if dtype is None:
            return torch.autocast(self.device.type, enabled=False)
        return torch.autocast(self.device.type, dtype=dtype)

    def _count_upscaled(self) -> None:
        def hook(module, args):
            self.upscaled += int(args[0].shape[0])

        self.raw_decoder.output_upscaling.register_forward_pre_hook(hook)

    def config(self, **overrides) -> SamConfig:
        settings = {**self.settings, **overrides}
        return SamConfig(
            None, device=self.args.device, encoder_autocast=self.args.encoder_autocast, **settings
        )

    def run(self, name: str, **overrides) -> tuple[object, dict[str, float], float]:
        """(output, seconds per phase, peak RSS rise in MB) of one implementation."""
        sam, settings = self.sam, {**self.settings, **overrides}
        decoder_timer = None
        if name == "official":
            sam.mask_decoder = self.official_decoder
            self.official_decoder.record()
            generator = SamAutomaticMaskGenerator(sam, output_mode="binary_mask", **settings)
            call = lambda: generator.generate(self.rgb)  # noqa: E731
        elif name == "before":
            sam.mask_decoder = self.official_decoder
            if self.args.rerun_before:
                self.official_decoder.record()
            else:
                self.official_decoder.replay()
            segmentator = BeforeSegmentator(self.config(**overrides), model=sam)
            call = lambda: segmentator.propose(self.frame)  # noqa: E731
        else:
            sam.mask_decoder = self.raw_decoder
            segmentator = SamSegmentator(self.config(**overrides), model=sam)
            decoder_timer = _TimedFunction(sam_module, "decode_prompts", self.clock)
            call = lambda: segmentator.propose(self.frame)  # noqa: E731
        official_decoder_s = self.official_decoder.seconds
        self.encoder.seconds = 0.0
        self.upscaled = 0
        before = _status_mb("VmRSS:")
        can_reset = reset_peak_rss()
        start = self.clock()
        try:
            output = call()
        finally:
            if decoder_timer is not None:
                decoder_timer.restore()
        measured = self.clock() - start
        rise = _status_mb("VmHWM:") - before if can_reset else float("nan")
        if decoder_timer is not None:
            decoder_s = inside = decoder_timer.seconds
        elif name == "before" and not self.args.rerun_before:
            decoder_s, inside = official_decoder_s, 0.0  # the official run's calls, replayed
        else:
            decoder_s = inside = self.official_decoder.seconds
        post = measured - self.encoder.seconds - inside
        phases = {"encoder": self.encoder_s, "decoder": decoder_s, "post": post}
        self.sam.mask_decoder = self.raw_decoder
        return output, phases, rise


class _TimedFunction:
    """Replaces ``module.name`` by a timed wrapper until :meth:`restore`."""

    def __init__(self, module, name: str, clock: Clock) -> None:
        self.module, self.name, self.clock = module, name, clock
        self.original = getattr(module, name)
        self.seconds = 0.0

        def timed(*args, **kwargs):
            start = clock()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.seconds += clock() - start

        setattr(module, name, timed)

    def restore(self) -> None:
        setattr(self.module, self.name, self.original)


def compare(bench: Bench) -> None:
    results, phases, memory, upscaled = {}, {}, {}, {}
    for name in ("official", "before", "after"):
        results[name], phases[name], memory[name] = bench.run(name)
        upscaled[name] = bench.upscaled
        print(f"  ran {name}: {sum(phases[name].values()):.1f} s", flush=True)
    unit = "wall s" if bench.clock.cuda else "CPU s"
    prompts = bench.args.points_per_side**2
    print(f"{'':10s} {'encoder':>9s} {'decoder':>9s} {'post':>9s} {'total':>9s} "
          f"{'beyond enc.':>11s} {'vs official':>11s} {'peak RSS rise':>13s}  ({unit})")
    official_total = sum(phases["official"].values())
    for name in phases:
        p = phases[name]
        total = sum(p.values())
        beyond = (p["decoder"] + p["post"]) / p["encoder"]
        print(
            f"{name:10s} {p['encoder']:9.2f} {p['decoder']:9.2f} {p['post']:9.2f} {total:9.2f} "
            f"{beyond:10.0%} {official_total / total:10.2f}x {memory[name]:10.0f} MB"
        )
    official = phases["official"]
    for name in ("before", "after"):
        p = phases[name]
        print(
            f"{name} vs official: decoder {official['decoder'] / p['decoder']:.2f}x, "
            f"post {official['post'] / p['post']:.2f}x, "
            f"beyond the encoder {(official['decoder'] + official['post']) / (p['decoder'] + p['post']):.2f}x, "
            f"end to end {official_total / sum(p.values()):.2f}x"
        )
    cap = official_total / official["encoder"]
    print(f"the encoder alone caps end to end at {cap:.2f}x")
    print(f"prompts upscaled (mask branch run): official {upscaled['official']}/{prompts}, "
          f"after {upscaled['after']}/{prompts}")
    anns = results["official"]
    for name in ("before", "after"):
        equal, total, d_iou = agreement(results[name], anns)
        print(f"masks {name} vs official: {equal}/{total} equal at the same rank "
              f"(official {len(anns)}, {name} {len(results[name])}); max |d predicted IoU| {d_iou:.1e}")


def sweep(bench: Bench) -> None:
    """sgcli after, decoder + post-processing per prompt, against points_per_batch and threads."""
    unit = "wall s" if bench.clock.cuda else "CPU s"
    print(f"points_per_batch x threads: sgcli after, decoder + post per 100 prompts ({unit}, and wall s)")
    for threads in bench.args.threads:
        torch.set_num_threads(threads)
        for batch in bench.args.sweep:
            wall = time.perf_counter()
            _, p, _ = bench.run("after", points_per_batch=batch)
            wall = time.perf_counter() - wall
            per = 100 / bench.args.points_per_side**2
            print(f"  batch {batch:4d}, {threads} thread(s): decoder {p['decoder'] * per:.2f}, "
                  f"post {p['post'] * per:.2f}, wall {wall * per:.2f}", flush=True)


class _TimedCall:
    """Replaces ``owner.name`` (a method or a module) by a timed wrapper until :meth:`restore`."""

    def __init__(self, owner, name: str, clock: Clock) -> None:
        self.owner, self.name, self.clock, self.seconds = owner, name, clock, 0.0
        self.original = getattr(owner, name)

        def timed(*args, **kwargs):
            start = clock()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.seconds += clock() - start

        setattr(owner, name, timed)

    def restore(self) -> None:
        setattr(self.owner, self.name, self.original)


def _measure(clock: Clock, call, timers: dict) -> tuple[object, dict[str, float], float]:
    """(output, seconds per phase, peak RSS rise in MB) of ``call()``; ``timers`` name the
    encoder and decoder wrappers (made by the caller, restored here)."""
    before = _status_mb("VmRSS:")
    can_reset = reset_peak_rss()
    start = clock()
    try:
        output = call()
    finally:
        for timer in timers.values():
            timer.restore()
    total = clock() - start
    rise = _status_mb("VmHWM:") - before if can_reset else float("nan")
    encoder, decoder = timers["encoder"].seconds, timers["decoder"].seconds
    return output, {"encoder": encoder, "decoder": decoder, "post": total - encoder - decoder}, rise


def _sam_family_runs(name: str, args, rgb: np.ndarray, frame: Frame, clock: Clock, device: torch.device):
    """[(label, run name, output, phases, rise)] of one backend: its official generator, then sgcli."""
    settings = dict(
        points_per_side=args.points_per_side,
        points_per_batch=args.points_per_batch,
        stability_score_thresh=args.stability_score_thresh,
        box_nms_thresh=args.box_nms_thresh,
    )
    runs = []
    if name in ("sam", "mobile-sam"):
        settings["pred_iou_thresh"] = args.pred_iou_thresh
        torch.manual_seed(args.seed)
        if name == "sam":
            official_model = sam_model_registry["vit_b"](checkpoint=None)
            label, generator_class = "SAM 1 vit_b", SamAutomaticMaskGenerator
        else:
            with warnings.catch_warnings():  # timm's deprecations, as sgcli.segment.mobile_sam
                warnings.simplefilter("ignore")
                import mobile_sam

            from sgcli.segment.mobile_sam import build_mobile_sam

            official_model = mobile_sam.build_sam_vit_t()
            label, generator_class = "MobileSAM vit_t", mobile_sam.SamAutomaticMaskGenerator
        official_model = shape_sam(official_model.to(device).eval(), calibration_image=rgb)
        if name == "sam":
            model = official_model
        else:
            model = build_mobile_sam().to(device)
            model.load_state_dict(official_model.state_dict())
        generator = generator_class(official_model, output_mode="binary_mask", **settings)
        predictor_class = type(generator.predictor)
        timers = {
            "encoder": _TimedCall(predictor_class, "set_image", clock),
            "decoder": _TimedCall(type(official_model.mask_decoder), "forward", clock),
        }
        runs.append((label, "official", *_measure(clock, lambda: generator.generate(rgb), timers)))
        if name == "sam":
            segmentator = SamSegmentator(SamConfig(None, device=args.device, **settings), model=model)
        else:
            from sgcli.segment.mobile_sam import MobileSamConfig, MobileSamSegmentator

            segmentator = MobileSamSegmentator(MobileSamConfig(None, device=args.device, **settings), model=model)
        timers = {
            "encoder": _TimedCall(SamSegmentator, "_set_image", clock),
            "decoder": _TimedCall(sam_module, "decode_prompts", clock),
        }
        runs.append((label, "sgcli", *_measure(clock, lambda: segmentator.propose(frame), timers)))
        return runs

    from sam2.automatic_mask_generator import SAM2AutomaticMaskGenerator
    from sam2.build_sam import build_sam2
    from sam2.sam2_image_predictor import SAM2ImagePredictor

    from sgcli.segment.sam2 import MODELS as SAM2_MODELS
    from sgcli.segment.sam2 import Sam2Config, Sam2Segmentator
    from tests.segment.test_sam2 import shape_sam2

    settings["pred_iou_thresh"] = args.sam2_pred_iou_thresh
    for size in args.sam2_models:
        torch.manual_seed(args.seed)
        model = build_sam2(SAM2_MODELS[size], None, device=str(device), mode="eval")
        shape_sam2(model.cpu(), calibration_image=rgb)
        model = model.to(device)
        decoder_class = type(model.sam_mask_decoder)
        for run in ("official", "sgcli"):
            timers = {
                "encoder": _TimedCall(SAM2ImagePredictor, "set_image", clock),
                "decoder": _TimedCall(decoder_class, "forward", clock),
            }
            if run == "official":
                generator = SAM2AutomaticMaskGenerator(model, output_mode="binary_mask", **settings)
                call = lambda generator=generator: generator.generate(rgb)  # noqa: E731
            else:
                segmentator = Sam2Segmentator(Sam2Config(None, device=args.device, **settings), model=model)
                call = lambda segmentator=segmentator: segmentator.propose(frame)  # noqa: E731
            label = size.replace("sam2.1_", "SAM 2.1 ").replace("sam2_", "SAM 2 ")
            runs.append((label, run, *_measure(clock, call, timers)))
        del model
    return runs


def compare_backends(args: argparse.Namespace) -> None:
    """The SAM-family backends side by side (module docstring)."""
    device = torch.device(args.device)
    clock = Clock(device)
    rgb, source = load_frame(args.size)
    frame = Frame("bench", rgb, None, np.zeros(rgb.shape[:2], np.int32), {}, None)
    where = torch.cuda.get_device_name(device) if clock.cuda else "CPU"
    print(f"frame: {source}; random weights (seed {args.seed}), shaped decoders; {args.points_per_side}x"
          f"{args.points_per_side} points, batch {args.points_per_batch}, pred_iou_thresh {args.pred_iou_thresh} "
          f"(sam2: {args.sam2_pred_iou_thresh}), stability {args.stability_score_thresh}, nms {args.box_nms_thresh}")
    print(f"torch {torch.__version__}, {where}, {torch.get_num_threads()} thread(s)")
    unit = "wall s" if clock.cuda else "CPU s"
    rows = []
    for name in args.backends:
        runs = _sam_family_runs(name, args, rgb, frame, clock, device)
        for label, run, _, phases, _ in runs:
            print(f"  ran {label} {run}: {sum(phases.values()):.1f} {unit}", flush=True)
        by_label: dict[str, dict] = {}
        for label, run, output, phases, rise in runs:
            by_label.setdefault(label, {})[run] = (output, phases, rise)
        for label, pair in by_label.items():
            anns = pair["official"][0]
            for run, (output, phases, rise) in pair.items():
                kept = len(output)
                if run == "sgcli":
                    equal, total, _ = agreement(output, anns)
                    same = f"{equal}/{total}"
                else:
                    same = ""
                rows.append((label, run, phases, rise, kept, same))
    print(f"{'model':22s} {'run':9s} {'encoder':>8s} {'decoder':>8s} {'post':>8s} {'total':>8s} "
          f"{'peak RSS rise':>13s} {'kept':>5s} {'equal':>8s}  ({unit} per frame)")
    for label, run, p, rise, kept, same in rows:
        print(f"{label:22s} {run:9s} {p['encoder']:8.2f} {p['decoder']:8.2f} {p['post']:8.2f} "
              f"{sum(p.values()):8.2f} {rise:10.0f} MB {kept:5d} {same:>8s}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points-per-side", type=int, default=16)
    parser.add_argument("--size", type=int, default=0, help="long side of the frame (0: as it is)")
    parser.add_argument("--points-per-batch", type=int, default=64)
    parser.add_argument("--pred-iou-thresh", type=float, default=0.25)
    parser.add_argument("--stability-score-thresh", type=float, default=0.9)
    parser.add_argument("--box-nms-thresh", type=float, default=0.7)
    parser.add_argument("--threads", type=lambda s: [int(t) for t in s.split(",")], default=None,
                        help="torch intra-op threads (a list with --sweep); default torch's")
    parser.add_argument("--sweep", type=lambda s: [int(b) for b in s.split(",")], default=None,
                        help="points_per_batch values to time sgcli after with (no comparison)")
    parser.add_argument("--rerun-before", action="store_true",
                        help="run the official decoder again for 'before' instead of replaying it")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--encoder-autocast", default="off", choices=list(sam_module.ENCODER_AUTOCAST))
    parser.add_argument("--model", choices=["vit_b", "tiny"], default="vit_b",
                        help="tiny: the tests' 256-pixel SAM, to check the script runs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--backends", type=lambda s: s.split(","), default=None,
                        help="compare these SAM-family backends (sam, sam2, mobile-sam) instead")
    parser.add_argument("--sam2-models", type=lambda s: s.split(","), default=["sam2.1_hiera_tiny"],
                        help="SAM 2 models for --backends sam2 (sam2.1_hiera_tiny, _small, _base_plus, _large)")
    parser.add_argument("--sam2-pred-iou-thresh", type=float, default=0.5)
    args = parser.parse_args()
    if args.threads and not args.sweep:
        torch.set_num_threads(args.threads[0])
    args.threads = args.threads or [torch.get_num_threads()]
    if args.backends:
        compare_backends(args)
        return

    bench = Bench(args)
    where = torch.cuda.get_device_name(bench.device) if bench.clock.cuda else "CPU"
    print(f"frame: {bench.source}; {args.model} (random, seed {args.seed}, shaped decoder); {bench.settings}")
    print(f"torch {torch.__version__}, {where}, {torch.get_num_threads()} thread(s), "
          f"encoder autocast {args.encoder_autocast}")
    if args.sweep:
        sweep(bench)
    else:
        compare(bench)


if __name__ == "__main__":
    main()
