"""The ``score`` stage: embed candidates and supports once, then rank every episode.

1. Candidate masks come from the candidates file of ``propose``; support masks
   are the ground-truth instance masks. Each frame of the split is embedded
   once (its candidates and its instances) into the embedding caches
   (``sgcli.store.embeddings``), resumable like every cache.
2. Episodes are sampled (``sgcli.datasets.episodes``) and ranked with the
   cached features only: the prototype of the k supports against the query's
   candidates, a matrix product per episode. A second run with other
   episodes, shots or seeds runs no forward pass.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sgcli.datasets.base import Dataset
from sgcli.datasets.episodes import split_episodes
from sgcli.errors import ConfigError, DataError, SgcliError
from sgcli.fewshot.base import Embedder
from sgcli.fewshot.crops import CropConfig, masked_crops
from sgcli.fewshot.ranking import TOP_K, prototype, rank
from sgcli.store.candidates import CandidateStore, candidates_path
from sgcli.store.embeddings import EmbeddingStore, EmbeddingWriter
from sgcli.store.episodes import episodes_name, write_episodes
from sgcli.structures import rle as rle_utils
from sgcli.structures.episodes import EpisodeResults

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class ScorePaths:
    """Where the score stage of one (dataset, segmentator, embedder) keeps its files."""

    candidates: Path
    embeddings: Path
    supports: Path
    folder: Path

    @classmethod
    def of(cls, cache_dir: Path, dataset: Dataset, segmentator: str, embedder: str) -> ScorePaths:
        camera = getattr(dataset, "camera", None)
        base = Path(cache_dir) / (dataset.name if camera is None else f"{dataset.name}-{camera}")
        folder = base / f"{segmentator}+{embedder}"
        return cls(
            candidates=candidates_path(cache_dir, dataset.name, camera, segmentator),
            embeddings=folder / "embeddings.h5",
            supports=base / f"supports-{embedder}.h5",
            folder=folder,
        )


@dataclass
class ScoreSummary:
    episodes_path: Path
    episodes: int
    frames_embedded: int  # frames whose crops went through the embedder in this run
    crops_embedded: int  # forward-pass inputs this run
    embed_seconds: float
    rank_seconds: float
    chosen_rate: float  # episodes with a candidate to choose


def open_candidates(path: Path) -> CandidateStore:
    try:
        store = CandidateStore(path)
    except SgcliError as exc:
        raise SgcliError(f"{exc}; `sgcli propose` writes it") from None
    if not store.complete:
        store.close()
        raise SgcliError(f"{path}: incomplete candidates file; rerun `sgcli propose` to finish it")
    return store


def embed_split(
    dataset: Dataset,
    keys: list[str],
    candidates: CandidateStore,
    embedder: Embedder,
    crop_config: CropConfig,
    paths: ScorePaths,
    force: bool = False,
    progress: Progress | None = None,
) -> tuple[int, int]:
    """Embed the candidates and instances of ``keys`` not cached yet.

    Returns:
        (frames embedded, crops embedded) by this call.
    """
    base_config = {"embedder": embedder.config(), "crops": crop_config.to_json(), "dataset": dataset.name}
    writer = EmbeddingWriter(
        paths.embeddings,
        paths.supports,
        dataset.name,
        embedder.name,
        embedder.dim,
        {**base_config, "candidates_hash": candidates.attrs.get("config_hash")},
        base_config,
        force,
    )
    frames = crops = 0
    try:
        candidate_done, support_done = writer.done()
        for i, key in enumerate(keys):
            need_candidates, need_supports = key not in candidate_done, key not in support_done
            if need_candidates or need_supports:
                frame = dataset.load(key)
                masks, n_candidates = [], 0
                if need_candidates:
                    rles = candidates.rles(key)
                    if rles:
                        masks.extend(rle_utils.decode(rles))
                    n_candidates = len(rles)
                instance_ids = sorted(i for i in frame.instance_classes if frame.instance_mask(i).any())
                if need_supports:
                    masks.extend(frame.instance_mask(j) for j in instance_ids)
                features = _embed(embedder, frame.rgb, masks, crop_config)
                if need_candidates:
                    writer.append_candidates(key, features[:n_candidates])
                if need_supports:
                    writer.append_supports(key, instance_ids, features[n_candidates:])
                frames += 1
                crops += len(masks)
            if progress is not None:
                progress(i + 1, len(keys))
    except BaseException:
        writer.close()
        raise
    writer.finish()
    return frames, crops


def _embed(embedder: Embedder, rgb: np.ndarray, masks: list[np.ndarray], crop_config: CropConfig) -> np.ndarray:
    if not masks:
        return np.zeros((0, embedder.dim), np.float32)
    crops, crop_masks = masked_crops(rgb, np.stack(masks), embedder.input_size, crop_config)
    return embedder.embed(crops, crop_masks)


def cached_features(embeddings: EmbeddingStore):
    """Features of an episode from the caches: (k, D) supports and (n, D) query candidates."""

    def features(episode):
        try:
            supports = np.stack([embeddings.support(s.key, s.instance_id) for s in episode.supports])
            return supports, embeddings.candidates_of(episode.query)
        except KeyError as exc:
            raise SgcliError(f"{exc.args[0]}: not in the embedding cache; rerun `sgcli score` without --limit") from None

    return features


def finetuned_features(
    dataset: Dataset, candidates: CandidateStore, embedder: Embedder, crop_config: CropConfig, finetune, seed: int
):
    """Features of an episode from a copy of the ViT fine-tuned on its supports (no cache)."""
    from sgcli.fewshot.finetune import finetuned

    size = embedder.input_size

    def features(episode):
        support_crops, negative_crops = [], []
        for s in episode.supports:
            frame = dataset.load(s.key)
            crops, _ = masked_crops(frame.rgb, frame.instance_mask(s.instance_id)[None], size, crop_config)
            support_crops.append(crops[0])
            others = [i for i in sorted(frame.instance_classes) if i != s.instance_id and frame.instance_mask(i).any()]
            if others:
                negative_crops.extend(masked_crops(frame.rgb, np.stack([frame.instance_mask(i) for i in others]), size, crop_config)[0])
        tuned, _ = finetuned(embedder, np.stack(support_crops), np.asarray(negative_crops), finetune, seed)
        query = dataset.load(episode.query)
        rles = candidates.rles(episode.query)
        masks = list(rle_utils.decode(rles)) if rles else []
        return tuned.embed(np.stack(support_crops), np.ones((len(support_crops), size, size), bool)), _embed(
            tuned, query.rgb, masks, crop_config
        )

    return features


def rank_episodes(episodes, candidates: CandidateStore, features_of, threshold: float | None) -> EpisodeResults:
    """The classifier's choice for every episode; ``features_of(episode)`` gives (supports, candidates)."""
    n = len(episodes)
    chosen_row = np.full(n, -1, np.int64)
    similarity = np.full(n, np.nan, np.float32)
    top_rows = np.full((n, TOP_K), -1, np.int64)
    top_sim = np.full((n, TOP_K), np.nan, np.float32)
    n_candidates = np.zeros(n, np.int32)
    above_start, above_rows = [0], []
    for i, episode in enumerate(episodes):
        supports, features = features_of(episode)
        first_row = candidates.rows_of(episode.query).start
        result = rank(features, prototype(supports), threshold)
        n_candidates[i] = len(features)
        if result.chosen >= 0:
            chosen_row[i] = first_row + result.chosen
            similarity[i] = result.similarity
        valid = result.top >= 0
        top_rows[i, valid] = first_row + result.top[valid]
        top_sim[i] = result.top_similarity
        above_rows.extend((first_row + result.above).tolist())
        above_start.append(len(above_rows))
    return EpisodeResults(
        list(episodes),
        n_candidates,
        chosen_row,
        similarity,
        top_rows,
        top_sim,
        np.asarray(above_start, np.int64),
        np.asarray(above_rows, np.int64),
        attrs={},
    )


