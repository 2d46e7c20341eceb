"""The seeded few-shot episode sampler.

An episode is a query frame, a target class present in it and ``k`` supports,
each a (frame, instance) of that class. The rules (DATASETS.md):

- a (query, class) pair is usable when the class covers at least ``min_area``
  of the query frame (a fraction: PFENet's 2*32*32 pixels of a 1280x720
  GraspNet frame, so that smaller synthetic frames scale alike);
- supports are instances of the class covering at least ``min_area`` of their
  frame, from distinct frames of another scene than the query's, never the
  query itself;
- for enumerated protocols (OCID object-wise, GSMR-CNN) there is one episode
  per (test image, test class present) pair, skipping a pair when an instance
  of the class has no grasps (``skipped_pairs`` lists those, for ``evaluate``
  to count them as misses); support mode ``same-image`` (GSMR's: the target
  cropped from the query itself) or ``other-image`` (a different sequence).

Sampled protocols draw ``n`` pairs from a seeded permutation of all usable
pairs (a new permutation each time the list is exhausted) and ``k`` supports
uniformly without replacement. Frames are sorted by key before sampling, so
the same seed gives the same episodes whatever order the index was built in.
"""

from __future__ import annotations

import copy
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from sgcli.datasets.base import Dataset, EpisodeProtocol
from sgcli.datasets.index import InstanceIndex, build_index
from sgcli.errors import ConfigError
from sgcli.structures.episodes import SUPPORT_MODES, Episode
from sgcli.structures.progress import Progress
from sgcli.structures.supports import SupportRef


def sample_episodes(
    index: InstanceIndex,
    classes: tuple[int, ...] | None,
    shots: int,
    n: int | None,
    seed: int,
    protocol: EpisodeProtocol = EpisodeProtocol(),
) -> list[Episode]:
    """The episodes of :func:`draw_episodes` as a list (held in memory: about 0.5 KB an episode)."""
    return list(draw_episodes(index, classes, shots, n, seed, protocol))


