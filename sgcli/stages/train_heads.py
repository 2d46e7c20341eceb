"""The ``train-heads`` stage: the quality, angle and width heads on a split's scored episodes.

Samples are the episodes ``score`` wrote for the split (the chosen candidate's
cached heatmap, or the ground-truth mask with ``heatmap="gt"``); the training
itself is ``sgcli.grasp.train``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from sgcli.datasets.base import IMAGE_FILES, Dataset
from sgcli.datasets.index import build_index
from sgcli.errors import ConfigError, DataError, SgcliError, check_number
from sgcli.grasp.bins import Bins
from sgcli.grasp.checkpoint import HeadsCheckpoint, trained_on
from sgcli.grasp.heads import HEADS
from sgcli.grasp.targets import TargetRules
from sgcli.grasp.train import EpochReport, Sample, TrainProgress, train_heads
from sgcli.store.atomic import check_writable
from sgcli.store.candidates import open_candidates
from sgcli.store.episodes import (
    check_episodes_request,
    check_episodes_sources,
    episodes_frames,
    read_episodes,
)
from sgcli.store.layout import CacheLayout, EpisodesKey, HeadsKey, RunLayout
from sgcli.store.sources import sources_digest

#: the files a training sample reads: depth and image, the instance masks, the grasp labels
TRAINING_FILES = ("image", "masks", "grasps")


@dataclass(frozen=True)
class TrainHeadsRequest:
    """One ``train-heads`` run."""

    dataset: Dataset
    cache: Path
    split: str = "train"  # whose episodes train the heads
    preset: str = "cpu"
    epochs: int = 10  # each head is trained to this many epochs (a checkpoint resumes)
    heads: tuple[str, ...] = HEADS
    heatmap: str = "candidate"  # or "gt": the ground-truth mask
    shots: int = 1  # of the episodes file
    seed: int = 0  # of the episodes file, and of training
    segmentator: str = "classic"
    embedder: str = "handcrafted"
    out: Path | None = None  # None: the layout's heads file
    batch_size: int | None = None
    lr: float | None = None
    device: str = "cpu"
    loss_region: str = "labelled"  # where the angle and width losses count (sgcli.grasp.train)
    validation_fraction: float = 0.1  # of the split's frames, held out for the per-epoch figures
    keep: str = "last"  # whose weights each head keeps: the last epoch's or the best held-out one's
    # FSG-Net's choices by default (docs/grasp.md): width classes, patch, maps, selection,
    # augmentation and upsampling (None: the preset's)
    width_classes: str = "fsg"
    patch: str = "fsg"
    grasp_maps: str = "all"
    selection: str = "stride"
    augmentation: str = "fsg"
    upsample: str | None = None
    lr_schedule: str | None = None  # None: the preset's (cpu: cosine, paper: constant)
    force: bool = False  # train afresh over an existing checkpoint instead of resuming it
    depth_fill: str = "inpaint"  # how missing depth enters the heads (sgcli.grasp.targets.DEPTH_FILLS)

    def __post_init__(self) -> None:
        check_number("--epochs", self.epochs, minimum=1, integer=True)
        check_number("--batch-size", self.batch_size, minimum=1, integer=True)
        check_number("--lr", self.lr, above=0)
        check_number("--shots", self.shots, minimum=1, integer=True)
        check_number("--validation-fraction", self.validation_fraction, minimum=0, below=1)
        if not self.heads:
            raise ConfigError(f"--heads: name at least one of {', '.join(HEADS)}")
        check_writable(self.heads_path, "--out" if self.out is not None else "--cache")

    @property
    def run(self) -> RunLayout:
        return CacheLayout.of(self.cache, self.dataset).run(self.segmentator, self.embedder)

    @property
    def episodes_key(self) -> EpisodesKey:
        mode = self.dataset.episode_protocol(self.split).support_mode
        return EpisodesKey(self.split, None, self.shots, self.seed, mode)

    @property
    def heads_path(self) -> Path:
        if self.out is not None:
            return Path(self.out)
        return self.run.heads(HeadsKey(self.preset, self.heatmap, self.split, self.shots, self.seed))


@dataclass
class TrainHeadsSummary:
    path: Path
    samples: int
    checkpoint: HeadsCheckpoint


def run_train_heads(
    request: TrainHeadsRequest, progress: TrainProgress | None = None, epoch_report: EpochReport | None = None
) -> TrainHeadsSummary:
    """Train (or resume) the request's heads; the checkpoint is written after every epoch."""
    dataset, run = request.dataset, request.run
    episodes_path = run.episodes(request.episodes_key)
    results = read_episodes(episodes_path)
    if results.attrs.get("dataset") != dataset.name:
        raise SgcliError(
            f"{episodes_path}: episodes of {results.attrs.get('dataset')!r}, not {dataset.name}; pass the right --cache"
        )
    check_episodes_request(episodes_path, results, request.episodes_key, dataset.split_definition(request.split))
    index = build_index(dataset, dataset.frame_refs(request.split), request.cache)
    samples = samples_from_episodes(results, request.heatmap, index)
    out = request.heads_path
    sources = dataset.sources(IMAGE_FILES)
    with open_candidates(run.candidates, sources, sorted(episodes_frames(results.episodes))) as candidates:
        check_episodes_sources(episodes_path, results, candidates.table)
        checkpoint = train_heads(
            dataset, samples, candidates, out, request.preset, request.epochs, request.heads,
            request.heatmap, request.device, request.seed, request.batch_size, request.lr, progress,
            bins=Bins.for_widths(dataset.grasp_width_range, request.width_classes), dataset_name=dataset.name,
            loss_region=request.loss_region, validation_fraction=request.validation_fraction, keep=request.keep,
            epoch_report=epoch_report, rules=TargetRules(request.patch, request.grasp_maps, request.selection),
            augmentation=request.augmentation, upsample=request.upsample, lr_schedule=request.lr_schedule,
            trained_on=training_record(request, results, samples, episodes_path), force=request.force,
            depth_fill=request.depth_fill,
        )  # fmt: skip
    return TrainHeadsSummary(out, len(samples), checkpoint)