def run_score(
    dataset: Dataset,
    split: str,
    fold: int | None,
    shots: int,
    n_episodes: int | None,
    seed: int,
    cache_dir: Path,
    segmentator: str,
    embedder: Embedder,
    crop_config: CropConfig = CropConfig(),
    support_mode: str | None = None,
    min_area: float | None = None,
    threshold: float | None = None,
    force: bool = False,
    progress: Progress | None = None,
    finetune=None,
) -> ScoreSummary:
    """Embed the split (cached) and write the episodes file with the classifier's choices."""
    if finetune is not None and finetune.steps > 0 and not hasattr(embedder, "model"):
        raise ConfigError(f"--finetune-steps needs a ViT scorer (pmf or dino), not {embedder.name}")
    paths = ScorePaths.of(cache_dir, dataset, segmentator, embedder.name)
    with open_candidates(paths.candidates) as candidates:
        episodes = split_episodes(
            dataset, split, fold, shots, n_episodes, seed, cache_dir, support_mode, min_area
        )
        keys = [r.key for r in dataset.frame_refs(split, fold)]
        missing = [k for k in {e.query for e in episodes} if k not in candidates.table.position]
        if missing:
            raise DataError(
                f"{paths.candidates}: no candidates for {len(missing)} query frame(s) of split {split!r} "
                f"(e.g. {sorted(missing)[0]}); run `sgcli propose` on that split"
            )
        keys = [k for k in keys if k in candidates.table.position]
        start = time.perf_counter()
        frames, crops = embed_split(dataset, keys, candidates, embedder, crop_config, paths, force, progress)
        embed_seconds = time.perf_counter() - start
        start = time.perf_counter()
        embeddings = EmbeddingStore(paths.embeddings, paths.supports)
        if finetune is not None and finetune.steps > 0:
            features_of = finetuned_features(dataset, candidates, embedder, crop_config, finetune, seed)
        else:
            features_of = cached_features(embeddings)
        results = rank_episodes(episodes, candidates, features_of, threshold)
        rank_seconds = time.perf_counter() - start
        protocol = dataset.episode_protocol(split)
        results.attrs = {
            "dataset": dataset.name,
            "camera": getattr(dataset, "camera", None) or "",
            "split": split,
            "fold": -1 if fold is None else fold,
            "shots": shots,
            "seed": seed,
            "support_mode": support_mode or protocol.support_mode,
            "min_area": protocol.min_area if min_area is None else min_area,
            "segmentator": segmentator,
            "embedder": embedder.name,
            "threshold": math.nan if threshold is None else threshold,
            "candidates_hash": candidates.attrs.get("config_hash", ""),
            "embeddings_hash": embeddings.candidate_attrs.get("config_hash", ""),
            "finetune": json.dumps(finetune.to_json() if finetune is not None else {"steps": 0}),
        }
    name = episodes_name(split, fold, shots, seed, support_mode or protocol.support_mode)
    if finetune is not None and finetune.steps > 0:
        name = name.replace(".h5", f"-ft{finetune.steps}.h5")
    path = paths.folder / name
    write_episodes(path, results)
    chosen = float(np.mean(results.chosen_row >= 0)) if len(episodes) else 0.0
    return ScoreSummary(path, len(episodes), frames, crops, embed_seconds, rank_seconds, chosen)


