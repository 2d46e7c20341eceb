"""Episode scoring with the embedding cache vs recomputing embeddings per episode.

On a synthetic dataset (generated here, classic candidates, handcrafted
embedder): time of 10,000 episodes ranked from the cache (the way ``score``
works) against recomputing the query's candidate and the supports' embeddings
for each episode (the per-episode way of research scripts), measured on a few
hundred episodes and extrapolated. Prints the ratio and episodes per second.

    .venv/bin/python benchmarks/bench_score.py [--episodes 10000] [--measure 200]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from sgcli.datasets.episodes import split_episodes
from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.synth import SynthConfig, generate_synthetic
from sgcli.fewshot.crops import CropConfig, masked_crops
from sgcli.fewshot.handcrafted import HandcraftedEmbedder
from sgcli.fewshot.ranking import prototype, rank
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.classic import ClassicSegmentator
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.stages.score import ScoreRequest, run_score
from sgcli.store.candidates import CandidateStore
from sgcli.store.layout import CacheLayout
from sgcli.structures import rle as rle_utils


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=10_000)
    parser.add_argument("--measure", type=int, default=200, help="episodes timed the per-episode way")
    parser.add_argument("--scenes", type=int, default=8)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root, cache = Path(tmp) / "ds", Path(tmp) / "cache"
        generate_synthetic(root, SynthConfig(scenes=args.scenes, frames=4, classes=8, width=320, height=240))
        dataset = GraspNetDataset(root)
        run_propose(ProposeRequest(dataset, ClassicSegmentator(), FilterConfig(), cache))
        embedder = HandcraftedEmbedder()
        # First run embeds every frame once; it is the one-off cost of the cache.
        start = time.perf_counter()
        first = run_score(ScoreRequest(dataset, embedder, cache, "10i", 0, 5, args.episodes, 0, "classic"))
        embed_once = time.perf_counter() - start
        start = time.perf_counter()
        cached = run_score(ScoreRequest(dataset, embedder, cache, "10i", 1, 5, args.episodes, 1, "classic"))
        cached_seconds = time.perf_counter() - start
        assert cached.crops_embedded == 0
        episodes = split_episodes(dataset, "10i", 1, 5, args.measure, 1, cache)
        paths = CacheLayout.of(cache, dataset).run("classic", "handcrafted")
        start = time.perf_counter()
        with CandidateStore(paths.candidates) as store:
            for e in episodes:
                query = dataset.load(e.query)
                masks = rle_utils.decode(store.rles(e.query))
                crops, cm = masked_crops(query.rgb, masks, embedder.input_size, CropConfig())
                candidates = embedder.embed(crops, cm)
                support_features = []
                for s in e.supports:
                    frame = dataset.load(s.key)
                    c, m = masked_crops(frame.rgb, frame.instance_mask(s.instance_id)[None], embedder.input_size)
                    support_features.append(embedder.embed(c, m)[0])
                rank(candidates, prototype(np.stack(support_features)))
        per_episode = (time.perf_counter() - start) / len(episodes)
    recompute = per_episode * args.episodes
    print(f"{args.episodes} 5-shot episodes on {args.scenes} scenes x 4 frames (320x240), classic + handcrafted")
    print(f"  one-off embedding of the split (first run, incl. ranking): {embed_once:.2f} s ({first.crops_embedded} crops)")
    print(f"  cached run (sample + rank + write): {cached_seconds:.2f} s = {args.episodes / cached_seconds:,.0f} episodes/s")
    print(f"  per-episode recomputation: {per_episode * 1000:.1f} ms/episode, {recompute:.1f} s extrapolated")
    print(f"  ratio recompute / cached: {recompute / cached_seconds:.0f}x "
          f"(incl. the one-off embedding: {recompute / (cached_seconds + embed_once):.0f}x)")


if __name__ == "__main__":
    main()
