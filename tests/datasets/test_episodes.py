"""The episode sampler: reproducible, and every rule of DATASETS.md holds."""

from __future__ import annotations

import numpy as np
import pytest

from sgcli.datasets.base import EpisodeProtocol, FrameLabels, InstanceInfo
from sgcli.datasets.episodes import sample_episodes, split_episodes
from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.index import IndexedFrame, InstanceIndex, build_index
from sgcli.errors import ConfigError


def toy_frames() -> dict[str, IndexedFrame]:
    """Three scenes x two 1280x720 frames; class 7 is small in one frame, class 9 only in scene a."""
    frames = {}
    for scene in "abc":
        for f in range(2):
            infos = [InstanceInfo(1, 7, 100 if (scene, f) == ("a", 1) else 5000, 10)]
            if scene == "a":
                infos.append(InstanceInfo(2, 9, 5000, 3))
            frames[f"{scene}/{f}"] = IndexedFrame(scene, FrameLabels(720, 1280, tuple(infos)))
    return frames


def toy_index() -> InstanceIndex:
    return InstanceIndex.from_frames(toy_frames())


def test_rules_on_a_toy_index():
    index = toy_index()
    episodes = sample_episodes(index, None, shots=2, n=200, seed=1)
    scene = {k: s for k, s in zip(index.keys, index.scenes)}
    areas = {
        (index.keys[f], int(i)): int(a)
        for f, i, a in zip(index.frame_row, index.instance_id, index.area)
    }
    for e in episodes:
        assert e.class_id == 7  # class 9 has no support in another scene
        assert e.query != "a/1"  # below the area filter
        assert len({s.key for s in e.supports}) == 2
        for s in e.supports:
            assert scene[s.key] != scene[e.query] and s.key != e.query
            assert areas[(s.key, s.instance_id)] >= 2048
    # Every usable query appears over enough draws.
    assert {e.query for e in episodes} == {"a/0", "b/0", "b/1", "c/0", "c/1"}


def test_same_seed_same_episodes_other_seed_other():
    index = toy_index()
    a = sample_episodes(index, None, 1, 50, seed=3)
    assert a == sample_episodes(index, None, 1, 50, seed=3)
    assert a != sample_episodes(index, None, 1, 50, seed=4)
    # Independent of the order the index rows were built in.
    shuffled = InstanceIndex.from_frames(dict(reversed(list(toy_frames().items()))))
    assert sample_episodes(shuffled, None, 1, 50, seed=3) == a


def test_enumerated_protocol_same_image():
    index = toy_index()
    protocol = EpisodeProtocol(
        min_area=0, enumerate_pairs=True, require_grasps=True, support_mode="same-image"
    )
    episodes = sample_episodes(index, (7, 9), 1, None, 0, protocol)
    assert [(e.query, e.class_id) for e in episodes] == [
        ("a/0", 7), ("a/0", 9), ("a/1", 7), ("a/1", 9), ("b/0", 7), ("b/1", 7), ("c/0", 7), ("c/1", 7)
    ]  # fmt: skip
    assert all(e.supports[0].key == e.query for e in episodes)
    subset = sample_episodes(index, (7, 9), 1, 3, 0, protocol)
    assert len(subset) == 3 and all(e in episodes for e in subset)


def test_bad_arguments():
    index = toy_index()
    with pytest.raises(ConfigError, match="shots"):
        sample_episodes(index, None, 0, 5, 0)
    with pytest.raises(ConfigError, match="no usable episode"):
        sample_episodes(index, None, 5, 5, 0)  # at most 4 support frames in other scenes
    with pytest.raises(ConfigError, match="-n"):
        sample_episodes(index, None, 1, None, 0)


@pytest.mark.parametrize(
    "split,fold",
    [("train", None), ("seen", None), ("similar", None), ("novel", None), ("10i", 0), ("10i", 3)],
)
def test_synthetic_splits(synth_root, tmp_path, split, fold):
    dataset = GraspNetDataset(synth_root)
    episodes = split_episodes(dataset, split, fold, 1, 30, 0, tmp_path)
    spec = dataset.split_spec(split, fold)
    index = build_index(dataset, dataset.frame_refs(split, fold), tmp_path)
    scene = dict(zip(index.keys, index.scenes))
    instances = dict(zip(index.keys, index.instances_of()))
    pixels = dict(zip(index.keys, index.pixels.tolist()))
    min_area = dataset.episode_protocol(split).min_area
    assert len(episodes) == 30
    for e in episodes:
        if spec.classes is not None:
            assert e.class_id in spec.classes
        query_area = sum(i.area for i in instances[e.query] if i.class_id == e.class_id)
        assert query_area >= min_area * pixels[e.query]
        for s in e.supports:
            assert scene[s.key] != scene[e.query]
            (info,) = [i for i in instances[s.key] if i.instance_id == s.instance_id]
            assert info.class_id == e.class_id and info.area >= min_area * pixels[s.key]
    assert episodes == split_episodes(dataset, split, fold, 1, 30, 0, tmp_path)


def test_index_cache_is_reused_and_order_free(synth_root, tmp_path):
    dataset = GraspNetDataset(synth_root)
    refs = dataset.frame_refs()
    build_index(dataset, refs[:5], tmp_path)
    full = build_index(dataset, refs, tmp_path)  # extends the cached file
    calls = []
    original = dataset.read_instances
    dataset.read_instances = lambda key: calls.append(key) or original(key)
    again = build_index(dataset, list(reversed(refs)), tmp_path)
    assert calls == []  # everything came from the cache
    assert again.keys == full.keys and np.array_equal(again.area, full.area)
    fresh = build_index(GraspNetDataset(synth_root), refs, None)
    assert fresh.keys == full.keys and np.array_equal(fresh.n_grasps, full.n_grasps)
