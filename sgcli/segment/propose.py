"""The ``propose`` stage: segmentator + candidate filter over a dataset split, into the cache."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from sgcli.datasets.base import Dataset, FrameRef
from sgcli.segment.base import Segmentator
from sgcli.segment.candidate_filter import FilterConfig, filter_candidates
from sgcli.store.candidates import CandidateWriter, candidates_path
from sgcli.store.ragged import shard_path, shard_slice
from sgcli.structures.proposals import heatmap_shape

Progress = Callable[[int, int], None]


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

    @property
    def seconds_per_frame(self) -> float:
        return self.seconds / self.frames_new if self.frames_new else 0.0


def propose_config(dataset: Dataset, segmentator: Segmentator, filter_config: FilterConfig) -> dict:
    """Every setting that changes the candidates file (hashed into it)."""
    return {
        "dataset": dataset.name,
        "camera": getattr(dataset, "camera", None),
        "segmentator": segmentator.name,
        "segmentator_config": segmentator.config(),
        "filter": filter_config.to_json(),
    }


def output_path(
    cache_dir: Path, dataset: Dataset, segmentator: Segmentator, shard: tuple[int, int] | None
) -> Path:
    path = candidates_path(
        cache_dir, dataset.name, getattr(dataset, "camera", None), segmentator.name
    )
    return path if shard is None else shard_path(path, *shard)


def run_propose(
    dataset: Dataset,
    refs: Sequence[FrameRef],
    segmentator: Segmentator,
    filter_config: FilterConfig,
    cache_dir: Path,
    shard: tuple[int, int] | None = None,
    limit: int | None = None,
    force: bool = False,
    progress: Progress | None = None,
) -> ProposeSummary:
    """Segment and filter the frames of ``refs`` (after ``limit`` and ``shard``) into the cache.

    Frames already in the file (a finished run, or the partial file of a killed
    one) are skipped, so rerunning resumes; the finished file is the same.
    """
    refs = list(refs)[:limit] if limit is not None else list(refs)
    if shard is not None:
        refs = refs[shard_slice(len(refs), *shard)]
    path = output_path(cache_dir, dataset, segmentator, shard)
    start = time.perf_counter()
    first = dataset.load(refs[0].key) if refs else None
    shape = heatmap_shape(first.height, first.width) if first is not None else (1, 1)
    writer = CandidateWriter(
        path,
        dataset.name,
        getattr(dataset, "camera", None),
        segmentator.name,
        propose_config(dataset, segmentator, filter_config),
        shape,
        force,
    )
    new = candidates = raw = 0
    try:
        done = set(writer.done_keys())
        for i, ref in enumerate(refs):
            if ref.key not in done:
                frame = first if i == 0 else dataset.load(ref.key)
                proposals = segmentator.propose(frame)
                result = filter_candidates(proposals, filter_config)
                kept = proposals.select(result.keep)
                writer.append(ref.key, kept, len(proposals), result.plane_rle)
                new += 1
                candidates += len(kept)
                raw += len(proposals)
            if progress is not None:
                progress(i + 1, len(refs))
    except BaseException:
        writer.close()  # the partial file stays: the next run resumes from it
        raise
    final = writer.finish()
    return ProposeSummary(
        final, len(refs), new, candidates, raw, time.perf_counter() - start, final.stat().st_size
    )
