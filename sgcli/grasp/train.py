"""Training the three heads (``sgcli train-heads``).

Training data: the episodes of the train split written by ``score``. Each
gives a query frame, its target class and the candidate the classifier chose;
the sample is the query's depth with that candidate's cached heatmap H_q
(``--heatmap candidate``, the paper's: SAM never runs here) or the soft
ground-truth class mask (``--heatmap gt``, an ablation the paper lacks), and
the targets are the ground-truth grasps of every instance of the class.

Each head is trained on its own (cross-entropy, class weights for angle and
width, Adam with weight decay 1e-5), with an augmentation (``AUGMENTATIONS``):
``fsg`` (FSG-Net's: a zoom of 1 to 1.35 and a rotation of +-5 degrees about
the frame centre, the default), ``flip`` (horizontal and vertical flips and a
random translation, a crop of 90 % of the frame placed at a random offset,
sgcli before issue 11), ``rotate`` (flips, a zoom of 1 to 1.35 and any
rotation) or ``none``. The grasp rectangles are transformed with the images,
so the targets stay exact (FSG-Net rotates its label images instead). A
checkpoint is written after every epoch and training resumes from it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from sgcli.device import resolve_device
from sgcli.errors import ConfigError, DataError, SgcliError
from sgcli.grasp.bins import Bins
from sgcli.grasp.checkpoint import HeadsCheckpoint, resume_difference
from sgcli.grasp.heads import HEADS, get_preset, scheduled_lr
from sgcli.grasp.targets import (
    DEPTH_FILLS,
    TargetRules,
    WorkGrid,
    grasp_targets,
    grasp_widths,
    head_inputs,
    item_index,
)
from sgcli.grasp.validation import head_figures, score_of
from sgcli.store.candidates import CandidateStore
from sgcli.structures.frame import FrameSource
from sgcli.structures.proposals import soft_heatmap
from sgcli.structures.rectangles import wrap_angle

HEATMAP_SOURCES = ("candidate", "gt")
#: progress(head, epoch, step, steps_per_epoch, loss)
TrainProgress = Callable[[str, int, int, int, float], None]
#: epoch_report(head, epoch, held-out figures, collapse reason or None), after every epoch
EpochReport = Callable[[str, int, dict, "str | None"], None]
#: where the angle and width losses count; see :func:`train_heads`
LOSS_REGIONS = ("labelled", "graspable", "all")
#: which epoch's weights a head keeps: the last, or the best on the held-out frames
KEEP = ("last", "best")
#: the training augmentations; see the module docstring
AUGMENTATIONS = ("fsg", "flip", "rotate", "none")


def split_held_out(samples: list[Sample], fraction: float, seed: int) -> tuple[list[Sample], list[Sample]]:
    """(training, held-out) samples: a seeded ``fraction`` of the frames (at least one when there
    are two or more), so that no held-out frame is trained on. With a single frame (or fraction
    0) nothing can be held out: the figures are then taken on a tenth of the training samples."""
    keys = sorted({s.key for s in samples})
    if not 0 <= fraction < 1:
        raise ConfigError(f"validation fraction {fraction}: choose a value in [0, 1)")
    n = min(len(keys) - 1, max(1, round(fraction * len(keys)))) if fraction > 0 and len(keys) > 1 else 0
    held = set(np.random.default_rng([seed, 2]).permutation(keys)[:n].tolist()) if n else set()
    train = [s for s in samples if s.key not in held]
    return train, ([s for s in samples if s.key in held] or train[: max(1, len(train) // 10)])


@dataclass
class Sample:
    """One training sample: a query frame, its class and the heatmap's source."""

    key: str
    class_id: int
    candidate_row: int  # -1: use the ground-truth mask


