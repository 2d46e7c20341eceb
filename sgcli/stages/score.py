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
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sgcli.datasets.base import IMAGE_FILES, SUPPORT_FILES, Dataset
from sgcli.datasets.episodes import EpisodeDraw, draw_split_episodes, negative_episodes
from sgcli.datasets.index import build_index
from sgcli.errors import ConfigError, DataError, SgcliError, check_number
from sgcli.fewshot.base import Embedder, l2_normalise
from sgcli.fewshot.calibrate import Calibration, best_similarity, calibrate
from sgcli.fewshot.crops import CropConfig, masked_crops
from sgcli.fewshot.finetune import FinetuneConfig
from sgcli.fewshot.ranking import TOP_K, check_hubness, prototype, rank
from sgcli.store.candidates import CandidateStore, open_candidates
from sgcli.store.embeddings import EmbeddingStore, EmbeddingWriter
from sgcli.store.episodes import (
    check_episodes_fit,
    episodes_frames,
    frames_sources,
    write_episode_chunks,
)
from sgcli.store.layout import CacheLayout, EpisodesKey, RunLayout
from sgcli.structures import rle as rle_utils
from sgcli.structures.episodes import EpisodeResults
from sgcli.structures.progress import Progress

#: episodes drawn, ranked and written at a time by ``run_score`` (docs/score.md: memory)
EPISODE_CHUNK = 4096


@dataclass(frozen=True)
class ScoreRequest:
    """One ``score`` run: the episodes of a split, ranked by an embedder over a segmentator's candidates."""

    dataset: Dataset
    embedder: Embedder
    cache: Path
    split: str
    fold: int | None = None
    shots: int = 1
    episodes: int | None = None  # None: every pair of an enumerated protocol
    seed: int = 0
    segmentator: str = "classic"  # whose candidates
    crop_config: CropConfig = CropConfig()
    support_mode: str | None = None  # None: the split's protocol
    min_area: float | None = None  # None: the split's protocol
    threshold: float | None = None  # multi-instance: keep every candidate at or above it
    force: bool = False
    finetune: FinetuneConfig = FinetuneConfig(steps=0)
    hubness: str = "none"  # hubness reduction of the ranking (sgcli.fewshot.ranking.HUBNESS)
    #: episodes drawn, ranked and written at a time (memory, not results: any size writes the same file)
    chunk_size: int = EPISODE_CHUNK

    def __post_init__(self) -> None:
        check_number("--shots", self.shots, minimum=1, integer=True)
        check_number("--episodes", self.episodes, minimum=1, integer=True)
        check_number("--min-area", self.min_area, minimum=0, below=1)
        check_number("--threshold", self.threshold, minimum=-1, maximum=1)  # a cosine similarity
        check_number("--crop-margin", self.crop_config.margin, minimum=0)
        check_hubness(self.hubness)
        check_number("--finetune-steps", self.finetune.steps, minimum=0, integer=True)
        check_number("chunk_size", self.chunk_size, minimum=1, integer=True)
        if self.finetune.steps:
            check_number("--finetune-lr", self.finetune.lr, above=0)

    @property
    def run(self) -> RunLayout:
        return CacheLayout.of(self.cache, self.dataset).run(self.segmentator, self.embedder.name)

    @property
    def mode(self) -> str:
        return self.support_mode or self.dataset.episode_protocol(self.split).support_mode

    @property
    def key(self) -> EpisodesKey:
        return EpisodesKey(self.split, self.fold, self.shots, self.seed, self.mode, self.finetune.steps)

    def sample(self, progress: Progress | None = None):
        return list(self.draw(progress))

    def draw(self, progress: Progress | None = None) -> EpisodeDraw:
        """The request's episodes, drawn lazily (``sgcli.datasets.episodes.EpisodeDraw``)."""
        return draw_split_episodes(
            self.dataset, self.split, self.fold, self.shots, self.episodes, self.seed, self.cache,
            self.support_mode, self.min_area, progress,
        )  # fmt: skip


@dataclass
class ScoreSummary:
    episodes_path: Path
    episodes: int
    frames_embedded: int  # frames whose crops went through the embedder in this run
    crops_embedded: int  # forward-pass inputs this run
    embed_seconds: float
    rank_seconds: float
    chosen_rate: float  # episodes with a candidate to choose


