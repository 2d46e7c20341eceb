"""The cache layout: every name round-trips to its settings, and distinct runs never share a file."""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from sgcli.errors import ConfigError
from sgcli.store.layout import CacheLayout, EpisodesKey, EvaluationKey, HeadsKey

SPLITS = ("train", "10i", "object", "object-train", "image", "my_split-2")
FOLDS = (None, 0, 3)
SHOTS = (1, 5)
SEEDS = (0, 7)
MODES = ("other-image", "same-image")
FINETUNE = (0, 20)
HEADS = (None, "heads-cpu", "heads-paper-gt-object-train")
IOU_MODES = ("exact", "raster", "raster-clip")
SKIPPED = ("miss", "drop")


def episodes_keys():
    for split, fold, k, seed, mode, ft in itertools.product(SPLITS, FOLDS, SHOTS, SEEDS, MODES, FINETUNE):
        yield EpisodesKey(split, fold, k, seed, mode, ft)


def test_episodes_tags_round_trip_and_are_unique():
    layout = CacheLayout(Path("cache"), "ocid").run("sam", "pmf")
    keys = list(episodes_keys())
    paths = {layout.episodes(k) for k in keys}
    assert len(paths) == len(keys)  # no two settings share a file
    for key in keys:
        assert EpisodesKey.parse_tag(key.tag) == key


def test_evaluation_files_round_trip_and_are_unique():
    layout = CacheLayout(Path("cache"), "graspnet", "kinect").run("classic", "handcrafted")
    keys = [EvaluationKey(e, h, m) for e in episodes_keys() for h in HEADS for m in IOU_MODES]
    rows = {layout.episode_rows(k) for k in keys}
    assert len(rows) == len(keys)
    for key in keys:
        assert EvaluationKey.parse_tag(layout.episode_rows(key).stem.removeprefix("episodes-")) == key
    # COCO files depend on the episodes and on the skipped pairs (heads and IoU mode change no mask).
    coco = {layout.coco(e, None, s) for e in episodes_keys() for s in SKIPPED}
    assert len(coco) == 2 * len(list(episodes_keys()))
    # One results file per evaluate call's settings; distinct settings, distinct files.
    settings = list(
        itertools.product(SPLITS, SEEDS, MODES, FINETUNE, HEADS, IOU_MODES, (None,), ("all", "seen"), SKIPPED)
    )
    results = {layout.results(*s) for s in settings}
    assert len(results) == len(settings)
    assert all(j.suffix == ".json" and m.suffix == ".md" and j.stem == m.stem for j, m in results)


def test_every_kind_of_file_has_its_own_name():
    cache = CacheLayout(Path("c"), "graspnet", "kinect")
    run = cache.run("classic", "handcrafted")
    heads = {
        run.heads(HeadsKey(p, h, s, k, seed))
        for p, h, s, k, seed in itertools.product(("cpu", "paper"), ("candidate", "gt"), SPLITS, SHOTS, SEEDS)
    }
    assert len(heads) == 2 * 2 * len(SPLITS) * len(SHOTS) * len(SEEDS)
    files = [
        cache.index(), cache.candidates("classic"), cache.candidates("classic", (0, 4)),
        cache.support_embeddings("handcrafted"), run.embeddings, run.candidates, run.support_embeddings,
        run.episodes(EpisodesKey("train", None, 1, 0)), run.episode_rows(EvaluationKey(EpisodesKey("train", None, 1, 0))),
        run.coco(EpisodesKey("train", None, 1, 0)), *run.results("train", 0), *heads,
    ]  # fmt: skip
    # run.candidates and run.support_embeddings are the dataset's (shared by every run)
    assert len(set(files)) == len(files) - 2
    # The cameras and datasets never share a folder.
    names = {CacheLayout(Path("c"), d, c).folder for d, c in (("graspnet", "kinect"), ("graspnet", "realsense"), ("ocid", None))}
    assert len(names) == 3


def test_default_names_stay_as_earlier_caches_wrote_them():
    run = CacheLayout(Path("cache"), "graspnet", "kinect").run("classic", "handcrafted")
    assert run.candidates == Path("cache/graspnet-kinect/candidates-classic.h5")
    assert run.episodes(EpisodesKey("10i", 2, 5, 0)).name == "episodes-10i-f2-5shot-s0.h5"
    assert run.episodes(EpisodesKey("object", None, 1, 0, "same-image")).name == "episodes-object-1shot-s0-same-image.h5"
    assert run.heads(HeadsKey("cpu")).name == "heads-cpu.pt"
    assert CacheLayout(Path("cache"), "ocid").index() == Path("cache/index/ocid.h5")


@pytest.mark.parametrize("split", ["a b", "x-f1", "seen-same-image", "", "../up", "gt", "a-5shot", "b-s3", "c-ft2"])
def test_names_that_would_collide_or_escape_are_refused(split):
    with pytest.raises(ConfigError, match="split name"):
        EpisodesKey(split, None, 1, 0)


def test_evaluated_rows_are_found_for_their_episodes_only(tmp_path):
    run = CacheLayout(tmp_path, "ocid").run("classic", "handcrafted")
    same = EpisodesKey("object", None, 1, 0, "same-image")
    other = EpisodesKey("object", None, 1, 0, "other-image")
    for key in (EvaluationKey(same), EvaluationKey(same, "heads-cpu"), EvaluationKey(other, "heads-cpu")):
        path = run.episode_rows(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("{}\n")
    found = run.evaluated_rows(same)
    assert sorted(k.heads or "" for k, _ in found) == ["", "heads-cpu"]
    assert all(k.episodes == same for k, _ in found)


def test_skipped_pairs_dropped_are_named_apart():
    run = CacheLayout(Path("cache"), "ocid").run("classic", "handcrafted")
    key = EpisodesKey("object", None, 1, 0, "same-image")
    json_path, md = run.results("object", 0, "same-image")
    assert json_path.name == "results-object-same-image-s0.json"  # GSMR-CNN's misses: the default name
    assert run.results("object", 0, "same-image", skipped_pairs="miss") == (json_path, md)
    dropped, _ = run.results("object", 0, "same-image", miou_classes="seen", skipped_pairs="drop")
    assert dropped.name == "results-object-same-image-s0+miou-seen+skipped-drop.json"
    assert run.coco(key).name == "coco-object-1shot-s0-same-image"
    assert run.coco(key, None, "drop").name == "coco-object-1shot-s0-same-image+skipped-drop"
    with pytest.raises(ConfigError):
        run.results("object", 0, skipped_pairs="../x")
