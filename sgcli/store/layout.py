"""The cache layout: the one place that names every file of the cache, and parses names back.

A cache folder holds, for each dataset (and GraspNet camera)::

    <cache>/index/<dataset>[-<camera>][+<labels tag>].h5      instance index
    <cache>/<dataset>[-<camera>]/candidates-<seg>.h5          propose (or .shard-K-of-N.h5)
    <cache>/<dataset>[-<camera>]/supports-<emb>.h5            support embeddings
    <cache>/<dataset>[-<camera>]/<seg>+<emb>/embeddings.h5    candidate embeddings
    <cache>/<dataset>[-<camera>]/<seg>+<emb>/episodes-<episodes tag>.h5
    <cache>/<dataset>[-<camera>]/<seg>+<emb>/heads-<preset>[-gt][-<split>][-<k>shot][-s<seed>].pt
    <cache>/<dataset>[-<camera>]/<seg>+<emb>/results/         evaluate (see below)

The labels tag names reading options that change the grasp counts of the
index (the reader's ``index_tag``: OCID's ``grasps_mask`` for
``--grasp-assignment mask``), left out at the reader's default; the other
files do not depend on them (the episodes' attrs record them).

The episodes tag is ``<split>[-f<fold>]-<k>shot-s<seed>[-same-image][-ft<N>]``:
the support mode appears when it is not ``other-image`` and the fine-tuning
steps when there are any, so the names of earlier caches stay valid. The
results folder of ``evaluate`` holds, per episodes file and evaluation
settings (heads, IoU mode), an *evaluation tag*
``<episodes tag>[+<heads stem>][+raster|+raster-clip]``:

    results/episodes-<evaluation tag>.jsonl    per-episode rows
    results/coco-<episodes tag>[+skipped-drop]/coco_gt.json, coco_results.json
    results/results-<split>[-same-image][-ft<N>]-s<seed>[+<heads stem>][+raster|+raster-clip][+miou-seen][+skipped-drop].json / .md

and an HTML report goes where the user says. Optional parts are left out at
their defaults so that ``make demo``'s files keep short names. Split names
hold letters, digits, ``_`` and ``-`` and must not end in a part the names
use for another setting (``f<N>``, ``<N>shot``, ``s<N>``, ``ft<N>``, ``gt``,
a support mode), so that no two settings give one name:
:func:`check_split_name` says so in one line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

from sgcli.errors import ConfigError, SgcliError
from sgcli.store.ragged import shard_path
from sgcli.structures.episodes import DEFAULT_SUPPORT_MODE, SUPPORT_MODES

_NAME = re.compile(r"^[A-Za-z0-9_]+(?:-[A-Za-z0-9_]+)*$")
# endings that the file names use for folds, shots, seeds, fine-tuning, support mode and heatmaps
_RESERVED_END = re.compile(r"(?:^|-)(?:f\d+|\d+shot|s\d+|ft\d+|gt|same-image|other-image)$")
_EPISODES = re.compile(
    r"^(?P<split>[A-Za-z0-9_-]+?)(?:-f(?P<fold>\d+))?-(?P<shots>\d+)shot-s(?P<seed>\d+)"
    r"(?:-(?P<mode>same-image))?(?:-ft(?P<ft>\d+))?$"
)


def check_split_name(split: str) -> str:
    if not _NAME.match(split) or _RESERVED_END.search(split):
        raise ConfigError(
            f"split name {split!r}: use letters, digits, '_' and '-', not ending in f<N>, <N>shot, "
            "s<N>, ft<N>, gt or a support mode (cache file names are made from it); rename it in the split file"
        )
    return split


def check_component(what: str, name: str) -> str:
    """A segmentator, embedder or heads name as it goes into a file name."""
    if not _NAME.match(name):
        raise ConfigError(f"{what} name {name!r}: use letters, digits, '_' and '-' only")
    return name


@dataclass(frozen=True)
class EpisodesKey:
    """The settings that tell one episodes file from another."""

    split: str
    fold: int | None
    shots: int
    seed: int
    support_mode: str = DEFAULT_SUPPORT_MODE
    finetune_steps: int = 0

    def __post_init__(self) -> None:
        check_split_name(self.split)
        if self.support_mode not in SUPPORT_MODES:
            raise ConfigError(
                f"support mode {self.support_mode!r}: choose {' or '.join(SUPPORT_MODES)}"
            )
        for option, value, least in (
            ("--shots", self.shots, 1), ("--seed", self.seed, 0), ("--finetune-steps", self.finetune_steps, 0),
            ("--fold", self.fold or 0, 0),
        ):  # fmt: skip
            if value < least:
                raise ConfigError(f"{option} {value}: must be an integer >= {least}")

    @property
    def tag(self) -> str:
        fold = "" if self.fold is None else f"-f{self.fold}"
        mode = "" if self.support_mode == DEFAULT_SUPPORT_MODE else f"-{self.support_mode}"
        ft = f"-ft{self.finetune_steps}" if self.finetune_steps else ""
        return f"{self.split}{fold}-{self.shots}shot-s{self.seed}{mode}{ft}"

    @classmethod
    def parse_tag(cls, tag: str) -> EpisodesKey:
        m = _EPISODES.match(tag)
        if m is None:
            raise SgcliError(f"{tag!r}: not an episodes tag (<split>[-f<fold>]-<k>shot-s<seed>...)")
        return cls(
            split=m["split"],
            fold=None if m["fold"] is None else int(m["fold"]),
            shots=int(m["shots"]),
            seed=int(m["seed"]),
            support_mode=m["mode"] or DEFAULT_SUPPORT_MODE,
            finetune_steps=int(m["ft"] or 0),
        )


#: ``evaluate``'s IoU modes other than the default ``exact`` (``sgcli.geometry.matching.IOU_MODES``).
_RASTER_MODES = ("raster", "raster-clip")


@dataclass(frozen=True)
class EvaluationKey:
    """An episodes file evaluated with given heads (their file's stem, or None) and IoU mode."""

    episodes: EpisodesKey
    heads: str | None = None
    iou_mode: str = "exact"

    def __post_init__(self) -> None:
        if self.heads is not None:
            check_component("heads", self.heads)
        if self.iou_mode not in ("exact", *_RASTER_MODES):
            raise ConfigError(f"IoU mode {self.iou_mode!r}: choose exact, raster or raster-clip")

    @property
    def suffix(self) -> str:
        heads = "" if self.heads is None else f"+{self.heads}"
        return heads + ("" if self.iou_mode == "exact" else f"+{self.iou_mode}")

    @property
    def tag(self) -> str:
        return self.episodes.tag + self.suffix

    @classmethod
    def parse_tag(cls, tag: str) -> EvaluationKey:
        episodes, *rest = tag.split("+")
        iou_mode = "exact"
        if rest and rest[-1] in _RASTER_MODES:
            iou_mode = rest.pop()
        if len(rest) > 1:
            raise SgcliError(f"{tag!r}: not an evaluation tag (<episodes tag>[+<heads>][+raster[-clip]])")
        return cls(EpisodesKey.parse_tag(episodes), rest[0] if rest else None, iou_mode)


@dataclass(frozen=True)
class HeadsKey:
    """The settings that tell one heads checkpoint from another."""

    preset: str
    heatmap: str = "candidate"
    split: str = "train"
    shots: int = 1
    seed: int = 0

    def __post_init__(self) -> None:
        check_component("heads preset", self.preset)
        check_split_name(self.split)

    @property
    def stem(self) -> str:
        parts = [f"heads-{self.preset}"]
        if self.heatmap != "candidate":
            parts.append(self.heatmap)
        if self.split != "train":
            parts.append(self.split)
        if self.shots != 1:
            parts.append(f"{self.shots}shot")
        if self.seed != 0:
            parts.append(f"s{self.seed}")
        return "-".join(parts)


@dataclass(frozen=True)
class CacheLayout:
    """Every path of one dataset's cache.

    Attributes:
        root: the cache folder (``--cache``, ``SGCLI_CACHE``, ``./cache``).
        dataset: the dataset's registry name (``graspnet``, ``ocid``).
        camera: GraspNet's camera, or None for datasets with one camera.
        index_tag: the reader's labels settings when not its default (OCID's
            ``grasps_mask``), or None: names the instance index only.
    """

    root: Path
    dataset: str
    camera: str | None = None
    index_tag: str | None = None

    @classmethod
    def of(cls, root: Path, dataset) -> CacheLayout:
        """The layout of a dataset reader (anything with ``name``, ``camera`` and
        optionally ``index_tag``)."""
        tag = getattr(dataset, "index_tag", None)
        return cls(Path(root), dataset.name, dataset.camera, tag)

    @property
    def name(self) -> str:
        return self.dataset if not self.camera else f"{self.dataset}-{self.camera}"

    @property
    def folder(self) -> Path:
        return self.root / self.name

    def index(self) -> Path:
        tag = "" if not self.index_tag else f"+{check_component('index tag', self.index_tag)}"
        return self.root / "index" / f"{self.name}{tag}.h5"

    def candidates(self, segmentator: str, shard: tuple[int, int] | None = None) -> Path:
        path = self.folder / f"candidates-{check_component('segmentator', segmentator)}.h5"
        return path if shard is None else shard_path(path, *shard)

    def support_embeddings(self, embedder: str) -> Path:
        return self.folder / f"supports-{check_component('embedder', embedder)}.h5"

    def run(self, segmentator: str, embedder: str) -> RunLayout:
        """The files of one (segmentator, embedder) pair."""
        check_component("segmentator", segmentator)
        check_component("embedder", embedder)
        return RunLayout(self, segmentator, embedder)


@dataclass(frozen=True)
class RunLayout:
    """The files of one (segmentator, embedder) pair of a dataset's cache."""

    cache: CacheLayout
    segmentator: str
    embedder: str

    @property
    def folder(self) -> Path:
        return self.cache.folder / f"{self.segmentator}+{self.embedder}"

    @property
    def candidates(self) -> Path:
        return self.cache.candidates(self.segmentator)

    @property
    def embeddings(self) -> Path:
        return self.folder / "embeddings.h5"

    @property
    def support_embeddings(self) -> Path:
        return self.cache.support_embeddings(self.embedder)

    def episodes(self, key: EpisodesKey) -> Path:
        return self.folder / f"episodes-{key.tag}.h5"

    def heads(self, key: HeadsKey) -> Path:
        return self.folder / f"{key.stem}.pt"

    def results_folder(self, out: Path | None = None) -> Path:
        """Where ``evaluate`` writes (``--out``, else ``results/`` beside the episodes)."""
        return Path(out) if out is not None else self.folder / "results"

    def episode_rows(self, key: EvaluationKey, out: Path | None = None) -> Path:
        return self.results_folder(out) / f"episodes-{key.tag}.jsonl"

    def coco(self, key: EpisodesKey, out: Path | None = None, skipped_pairs: str = "miss") -> Path:
        """The folder of a run's ``coco_gt.json`` and ``coco_results.json``; skipped pairs
        dropped from the ground truth (not GSMR-CNN's misses) add ``+skipped-drop``."""
        return self.results_folder(out) / f"coco-{key.tag}{_skipped_suffix(skipped_pairs)}"

    def results(
        self,
        split: str,
        seed: int,
        support_mode: str = DEFAULT_SUPPORT_MODE,
        finetune_steps: int = 0,
        heads: str | None = None,
        iou_mode: str = "exact",
        out: Path | None = None,
        miou_classes: str = "all",
        skipped_pairs: str = "miss",
    ) -> tuple[Path, Path]:
        """The results JSON and Markdown of one ``evaluate`` call (all its folds and shots);
        ``miou_classes`` other than PFENet's ``all`` adds ``+miou-<it>``, ``skipped_pairs``
        other than GSMR-CNN's ``miss`` adds ``+skipped-<it>``."""
        probe = EvaluationKey(
            EpisodesKey(split, None, 1, seed, support_mode, finetune_steps), heads, iou_mode
        )
        mode = "" if support_mode == DEFAULT_SUPPORT_MODE else f"-{support_mode}"
        ft = f"-ft{finetune_steps}" if finetune_steps else ""
        classes = "" if miou_classes == "all" else f"+miou-{check_component('mIoU classes', miou_classes)}"
        stem = f"results-{split}{mode}{ft}-s{seed}{probe.suffix}{classes}{_skipped_suffix(skipped_pairs)}"
        folder = self.results_folder(out)
        return folder / f"{stem}.json", folder / f"{stem}.md"

    def evaluated_rows(self, key: EpisodesKey, out: Path | None = None) -> list[tuple[EvaluationKey, Path]]:
        """Per-episode files ``evaluate`` wrote for an episodes file, newest first."""
        folder = self.results_folder(out)
        found = []
        for path in folder.glob(f"episodes-{key.tag}*.jsonl"):
            try:
                evaluation = EvaluationKey.parse_tag(path.stem.removeprefix("episodes-"))
            except (SgcliError, ConfigError):
                continue
            if evaluation.episodes == key:
                found.append((evaluation, path))
        return sorted(found, key=lambda item: item[1].stat().st_mtime_ns, reverse=True)


def _skipped_suffix(skipped_pairs: str) -> str:
    if skipped_pairs == "miss":
        return ""
    return f"+skipped-{check_component('skipped pairs', skipped_pairs)}"