def embed_split(
    dataset: Dataset,
    keys: list[str],
    candidates: CandidateStore,
    embedder: Embedder,
    crop_config: CropConfig,
    paths: RunLayout,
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
        paths.support_embeddings,
        dataset.name,
        embedder.name,
        embedder.dim,
        {**base_config, "candidates_hash": candidates.attrs.get("config_hash")},
        base_config,
        force,
        sources=dataset.sources(IMAGE_FILES),
        support_sources=dataset.sources(SUPPORT_FILES),
    )
    frames = crops = 0
    try:
        candidate_done, support_done = writer.done()
        # progress counts this run's work only (no bar for frames embedded before)
        todo = sum(k not in candidate_done or k not in support_done for k in keys)
        for key in keys:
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
                features = _embed(embedder, frame.rgb, masks, crop_config, raw=True)
                if need_candidates:
                    writer.append_candidates(key, l2_normalise(features[:n_candidates]))
                if need_supports:
                    writer.append_supports(key, instance_ids, features[n_candidates:])
                frames += 1
                crops += len(masks)
                if progress is not None:
                    progress(frames, todo)
    except BaseException as exc:
        writer.close(flush=not isinstance(exc, SgcliError))  # as in propose: a bad input keeps no buffer
        raise
    writer.finish()
    return frames, crops


def _embed(
    embedder: Embedder, rgb: np.ndarray, masks: list[np.ndarray], crop_config: CropConfig, raw: bool = False
) -> np.ndarray:
    """Unit features of the masked crops (``raw``: before the L2 norm, what a prototype averages)."""
    if not masks:
        return np.zeros((0, embedder.dim), np.float32)
    crops, crop_masks = masked_crops(rgb, np.stack(masks), embedder.input_size, crop_config)
    return (embedder.embed_raw if raw else embedder.embed)(crops, crop_masks)


def cached_features(embeddings: EmbeddingStore):
    """Features of an episode from the caches: (k, D) supports and (n, D) query candidates."""

    def features(episode):
        try:
            supports = np.stack([embeddings.support(s.key, s.instance_id) for s in episode.supports])
            return supports, embeddings.candidates_of(episode.query)
        except KeyError as exc:
            raise SgcliError(f"{exc.args[0]}: not in the embedding cache; rerun `sgcli score` on this split (with --force if the cache is stale)") from None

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
        return tuned.embed_raw(np.stack(support_crops), np.ones((len(support_crops), size, size), bool)), _embed(
            tuned, query.rgb, masks, crop_config
        )

    return features


def rank_episodes(
    episodes, candidates: CandidateStore, features_of, threshold: float | None, hubness: str = "none"
) -> EpisodeResults:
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
        result = rank(features, prototype(supports), threshold, hubness)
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


def check_score(request: ScoreRequest) -> None:
    """What ``run_score`` needs, checked before any work (``score`` checks every run of a call
    first): the names, the embedder, and candidates of the split's frames from its current files."""
    dataset = request.dataset
    _check_request(request)
    keys = [r.key for r in dataset.frame_refs(request.split, request.fold)]
    with open_candidates(request.run.candidates, dataset.sources(IMAGE_FILES), keys) as candidates:
        _check_queries(request, request.draw(), candidates)


def _check_request(request: ScoreRequest) -> None:
    if request.finetune.steps > 0 and not request.embedder.finetunable:
        raise ConfigError(f"--finetune-steps needs a ViT embedder (pmf or dino), not {request.embedder.name}")
    key = request.key  # validates the names
    if request.episodes is not None:
        check_episodes_fit(request.run.episodes(key), request.episodes, request.shots, TOP_K)


def _check_queries(request: ScoreRequest, draw, candidates) -> None:
    missing = [k for k in draw.queries() if k not in candidates.table.position]
    if missing:
        raise DataError(
            f"{request.run.candidates}: no candidates for {len(missing)} query frame(s) of split {request.split!r} "
            f"(e.g. {sorted(missing)[0]}); run `sgcli propose` on that split"
        )