def run_calibration(
    dataset: Dataset,
    split: str,
    fold: int | None,
    shots: int,
    n_episodes: int | None,
    seed: int,
    cache_dir: Path,
    segmentator: str,
    embedder: Embedder,
    crop_config: CropConfig = CropConfig(),
    support_mode: str | None = None,
    min_area: float | None = None,
    force: bool = False,
    progress: Progress | None = None,
):
    """Pick the multi-instance threshold on episodes of ``split`` (``sgcli.fewshot.calibrate``)."""
    from sgcli.datasets.index import build_index
    from sgcli.fewshot.calibrate import best_similarity, calibrate, negative_episodes

    paths = ScorePaths.of(cache_dir, dataset, segmentator, embedder.name)
    with open_candidates(paths.candidates) as candidates:
        positives = split_episodes(dataset, split, fold, shots, n_episodes, seed, cache_dir, support_mode, min_area)
        refs = [r for r in dataset.frame_refs(split, fold) if r.key in candidates.table.position]
        embed_split(dataset, [r.key for r in refs], candidates, embedder, crop_config, paths, force, progress)
    embeddings = EmbeddingStore(paths.embeddings, paths.supports)
    negatives = negative_episodes(positives, build_index(dataset, refs, cache_dir), seed)
    return calibrate(best_similarity(positives, embeddings), best_similarity(negatives, embeddings))