class HeadsData(torch.utils.data.Dataset):
    """Inputs and targets of the samples, built on the fly (nothing held for the whole split)."""

    def __init__(
        self,
        dataset: FrameSource,
        samples: list[Sample],
        candidates: CandidateStore | None,
        bins: Bins,
        long_side: int,
        augment: str,
        seed: int,
        rules: TargetRules = TargetRules(),
        depth_fill: str = "inpaint",
    ) -> None:
        self.dataset = dataset
        self.depth_fill = depth_fill
        self.samples = samples
        self.candidates = candidates
        self.bins = bins
        self.long_side = long_side
        self.augment = augment
        self.seed = seed
        self.rules = rules
        self.epoch = 0
        self._frames: dict[str, object] = {}

    def __len__(self) -> int:
        return len(self.samples)

    def _frame(self, key: str):
        if key not in self._frames:
            if len(self._frames) > 512:  # a demo's training split stays in memory
                self._frames.clear()
            self._frames[key] = self.dataset.load(key)
        return self._frames[key]

    def heatmap(self, sample: Sample, frame) -> np.ndarray:
        if sample.candidate_row < 0 or self.candidates is None:
            return soft_heatmap(frame.class_mask(sample.class_id))
        rows = self.candidates.rows_of(sample.key)
        if not rows.start <= sample.candidate_row < rows.stop:
            raise DataError(f"candidate row {sample.candidate_row} is not a candidate of {sample.key}")
        return self.candidates.table.read("heatmaps", slice(sample.candidate_row, sample.candidate_row + 1))[0]

    def __getitem__(self, i: int):
        sample = self.samples[i]
        frame = self._frame(sample.key)
        depth = frame.depth if frame.depth is not None else np.full(frame.rgb.shape[:2], np.nan, np.float32)
        heat = self.heatmap(sample, frame)
        instance_ids = [j for j, c in frame.instance_classes.items() if c == sample.class_id]
        is_target = np.isin(frame.grasps.instance_ids, instance_ids)
        keep = is_target if self.rules.maps == "target" else np.ones(len(is_target), bool)
        rects = frame.grasps.rects[keep].astype(np.float64)
        fx = float(frame.intrinsics[0, 0]) if frame.intrinsics is not None else None
        # per grasp: score, width (before any transform: metric widths stay), object, target?
        extra = np.stack([
            frame.grasps.scores[keep].astype(np.float64), grasp_widths(rects, depth, fx, self.bins),
            frame.grasps.instance_ids[keep].astype(np.float64), is_target[keep].astype(np.float64),
        ], axis=1)  # fmt: skip
        heat = cv2_resize_like(heat, depth.shape)
        if self.augment != "none":
            rng = np.random.default_rng([self.seed, self.epoch, i])
            depth, heat, rects, extra = augment(depth, heat, rects, extra, rng, self.augment)
        grid = WorkGrid.for_frame(*depth.shape, self.long_side)
        inputs = head_inputs(depth, heat, grid, self.depth_fill)
        maps = grasp_targets(
            rects, extra[:, 0], extra[:, 1], grid, self.bins,
            is_target=extra[:, 3] > 0, object_ids=extra[:, 2].astype(np.int64), rules=self.rules,
        )  # fmt: skip
        return (torch.from_numpy(inputs), *(torch.from_numpy(m) for m in maps))