def run_score(request: ScoreRequest, progress: Progress | None = None) -> ScoreSummary:
    """Embed the split (cached) and write the episodes file with the classifier's choices."""
    dataset, embedder, finetune = request.dataset, request.embedder, request.finetune
    _check_request(request)  # before any work
    key = request.key
    paths = request.run
    keys = [r.key for r in dataset.frame_refs(request.split, request.fold)]
    path = paths.episodes(key)
    with open_candidates(paths.candidates, dataset.sources(IMAGE_FILES), keys) as candidates:
        draw = request.draw()
        _check_queries(request, draw, candidates)
        keys = [k for k in keys if k in candidates.table.position]
        start = time.perf_counter()
        frames, crops = embed_split(
            dataset, keys, candidates, embedder, request.crop_config, paths, request.force, progress
        )
        embed_seconds = time.perf_counter() - start
        start = time.perf_counter()
        embeddings = EmbeddingStore(
            paths.embeddings, paths.support_embeddings, dataset.sources(IMAGE_FILES), dataset.sources(SUPPORT_FILES)
        )
        if finetune.steps > 0:
            features_of = finetuned_features(
                dataset, candidates, embedder, request.crop_config, finetune, request.seed
            )
        else:
            features_of = cached_features(embeddings)
        protocol = dataset.episode_protocol(request.split)
        split_definition = dataset.split_definition(request.split, request.fold)
        named: set[str] = set()  # every frame the episodes name, for their ``sources``
        chosen = 0

        def ranked_chunks():
            # Episodes are drawn, ranked and written EPISODE_CHUNK at a time: memory stays bounded
            # whatever -n is, and the file holds what ranking them all at once would give.
            nonlocal chosen
            for episodes in draw.chunks(request.chunk_size):
                results = rank_episodes(episodes, candidates, features_of, request.threshold, request.hubness)
                named.update(episodes_frames(episodes))
                chosen += int(np.sum(results.chosen_row >= 0))
                yield results

        def attrs() -> dict:
            return {
                "dataset": dataset.name,
                "camera": dataset.camera or "",
                "split": request.split,
                "fold": -1 if request.fold is None else request.fold,
                "shots": request.shots,
                "seed": request.seed,
                "support_mode": key.support_mode,
                "min_area": protocol.min_area if request.min_area is None else request.min_area,
                "segmentator": request.segmentator,
                "embedder": embedder.name,
                "threshold": math.nan if request.threshold is None else request.threshold,
                "hubness": request.hubness,
                "candidates_hash": candidates.attrs.get("config_hash", ""),
                "embeddings_hash": embeddings.candidate_attrs.get("config_hash", ""),
                "finetune": json.dumps(finetune.to_json()),
                "labels": json.dumps(dataset.labels_config(), sort_keys=True),
                "sources": frames_sources(named, candidates.table),
                "split_definition": json.dumps(split_definition, sort_keys=True),
            }

        write_episode_chunks(path, len(draw), request.shots, TOP_K, ranked_chunks(), attrs)
        rank_seconds = time.perf_counter() - start
    rate = chosen / len(draw) if len(draw) else 0.0
    return ScoreSummary(path, len(draw), frames, crops, embed_seconds, rank_seconds, rate)


def run_calibration(request: ScoreRequest, progress: Progress | None = None) -> Calibration:
    """Pick the multi-instance threshold on episodes of the request's split (``sgcli.fewshot.calibrate``)."""
    dataset, paths = request.dataset, request.run
    keys = [r.key for r in dataset.frame_refs(request.split, request.fold)]
    with open_candidates(paths.candidates, dataset.sources(IMAGE_FILES), keys) as candidates:
        positives = request.sample()
        refs = [r for r in dataset.frame_refs(request.split, request.fold) if r.key in candidates.table.position]
        embed_split(
            dataset, [r.key for r in refs], candidates, request.embedder, request.crop_config, paths,
            request.force, progress,
        )  # fmt: skip
    embeddings = EmbeddingStore(paths.embeddings, paths.support_embeddings)
    negatives = negative_episodes(positives, build_index(dataset, refs, request.cache), request.seed)
    return calibrate(best_similarity(positives, embeddings), best_similarity(negatives, embeddings))
