"""The ``propose`` stage: segmentator + candidate filter over a dataset split, into the cache."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sgcli.datasets.base import IMAGE_FILES, Dataset
from sgcli.errors import SgcliError, check_number
from sgcli.segment.base import Segmentator
from sgcli.segment.candidate_filter import FilterConfig, filter_candidates
from sgcli.store.candidates import CandidateStore, CandidateWriter
from sgcli.store.layout import CacheLayout
from sgcli.store.ragged import shard_slice
from sgcli.store.shards import keys_in_other_shards
from sgcli.structures.progress import Progress
from sgcli.structures.proposals import heatmap_shape


@dataclass(frozen=True)
class ProposeRequest:
    """One ``propose`` run: which frames, which segmentator and filter, where to."""

    dataset: Dataset
    segmentator: Segmentator
    filter_config: FilterConfig
    cache: Path
    split: str | None = None  # None: every frame of the dataset
    fold: int | None = None
    shard: tuple[int, int] | None = None  # (K, N): the K-th of N contiguous blocks
    limit: int | None = None  # only the first N frames (before sharding)
    force: bool = False  # replace a file written with another configuration

    def __post_init__(self) -> None:
        check_number("--limit", self.limit, minimum=1, integer=True)  # 0 frames would do nothing, silently


@dataclass
class ProposeSummary:
    """What a propose run did."""

    path: Path
    frames: int  # frames the run covers (its shard)
    frames_new: int  # frames segmented by this run (the rest were already cached)
    candidates: int  # candidates written by this run
    raw_proposals: int  # proposals before the filter, this run
    seconds: float
    bytes: int
    kept_all: int = 0  # candidates of every frame the run covers, new or cached, as the file holds them
    raw_all: int = 0  # their proposals before the filter

    @property
    def frames_cached(self) -> int:
        """Frames of the run that were in the file already (reused, not segmented again)."""
        return self.frames - self.frames_new

    @property
    def seconds_per_frame(self) -> float:
        return self.seconds / self.frames_new if self.frames_new else 0.0


def propose_config(dataset: Dataset, segmentator: Segmentator, filter_config: FilterConfig) -> dict:
    """Every setting that changes the candidates file (hashed into it)."""
    return {
        "dataset": dataset.name,
        "camera": dataset.camera,
        "segmentator": segmentator.name,
        "segmentator_config": segmentator.config(),
        "filter": filter_config.to_json(),
    }


def run_propose(request: ProposeRequest, progress: Progress | None = None) -> ProposeSummary:
    """Segment and filter the request's frames (after ``limit`` and ``shard``) into the cache.

    Frames already in the file (a finished run, or the partial file of a killed
    one) are skipped, so rerunning resumes; the finished file is the same.
    """
    dataset, segmentator = request.dataset, request.segmentator
    filter_config = request.filter_config.for_segmentator(segmentator.flat_min_area)
    refs = dataset.frame_refs(request.split, request.fold)
    refs = refs[: request.limit] if request.limit is not None else list(refs)
    layout = CacheLayout.of(request.cache, dataset)
    if request.shard is not None:
        refs = refs[shard_slice(len(refs), *request.shard)]
    shape_ref = refs[:1]
    if request.shard is not None:
        # frames another shard got from an earlier, overlapping split: an unsharded file skips them too
        elsewhere = keys_in_other_shards(layout.candidates(segmentator.name), *request.shard)
        refs = [r for r in refs if r.key not in elsewhere]
    path = layout.candidates(segmentator.name, request.shard)
    start = time.perf_counter()
    first = dataset.load(shape_ref[0].key) if shape_ref else None  # the frame size of every heatmap
    shape = heatmap_shape(first.height, first.width) if first is not None else (1, 1)
    writer = CandidateWriter(
        path,
        dataset.name,
        dataset.camera,
        segmentator.name,
        propose_config(dataset, segmentator, filter_config),
        shape,
        request.force,
        sources=dataset.sources(IMAGE_FILES),
    )
    new = candidates = raw = 0
    try:
        done = set(writer.done_keys())
        todo = sum(ref.key not in done for ref in refs)  # progress counts this run's work only
        for ref in refs:
            if ref.key not in done:
                frame = first if ref.key == shape_ref[0].key else dataset.load(ref.key)
                proposals = segmentator.propose(frame)
                result = filter_candidates(proposals, filter_config, frame.depth, frame.intrinsics)
                kept = proposals.select(result.keep)
                writer.append(ref.key, kept, len(proposals), result.plane_rle)
                new += 1
                candidates += len(kept)
                raw += len(proposals)
                if progress is not None:
                    progress(new, todo)
    except BaseException as exc:
        # The partial file stays: the next run resumes from it. A bad input (SgcliError) keeps
        # only what was flushed before it, so refusing a file early leaves no cache behind.
        writer.close(flush=not isinstance(exc, SgcliError))
        raise
    final = writer.finish()
    kept_all, raw_all = cached_counts(final, [r.key for r in refs])
    return ProposeSummary(
        final, len(refs), new, candidates, raw, time.perf_counter() - start, final.stat().st_size, kept_all, raw_all
    )


def cached_counts(path: Path, keys: list[str]) -> tuple[int, int]:
    """(candidates kept, proposals before the filter) of the frames ``keys`` in a candidates file."""
    with CandidateStore(path) as store:
        table = store.table
        held = [k for k in keys if k in table.position]
        at = np.array([table.position[k] for k in held], dtype=np.int64)
        kept = int((table.start[at + 1] - table.start[at]).sum())
        raw = table.frame_values("frames/n_raw", held)
    return kept, 0 if raw is None else int(raw.sum())