def training_record(request: TrainHeadsRequest, results, samples, episodes_path: Path) -> dict:
    """What the heads are trained on, as the checkpoint records it and a resume must match:
    ``trained_on`` (root and the first frames' fingerprint, what ``grasp`` compares), the
    dataset, the content digest of every training frame's image, mask and grasp files
    (``data``), and the episodes file's identity (its split, shots, seed, split definition and
    the candidates it was scored from)."""
    dataset = request.dataset
    keys = sorted({s.key for s in samples})
    record = trained_on(dataset.sources(IMAGE_FILES), keys)
    attrs = results.attrs
    record["dataset"] = dataset.name
    record["data"] = sources_digest(keys, dataset.sources(TRAINING_FILES).content)
    record["episodes"] = {
        "file": episodes_path.name,
        "split": str(attrs.get("split", "")),
        "shots": int(attrs.get("shots", 0)),
        "seed": int(attrs.get("seed", 0)),
        "split_definition": str(attrs.get("split_definition", "")),
        "sources": str(attrs.get("sources", "")),
    }
    return record


def samples_from_episodes(episodes, heatmap: str, index) -> list[Sample]:
    """Training samples of an episodes file; refuses a split whose target classes have no grasps.

    Args:
        episodes: ``EpisodeResults`` of the train split.
        heatmap: ``candidate`` (the chosen candidate's cached heatmap) or ``gt``.
        index: the split's ``InstanceIndex`` (grasp counts per instance).
    """
    grasps = {}
    for f, c, g in zip(index.frame_row, index.class_id, index.n_grasps):
        key = (index.keys[f], int(c))
        grasps[key] = grasps.get(key, 0) + int(g)
    samples = []
    for e, row in zip(episodes.episodes, episodes.chosen_row):
        if heatmap == "candidate" and row < 0:
            continue  # the classifier had nothing to choose: no heatmap to learn from
        samples.append(Sample(e.query, e.class_id, int(row) if heatmap == "candidate" else -1))
    if not samples:
        raise DataError("no training sample: no episode of the split has a chosen candidate")
    if sum(grasps.get((s.key, s.class_id), 0) for s in samples) == 0:
        raise DataError(
            "the training split has no grasps on its target objects (GraspNet rect labels missing?); "
            "download them or train on another split"
        )
    return samples
