"""The score stage: the inverted classifier on synthetic episodes, cache reuse, reproducibility."""

from __future__ import annotations

import shutil

import h5py
import numpy as np
import pytest

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.errors import SgcliError
from sgcli.fewshot.handcrafted import HandcraftedEmbedder
from sgcli.metrics.segmentation import mask_iou
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.classic import ClassicSegmentator
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.stages.score import ScoreRequest, run_score
from sgcli.store.candidates import CandidateStore
from sgcli.store.episodes import read_episodes
from sgcli.store.layout import CacheLayout
from sgcli.structures import rle as rle_utils


class CountingEmbedder(HandcraftedEmbedder):
    """The real handcrafted embedder, counting its forward passes."""

    calls = 0

    def embed(self, crops, masks):
        type(self).calls += len(crops)
        return super().embed(crops, masks)


@pytest.fixture(scope="module")
def proposed(synth_root, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    dataset = GraspNetDataset(synth_root)
    run_propose(ProposeRequest(dataset, ClassicSegmentator(), FilterConfig(), cache))
    return dataset, cache


def correct_rate(dataset, cache, episodes_path):
    """Share of episodes whose chosen mask has IoU >= 0.5 with the class mask, and the chance level."""
    results = read_episodes(episodes_path)
    paths = CacheLayout.of(cache, dataset).run("classic", "handcrafted")
    hits, chance = [], []
    with CandidateStore(paths.candidates) as store:
        for e, row in zip(results.episodes, results.chosen_row):
            frame = dataset.load(e.query)
            gt = frame.class_mask(e.class_id)
            rles = store.rles(e.query)
            ious = [mask_iou(m, gt) for m in rle_utils.decode(rles)] if rles else []
            good = np.array(ious) >= 0.5
            chance.append(good.mean() if len(good) else 0.0)
            chosen = row - store.rows_of(e.query).start
            hits.append(bool(row >= 0 and good[chosen]))
    return float(np.mean(hits)), float(np.mean(chance))


@pytest.mark.parametrize("split,fold,shots", [("10i", 0, 1), ("seen", None, 5), ("novel", None, 1)])
def test_handcrafted_beats_chance(proposed, split, fold, shots):
    dataset, cache = proposed
    summary = run_score(ScoreRequest(dataset, HandcraftedEmbedder(), cache, split, fold, shots, 60, 0, "classic"))
    rate, chance = correct_rate(dataset, cache, summary.episodes_path)
    print(f"{split} {shots}-shot: correct {rate:.2f}, chance {chance:.2f}")
    # measured on this fixture: 10i 0.95 (chance 0.24), seen 5-shot 1.00 (0.22), novel 0.50 (0.08)
    assert rate >= 0.45 and rate >= 3 * chance


def test_reuse_and_reproducibility(proposed, tmp_path):
    dataset, shared_cache = proposed
    cache = tmp_path / "cache"  # only the candidates: nothing embedded yet
    source = CacheLayout.of(shared_cache, dataset).run("classic", "handcrafted").candidates
    target = CacheLayout.of(cache, dataset).run("classic", "handcrafted").candidates
    target.parent.mkdir(parents=True)
    shutil.copy(source, target)
    CountingEmbedder.calls = 0
    first = run_score(ScoreRequest(dataset, CountingEmbedder(), cache, "10i", 2, 1, 40, 7, "classic"))
    # Other episodes (fold, shots, seed) of frames already embedded: no forward pass.
    embedder = CountingEmbedder()
    calls = CountingEmbedder.calls
    second = run_score(ScoreRequest(dataset, embedder, cache, "10i", 3, 5, 40, 8, "classic"))
    assert CountingEmbedder.calls == calls and second.crops_embedded == 0
    with h5py.File(first.episodes_path) as f:
        before = {k: f[k][:] for k in ("query", "chosen_row", "similarity", "top_rows", "support_keys")}
    again = run_score(ScoreRequest(dataset, CountingEmbedder(), cache, "10i", 2, 1, 40, 7, "classic"))
    with h5py.File(again.episodes_path) as f:
        for k, v in before.items():
            np.testing.assert_array_equal(f[k][:], v)
    assert first.frames_embedded > 0


def test_top5_and_episode_file(proposed):
    dataset, cache = proposed
    summary = run_score(ScoreRequest(dataset, HandcraftedEmbedder(), cache, "seen", None, 1, 20, 3, "classic"))
    results = read_episodes(summary.episodes_path)
    assert results.attrs["shots"] == 1 and results.attrs["split"] == "seen"
    for i in range(len(results.episodes)):
        assert results.top_rows[i, 0] == results.chosen_row[i]
        sims = results.top_similarity[i]
        valid = ~np.isnan(sims)
        assert np.all(np.diff(sims[valid]) <= 1e-6)
        assert valid.sum() == min(5, results.n_candidates[i])


def test_multi_instance_threshold(proposed):
    dataset, cache = proposed
    summary = run_score(ScoreRequest(dataset, HandcraftedEmbedder(), cache, "seen", None, 1, 20, 3, "classic", threshold=0.9))
    results = read_episodes(summary.episodes_path)
    for i in range(len(results.episodes)):
        above = results.above(i)
        if results.similarity[i] >= 0.9:
            assert above[0] == results.chosen_row[i]
        else:
            assert len(above) == 0


def test_missing_candidates_is_refused(synth_root, tmp_path):
    with pytest.raises(SgcliError, match="sgcli propose"):
        run_score(ScoreRequest(GraspNetDataset(synth_root), HandcraftedEmbedder(), tmp_path, "seen", None, 1, 5, 0))


def test_hubness_option_reaches_the_ranking(proposed):
    """``--hubness`` ranks by the adjusted scores and is recorded; "none" is the cosine; bad names refused."""
    from sgcli.errors import ConfigError
    from sgcli.fewshot.ranking import prototype, similarities
    from sgcli.stages.score import cached_features
    from sgcli.store.embeddings import EmbeddingStore

    dataset, cache = proposed
    results = {}
    for hub in ("none", "centre"):
        summary = run_score(ScoreRequest(dataset, HandcraftedEmbedder(), cache, "10i", 0, 1, 30, 0, "classic", hubness=hub))
        results[hub] = read_episodes(summary.episodes_path)
        assert results[hub].attrs["hubness"] == hub
    paths = CacheLayout.of(cache, dataset).run("classic", "handcrafted")
    features_of = cached_features(EmbeddingStore(paths.embeddings, paths.support_embeddings))
    with CandidateStore(paths.candidates) as store:
        for hub, res in results.items():
            for e, row, sim in zip(res.episodes, res.chosen_row, res.similarity):
                supports, feats = features_of(e)
                scores = similarities(feats, prototype(supports), hub)
                assert row - store.rows_of(e.query).start == int(np.argmax(scores))
                np.testing.assert_allclose(sim, scores.max(), rtol=1e-5)
    with pytest.raises(ConfigError, match="hubness"):
        ScoreRequest(dataset, HandcraftedEmbedder(), cache, "10i", 0, 1, 30, 0, "classic", hubness="mean")