def cv2_resize_like(heat: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A heatmap at the frame's size (it is stored with long side 256)."""
    return cv2.resize(heat, (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


def augment(depth: np.ndarray, heat: np.ndarray, rects: np.ndarray, extra: np.ndarray, rng: np.random.Generator, mode: str):
    """One augmentation (``AUGMENTATIONS``) of frame-sized arrays, the rectangles moved alike;
    ``extra`` holds per-rectangle columns kept with them (rectangles whose centre leaves the
    frame are dropped)."""
    h, w = depth.shape
    rects = rects.copy()
    if mode in ("flip", "rotate"):
        if rng.random() < 0.5:  # horizontal flip: x -> w-1-x, theta -> -theta
            depth, heat = depth[:, ::-1], heat[:, ::-1]
            rects[:, 0] = w - 1 - rects[:, 0]
            rects[:, 2] = wrap_angle(-rects[:, 2])
        if rng.random() < 0.5:  # vertical flip
            depth, heat = depth[::-1], heat[::-1]
            rects[:, 1] = h - 1 - rects[:, 1]
            rects[:, 2] = wrap_angle(-rects[:, 2])
    if mode == "flip":
        return _translate(depth, heat, rects, extra, rng)
    degrees = float(rng.uniform(-5.0, 5.0) if mode == "fsg" else rng.uniform(-180.0, 180.0))
    zoom = float(rng.uniform(1.0, 1.35))
    # cv2: a positive angle turns the image counter-clockwise as displayed, as theta counts
    matrix = cv2.getRotationMatrix2D(((w - 1) / 2, (h - 1) / 2), degrees, zoom)
    depth = cv2.warpAffine(np.ascontiguousarray(depth), matrix, (w, h), flags=cv2.INTER_NEAREST,
                           borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))  # fmt: skip
    heat = cv2.warpAffine(np.ascontiguousarray(heat), matrix, (w, h), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)  # fmt: skip
    centres = np.c_[rects[:, :2], np.ones(len(rects))] @ matrix.T
    rects[:, :2] = centres
    rects[:, 2] = wrap_angle(rects[:, 2] + np.radians(degrees))
    rects[:, 3:5] *= zoom
    inside = (centres[:, 0] >= 0) & (centres[:, 0] <= w - 1) & (centres[:, 1] >= 0) & (centres[:, 1] <= h - 1)
    return depth, heat, rects[inside], extra[inside]


def _translate(depth, heat, rects, extra, rng):
    """A crop of 90 % of the frame placed at a random offset (sgcli's ``flip`` augmentation)."""
    h, w = depth.shape
    ch, cw = int(h * 0.9), int(w * 0.9)
    y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
    ty, tx = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
    moved_depth = np.full_like(depth, np.nan)
    moved_heat = np.zeros_like(heat)
    moved_depth[ty : ty + ch, tx : tx + cw] = depth[y0 : y0 + ch, x0 : x0 + cw]
    moved_heat[ty : ty + ch, tx : tx + cw] = heat[y0 : y0 + ch, x0 : x0 + cw]
    rects[:, 0] += tx - x0
    rects[:, 1] += ty - y0
    inside = (rects[:, 0] >= tx) & (rects[:, 0] < tx + cw) & (rects[:, 1] >= ty) & (rects[:, 1] < ty + ch)
    return np.ascontiguousarray(moved_depth), np.ascontiguousarray(moved_heat), rects[inside], extra[inside]


def train_heads(
    dataset: FrameSource,
    samples: list[Sample],
    candidates: CandidateStore | None,
    out: Path,
    preset_name: str,
    epochs: int,
    heads: tuple[str, ...] = HEADS,
    heatmap: str = "candidate",
    device: str = "cpu",
    seed: int = 0,
    batch_size: int | None = None,
    lr: float | None = None,
    progress: TrainProgress | None = None,
    *,
    bins: Bins,
    dataset_name: str,
    loss_region: str = "labelled",
    validation_fraction: float = 0.1,
    keep: str = "last",
    epoch_report: EpochReport | None = None,
    rules: TargetRules = TargetRules(),
    augmentation: str = "fsg",
    upsample: str | None = None,
    trained_on: dict | None = None,
    lr_schedule: str | None = None,
    force: bool = False,
    depth_fill: str = "inpaint",
) -> HeadsCheckpoint:
    """Train (or resume training) the heads to ``epochs`` epochs each; checkpoint after every epoch.

    ``dataset`` gives the frames (``load(key)``), ``bins`` the angle and width classes (the
    dataset's width range), ``dataset_name`` is recorded in the checkpoint. ``loss_region``:
    where the angle and width losses count (``labelled``, the default: every pixel under a drawn
    grasp's patch, every object's with ``maps="all"``; ``graspable``: the target's patches only,
    the pixels the decoder reads; ``all``: every pixel with FSG-Net's class weights, the
    background included, which collapses the angle head on the demo; docs/experiments/grasp.md). A seeded
    ``validation_fraction`` of the frames is held out; after every epoch the head's figures on
    them are recorded (``sgcli.grasp.validation``) with the best epoch; ``keep`` says whose
    weights the head keeps (``last``, the default: a held-out set of a few frames picks a noisy
    best; ``best``), and a kept head that collapsed is marked in ``checkpoint.collapsed``.
    ``rules`` (``sgcli.grasp.targets.TargetRules``), ``augmentation`` (``AUGMENTATIONS``) and
    ``upsample`` and ``lr_schedule`` (None: the preset's) are recorded; a checkpoint is resumed only with the same.
    ``trained_on`` (``sgcli.grasp.checkpoint.trained_on``) is recorded as given when the
    checkpoint is created; a checkpoint is resumed only on the same data (same record, the
    root aside), and every run is appended to its ``history``. ``force``: an existing
    checkpoint at ``out`` is not resumed; training starts afresh and replaces it.
    """
    preset = get_preset(preset_name, upsample, lr_schedule)
    if augmentation not in AUGMENTATIONS:
        raise ConfigError(f"unknown --augment {augmentation!r}; choose {', '.join(AUGMENTATIONS)}")
    if depth_fill not in DEPTH_FILLS:
        raise ConfigError(f"unknown --depth-fill {depth_fill!r}; choose {' or '.join(DEPTH_FILLS)}")
    unknown = set(heads) - set(HEADS)
    if unknown:
        raise ConfigError(f"unknown head(s) {sorted(unknown)}; choose from {', '.join(HEADS)}")
    if heatmap not in HEATMAP_SOURCES:
        raise ConfigError(f"unknown --heatmap {heatmap!r}; choose {' or '.join(HEATMAP_SOURCES)}")
    if not samples:
        raise ConfigError("no training sample: the episodes file is empty")
    if Path(out).exists() and not force:
        checkpoint = HeadsCheckpoint.load(out)
        if checkpoint.preset != preset or checkpoint.bins != bins:
            raise SgcliError(
                f"{out}: a checkpoint of preset {checkpoint.preset.name!r} ({checkpoint.preset.upsample} upsampling) "
                f"with {checkpoint.bins.width_unit} width bins ({checkpoint.bins.width_classes} classes); training "
                f"{preset.name!r} would mix them: pass another --out or the same --preset and options, or --force "
                "to train afresh"
            )
        if checkpoint.epochs and (
            checkpoint.targets != rules.to_json() or checkpoint.augmentation != augmentation
            or checkpoint.depth_fill != depth_fill
        ):  # fmt: skip
            raise SgcliError(
                f"{out}: trained with targets {checkpoint.targets}, {checkpoint.augmentation!r} augmentation and "
                f"{checkpoint.depth_fill!r} depth fill; "
                "pass another --out or the same options, or --force to train afresh (`make clean` for the demo)"
            )
        if checkpoint.dataset != dataset_name or checkpoint.heatmap != heatmap:
            raise SgcliError(
                f"{out}: trained on {checkpoint.dataset} with {checkpoint.heatmap} heatmaps; pass another --out, "
                "or --force to train afresh"
            )
        difference = (
            resume_difference(checkpoint.trained_on, trained_on) if checkpoint.epochs and trained_on else None
        )
        if difference:
            raise SgcliError(
                f"{out}: trained on other data than this run's ({difference}); resuming would mix them: "
                "pass another --out, or --force to train afresh"
            )
    else:
        checkpoint = HeadsCheckpoint(preset, bins, dataset_name, heatmap)
    if trained_on is not None and not (checkpoint.epochs and checkpoint.trained_on):
        checkpoint.trained_on = trained_on  # a new checkpoint (or one from before the record)
    if keep not in KEEP:
        raise ConfigError(f"unknown --keep {keep!r}; choose {' or '.join(KEEP)}")
    if loss_region not in LOSS_REGIONS:
        raise ConfigError(f"unknown loss region {loss_region!r}; choose {', '.join(LOSS_REGIONS)}")
    if checkpoint.epochs and checkpoint.loss_region != loss_region:
        raise SgcliError(
            f"{out}: trained with the {checkpoint.loss_region!r} loss region; pass another --out or --force"
        )
    checkpoint.loss_region = loss_region
    checkpoint.targets, checkpoint.augmentation = rules.to_json(), augmentation
    checkpoint.depth_fill = depth_fill
    run_entry = {
        "dataset": dataset_name,
        "root": (trained_on or {}).get("root"),
        "episodes": ((trained_on or {}).get("episodes") or {}).get("file"),
        "heads": list(heads),
        "epochs": epochs,
    }
    if not checkpoint.history or checkpoint.history[-1] != run_entry:  # a resumed run of the same call adds none
        checkpoint.history.append(run_entry)
    torch_device = resolve_device(device)
    train_samples, held_out = split_held_out(samples, validation_fraction, seed)
    source = candidates if heatmap == "candidate" else None
    data = HeadsData(dataset, train_samples, source, bins, preset.long_side, augmentation, seed, rules, depth_fill)
    validation = HeadsData(dataset, held_out, source, bins, preset.long_side, "none", seed, rules, depth_fill)
    held_out_items = [validation[i] for i in range(len(validation))]  # no augmentation: built once
    weights = {
        "quality": None
        if preset.quality_foreground_weight == 1.0
        else torch.tensor([1.0, preset.quality_foreground_weight]),
        "angle": torch.from_numpy(bins.angle_weights()),
        "width": torch.from_numpy(bins.width_weights()),
    }
    # The heads are separate networks with their own losses and optimisers (the paper's per-head
    # training); each head's batches are the same (same shuffle seed and augmentation per epoch),
    # so one pass over the data per epoch feeds every head still training: the same result as
    # one pass per head, at a third of the data cost.
    nets, optims, losses_fn = {}, {}, {}
    for head in heads:
        torch.manual_seed(seed)
        net = checkpoint.model(head).to(torch_device)
        if head in checkpoint.last_state:  # resume from the last epoch, not the best one
            net.load_state_dict(checkpoint.last_state[head])
        optim = torch.optim.Adam(net.parameters(), lr=lr or preset.lr, weight_decay=1e-5)
        if head in checkpoint.optimizer:
            optim.load_state_dict(checkpoint.optimizer[head])
        w = weights[head]
        masked = head != "quality" and loss_region != "all"
        nets[head], optims[head] = net, optim
        losses_fn[head] = nn.CrossEntropyLoss(
            weight=None if w is None else w.to(torch_device), reduction="none" if masked else "mean"
        )
    # the masked loss regions: the target's patches (graspable) or every drawn one's (labelled)
    region_index = item_index("labelled" if loss_region == "labelled" else "quality")
    generator = torch.Generator().manual_seed(seed)
    first_epoch = min((checkpoint.epochs.get(h, 0) for h in heads), default=epochs)
    for epoch in range(first_epoch, epochs):
        active = [h for h in heads if checkpoint.epochs.get(h, 0) <= epoch]
        data.epoch = epoch
        generator.manual_seed(seed * 1000 + epoch)
        loader = torch.utils.data.DataLoader(
            data, batch_size=batch_size or preset.batch_size, shuffle=True, generator=generator
        )
        totals = dict.fromkeys(active, 0.0)
        count = 0
        for head in active:
            nets[head].train()
            for group in optims[head].param_groups:  # per epoch: a resumed run sets the same rate
                group["lr"] = scheduled_lr(preset, lr or preset.lr, epoch, epochs)
        for step, batch in enumerate(loader):
            inputs = batch[0].to(torch_device)
            region = (batch[region_index] > 0).to(torch_device)
            count += len(inputs)
            for head in active:
                optims[head].zero_grad()
                loss = losses_fn[head](nets[head](inputs), batch[item_index(head)].to(torch_device))
                if loss.dim():  # a masked loss region: the mean over its pixels
                    loss = (loss * region).sum() / region.sum().clamp(min=1)
                loss.backward()
                optims[head].step()
                totals[head] += float(loss.detach()) * len(inputs)
                if progress is not None:
                    progress(head, epoch, step + 1, len(loader), float(loss.detach()))
        for head in active:
            net = nets[head]
            state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
            checkpoint.last_state[head] = state
            checkpoint.optimizer[head] = optims[head].state_dict()
            checkpoint.epochs[head] = epoch + 1
            checkpoint.losses.setdefault(head, []).append(totals[head] / max(count, 1))
            figures, collapse = head_figures(net, head, held_out_items, torch_device)
            history = checkpoint.validation.setdefault(head, [])
            history.append(figures)
            best = checkpoint.best_epoch.get(head)
            if best is None or score_of(head, figures) > score_of(head, history[best - 1]):
                checkpoint.best_epoch[head] = epoch + 1
            if keep == "last" or checkpoint.best_epoch[head] == epoch + 1:
                checkpoint.state[head] = state  # the weights the checkpoint's users get
                if collapse is None:
                    checkpoint.collapsed.pop(head, None)
                else:
                    checkpoint.collapsed[head] = collapse
            if epoch_report is not None:
                epoch_report(head, epoch, figures, collapse)
        checkpoint.save(out)
    return checkpoint
