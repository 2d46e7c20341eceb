"""``score`` draws, ranks and writes episodes in chunks (issue 14: ``-n 1000000`` held 3 GB).

The reference is the whole list ranked at once, what ``score`` did before it streamed: the
episodes of ``sample_episodes`` (a list) through ``rank_episodes`` in one call. The streamed
file, written in chunks of 7 episodes (and of one, and of more than all), must hold exactly
those episodes and results, with the same ``sources``.
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.datasets.registry import open_dataset
from sgcli.fewshot.crops import CropConfig
from sgcli.fewshot.registry import build_embedder
from sgcli.stages.score import ScoreRequest, cached_features, rank_episodes, run_score
from sgcli.store.candidates import open_candidates
from sgcli.store.embeddings import EmbeddingStore
from sgcli.store.episodes import episodes_sources, read_episodes

ARRAYS = ("n_candidates", "chosen_row", "similarity", "top_rows", "top_similarity", "above_start", "above_rows")


@pytest.fixture(scope="module")
def proposed(synth_root, tmp_path_factory, one_thread):
    cache = tmp_path_factory.mktemp("cache")
    result = CliRunner().invoke(app, ["--quiet", "propose", "graspnet", "--root", str(synth_root), "--cache", str(cache)])
    assert result.exit_code == 0, result.output
    return cache


def request(synth_root, cache, chunk_size, threshold=None, seed=5):
    dataset = open_dataset("graspnet", synth_root)
    return ScoreRequest(
        dataset, build_embedder("handcrafted"), cache, "train", None, 2, 53, seed,
        crop_config=CropConfig(), threshold=threshold, chunk_size=chunk_size,
    )  # fmt: skip


def in_memory(req: ScoreRequest):
    """The episodes as one list, ranked in one call: the reference."""
    paths = req.run
    with open_candidates(paths.candidates) as candidates:
        episodes = req.sample()
        embeddings = EmbeddingStore(paths.embeddings, paths.support_embeddings)
        results = rank_episodes(episodes, candidates, cached_features(embeddings), req.threshold)
        return results, episodes_sources(episodes, candidates.table)


@pytest.mark.parametrize("threshold", [None, 0.5], ids=["single-best", "multi-instance"])
def test_streamed_episodes_equal_the_list_ranked_at_once(synth_root, proposed, threshold):
    files = {}
    for chunk_size in (7, 1, 10_000):
        summary = run_score(request(synth_root, proposed, chunk_size, threshold))
        assert summary.episodes == 53
        with h5py.File(summary.episodes_path, "r") as f:
            files[chunk_size] = (
                {name: f[name][()] for name in f if name != "above"}
                | {f"above/{name}": f["above"][name][()] for name in f["above"]},
                dict(f.attrs),
            )
        streamed = read_episodes(summary.episodes_path)
    reference, sources = in_memory(request(synth_root, proposed, 7, threshold))
    assert streamed.episodes == reference.episodes
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(streamed, name), getattr(reference, name), err_msg=name)
    assert streamed.attrs["sources"] == sources and sources
    if threshold is not None:
        assert len(reference.above_rows) > 53  # the multi-instance rows really cross chunks
    assert math.isclose(summary.chosen_rate, float(np.mean(reference.chosen_row >= 0)))
    for chunk_size in (1, 10_000):  # every chunk size writes the same datasets and attrs
        datasets, attrs = files[chunk_size]
        assert datasets.keys() == files[7][0].keys()
        for name, values in datasets.items():
            np.testing.assert_array_equal(values, files[7][0][name], err_msg=name)
        assert {k: str(v) for k, v in attrs.items()} == {k: str(v) for k, v in files[7][1].items()}


def test_another_seed_streams_other_episodes(synth_root, proposed):
    a = read_episodes(run_score(request(synth_root, proposed, 7, seed=5)).episodes_path).episodes
    b = read_episodes(run_score(request(synth_root, proposed, 7, seed=6)).episodes_path).episodes
    assert a != b