def draw_episodes(
    index: InstanceIndex,
    classes: tuple[int, ...] | None,
    shots: int,
    n: int | None,
    seed: int,
    protocol: EpisodeProtocol = EpisodeProtocol(),
) -> EpisodeDraw:
    """Draw episodes from the frames of ``index`` (lazily: :class:`EpisodeDraw`).

    Args:
        index: instances of the split's frames (query and support pool).
        classes: the classes episodes are drawn for (None = every class present).
        shots: k, the number of supports per episode.
        n: number of episodes (required unless the protocol enumerates pairs;
            there it keeps a seeded subset of n pairs, in order).
        seed: seed of the ``numpy.random.Generator``.

    Raises:
        ConfigError: bad arguments, or no usable episode exists.
    """
    if shots < 1:
        raise ConfigError(f"--shots must be at least 1, got {shots}")
    if protocol.support_mode not in SUPPORT_MODES:
        raise ConfigError(
            f"unknown support mode {protocol.support_mode!r}; choose {' or '.join(SUPPORT_MODES)}"
        )
    if n is not None and n < 1:
        raise ConfigError(f"the number of episodes must be at least 1, got {n}")
    if n is None and not protocol.enumerate_pairs:
        raise ConfigError("this split samples episodes: give their number (-n / --episodes)")
    scene_of = dict(zip(index.keys, index.scenes))
    pair_instances, support_pool, min_pixels = _pairs(index, classes, protocol)

    def supports_for(key: str, class_id: int) -> list[tuple[str, int]]:
        if protocol.support_mode == "same-image":
            return [(key, i.instance_id) for i in pair_instances[(key, class_id)] if i.area > 0]
        return [(k, i) for k, s, i in support_pool[class_id] if s != scene_of[key] and k != key]

    usable = []
    for (key, class_id), infos in sorted(pair_instances.items()):
        if sum(i.area for i in infos) < min_pixels[key]:
            continue
        if protocol.require_grasps and _graspless(infos):
            continue
        pool = supports_for(key, class_id)
        distinct_frames = len({k for k, _ in pool})
        if protocol.support_mode == "other-image" and distinct_frames < shots:
            continue
        if not pool:
            continue
        usable.append((key, class_id, pool))
    if not usable:
        raise ConfigError(
            f"no usable episode: no (query, class) pair has {shots} support frame(s) of another "
            f"scene covering at least {protocol.min_area:.2%} of the frame; lower --min-area or --shots, "
            "or use a larger split"
        )

    rng = np.random.default_rng(seed)
    if protocol.enumerate_pairs:
        order = np.arange(len(usable))
        if n is not None and n < len(usable):
            order = np.sort(rng.choice(len(usable), size=n, replace=False))
    else:
        cycles = -(-n // len(usable))
        order = np.concatenate([rng.permutation(len(usable)) for _ in range(cycles)])[:n]
    return EpisodeDraw(usable, order, rng.bit_generator.state, shots, protocol.support_mode)


@dataclass(frozen=True)
class EpisodeDraw:
    """Seeded episodes drawn one at a time, in order, without holding them.

    The (query, class) order is drawn up front (8 bytes an episode); each episode's supports
    are drawn from the generator's state after it as the episode is reached, so iterating
    gives the episodes :func:`sample_episodes` lists, however often and in whatever chunks.
    """

    usable: list[tuple[str, int, list[tuple[str, int]]]]
    order: np.ndarray
    state: dict  # the generator's state once the order was drawn
    shots: int
    support_mode: str

    def __len__(self) -> int:
        return len(self.order)

    def queries(self) -> set[str]:
        """The query frames of the episodes (known before any support is drawn)."""
        return {self.usable[i][0] for i in np.unique(self.order).tolist()}

    def __iter__(self) -> Iterator[Episode]:
        rng = np.random.default_rng()
        rng.bit_generator.state = copy.deepcopy(self.state)
        for i in self.order.tolist():
            key, class_id, pool = self.usable[i]
            yield Episode(key, class_id, _draw_supports(rng, pool, self.shots, self.support_mode))

    def chunks(self, size: int) -> Iterator[list[Episode]]:
        """The episodes in lists of ``size`` (the last one shorter)."""
        chunk = []
        for episode in self:
            chunk.append(episode)
            if len(chunk) == size:
                yield chunk
                chunk = []
        if chunk:
            yield chunk


def skipped_pairs(
    index: InstanceIndex,
    classes: tuple[int, ...] | None,
    protocol: EpisodeProtocol,
) -> list[tuple[str, int]]:
    """The (query key, class) pairs an enumerated protocol that requires grasps skips because
    an instance of the class has no grasps (sorted; the same rules as :func:`sample_episodes`).

    These are the pairs of the *full* enumeration: an episodes file holding a seeded subset
    (``-n``) still gets every one of them. Protocols that sample pairs, or do not require
    grasps, skip none.
    """
    if not (protocol.enumerate_pairs and protocol.require_grasps):
        return []
    pair_instances, _, min_pixels = _pairs(index, classes, protocol)
    return [
        (key, class_id)
        for (key, class_id), infos in sorted(pair_instances.items())
        if sum(i.area for i in infos) >= min_pixels[key] and _graspless(infos)
    ]


def _pairs(index: InstanceIndex, classes: tuple[int, ...] | None, protocol: EpisodeProtocol):
    """(query key, class) -> its instances; class -> support candidates (key, scene, instance);
    frame key -> the pixels a class must cover."""
    wanted = None if classes is None else set(classes)
    keys = index.keys  # sorted
    scene_of = dict(zip(keys, index.scenes))
    min_pixels = {k: protocol.min_area * p for k, p in zip(keys, index.pixels.tolist())}
    pair_instances: dict[tuple[str, int], list] = defaultdict(list)
    support_pool: dict[int, list[tuple[str, str, int]]] = defaultdict(list)
    for key, infos in zip(keys, index.instances_of()):
        for info in infos:
            if wanted is not None and info.class_id not in wanted:
                continue
            pair_instances[(key, info.class_id)].append(info)
            if info.area >= min_pixels[key]:
                support_pool[info.class_id].append((key, scene_of[key], info.instance_id))
    return pair_instances, support_pool, min_pixels


def _graspless(infos) -> bool:
    return any(i.n_grasps == 0 for i in infos)


def _draw_supports(
    rng: np.random.Generator, pool: list[tuple[str, int]], shots: int, mode: str
) -> tuple[SupportRef, ...]:
    if mode == "same-image":
        # The query holds few instances of the class: k > their number repeats them.
        picks = rng.choice(len(pool), size=shots, replace=shots > len(pool))
        return tuple(SupportRef(*pool[p]) for p in picks)
    # One support per frame: pick k distinct frames, then one instance in each.
    by_frame: dict[str, list[int]] = defaultdict(list)
    for key, instance in pool:
        by_frame[key].append(instance)
    frames = sorted(by_frame)
    picks = rng.choice(len(frames), size=shots, replace=False)
    supports = []
    for p in picks:
        instances = by_frame[frames[p]]
        supports.append(
            SupportRef(
                frames[p],
                instances[rng.integers(len(instances))] if len(instances) > 1 else instances[0],
            )
        )
    return tuple(supports)


def split_episodes(
    dataset: Dataset,
    split: str,
    fold: int | None,
    shots: int,
    n: int | None,
    seed: int,
    cache_dir: Path | None,
    support_mode: str | None = None,
    min_area: float | None = None,
    progress: Progress | None = None,
) -> list[Episode]:
    """Episodes of a dataset split as a list (:func:`draw_split_episodes` held in memory)."""
    return list(draw_split_episodes(dataset, split, fold, shots, n, seed, cache_dir, support_mode, min_area, progress))


def draw_split_episodes(
    dataset: Dataset,
    split: str,
    fold: int | None,
    shots: int,
    n: int | None,
    seed: int,
    cache_dir: Path | None,
    support_mode: str | None = None,
    min_area: float | None = None,
    progress: Progress | None = None,
) -> EpisodeDraw:
    """Episodes of a dataset split: index its frames (cached), then draw them lazily."""
    spec = dataset.split_spec(split, fold)
    refs = dataset.frame_refs(split, fold)
    index = build_index(dataset, refs, cache_dir, progress)
    protocol = dataset.episode_protocol(split)
    changes = {
        k: v for k, v in (("support_mode", support_mode), ("min_area", min_area)) if v is not None
    }
    return draw_episodes(index, spec.classes, shots, n, seed, replace(protocol, **changes))


def negative_episodes(episodes: list[Episode], index: InstanceIndex, seed: int) -> list[Episode]:
    """For each episode, the same supports with a query frame that lacks the class."""
    classes_of = [set() for _ in index.keys]
    for f, c in zip(index.frame_row, index.class_id):
        classes_of[f].add(int(c))
    rng = np.random.default_rng([seed, 1])
    pools = {
        c: [k for k, classes in zip(index.keys, classes_of) if c not in classes]
        for c in sorted({e.class_id for e in episodes})
    }
    negatives = []
    for e in episodes:
        pool = pools[e.class_id]
        if pool:
            negatives.append(Episode(pool[int(rng.integers(len(pool)))], e.class_id, e.supports))
    return negatives
