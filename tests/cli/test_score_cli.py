"""``sgcli score`` through the CLI, on GraspNet-layout synthetic data and the OCID fixture."""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.store.episodes import read_episodes
from tests.datasets import ocid_fixture

runner = CliRunner()


def invoke(*args):
    return runner.invoke(app, ["--quiet", *[str(a) for a in args]])


@pytest.fixture(scope="module")
def proposed(synth_root, tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    result = invoke("propose", "graspnet", "--root", synth_root, "--cache", cache)
    assert result.exit_code == 0, result.output
    return cache


@pytest.mark.parametrize(
    "split_args", [["--split", "10i", "--fold", "0"], ["--split", "similar"], ["--split", "train"], ["--split", "novel"]]
)
def test_score_every_graspnet_split(synth_root, proposed, split_args):
    args = ["score", "graspnet", "--root", synth_root, "--cache", proposed, *split_args, "--shots", 1, "-n", 20]
    result = invoke(*args)
    assert result.exit_code == 0, result.output
    assert "20 episodes" in result.output


def test_calibrate_then_multi_instance(synth_root, proposed):
    base = ["score", "graspnet", "--root", synth_root, "--cache", proposed, "--split", "seen", "-n", 30]
    result = invoke(*base, "--calibrate")
    assert result.exit_code == 0, result.output
    assert "precision" in result.output and "recall" in result.output
    threshold = result.output.split("--threshold ")[-1].split()[0]
    result = invoke(*base, "--multi-instance", "--threshold", threshold)
    assert result.exit_code == 0, result.output
    assert invoke(*base, "--multi-instance").exit_code == 2


def test_ocid_object_split_both_support_modes(tmp_path):
    root = tmp_path / "ocid"
    ocid_fixture.build_ocid_fixture(root)
    cache = tmp_path / "cache"
    assert invoke("propose", "ocid", "--root", root, "--cache", cache).exit_code == 0
    for mode in ("same-image", "other-image"):
        result = invoke("score", "ocid", "--root", root, "--cache", cache, "--split", "object", "--support-mode", mode)
        if mode == "other-image":
            # The fixture has one validation sequence: no support from another sequence exists.
            assert result.exit_code == 2 and "no usable episode" in result.output
            continue
        assert result.exit_code == 0, result.output
        path = cache / "ocid" / "classic+handcrafted" / "episodes-object-1shot-s0-same-image.h5"
        results = read_episodes(path)
        assert results.attrs["support_mode"] == "same-image"
        assert all(e.supports[0].key == e.query for e in results.episodes)
        assert {e.class_id for e in results.episodes} <= {8, 2, 20, 3, 19, 26, 21, 10}


def test_score_bad_input(synth_root, tmp_path):
    base = ["score", "graspnet", "--root", synth_root, "--cache", tmp_path, "--split", "seen", "-n", 5]
    result = invoke(*base)
    assert result.exit_code == 2 and "sgcli propose" in result.output
    result = invoke(*base, "--embedder", "pmf")
    assert result.exit_code == 2 and "--checkpoint" in result.output
    bad = tmp_path / "resnet.pth"
    bad.write_bytes(b"\x00garbage")
    result = invoke(*base, "--embedder", "dino", "--checkpoint", bad)
    assert result.exit_code == 2 and "resnet.pth" in result.output


def test_one_call_scores_every_fold_and_shot_count(synth_root, proposed):
    """``--fold all --shots 1,2``: four runs in one call (the model loads once), as evaluate reads them."""
    common = ["graspnet", "--root", synth_root, "--cache", proposed, "--split", "10i"]
    result = invoke("score", *common, "--fold", "all", "--shots", "1,2", "-n", 6)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    for fold in range(4):
        for shots in (1, 2):
            assert f"fold {fold}, {shots}-shot:" in text
    assert text.count(" 6 episodes (") == 8
    result = invoke("evaluate", *common, "--fold", "all", "--shots", "1,2", "--out", proposed / "results")
    assert result.exit_code == 0, result.output
    assert invoke("score", *common, "--fold", "0", "--shots", "1,x").exit_code == 2


def test_one_call_scores_and_evaluates_several_splits(synth_root, proposed, tmp_path):
    """``--split 10i,similar --fold 0``: the folds go to 10i only; the files are those of one call per split."""
    common = ["graspnet", "--root", synth_root, "--cache", proposed]
    result = invoke("score", *common, "--split", "10i,similar", "--fold", "0", "--shots", "1,2", "-n", 5)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    for label in ("10i, fold 0, 1-shot:", "10i, fold 0, 2-shot:", "similar, 1-shot:", "similar, 2-shot:"):
        assert label in text
    assert text.count(" 5 episodes (") == 4
    alone = tmp_path / "alone"
    shutil.copytree(proposed, alone, ignore=shutil.ignore_patterns("episodes-*"))
    result = invoke("score", "graspnet", "--root", synth_root, "--cache", alone, "--split", "similar", "--shots", 2, "-n", 5)
    assert result.exit_code == 0, result.output
    name = "graspnet-kinect/classic+handcrafted/episodes-similar-2shot-s0.h5"
    together, single = read_episodes(proposed / name), read_episodes(alone / name)
    assert together.episodes == single.episodes
    assert np.array_equal(together.chosen_row, single.chosen_row)
    assert np.array_equal(together.similarity, single.similarity, equal_nan=True)

    out = tmp_path / "results"
    result = invoke("evaluate", *common, "--split", "10i,similar", "--fold", "0", "--shots", "1,2", "--out", out, "--json")
    assert result.exit_code == 0, result.output
    documents = json.loads(result.stdout)
    assert [d["config"]["split"] for d in documents] == ["10i", "similar"]
    assert [(r["fold"], r["shots"]) for r in documents[1]["runs"]] == [(None, 1), (None, 2)]
    assert sorted(p.name for p in out.glob("results-*.json")) == ["results-10i-s0.json", "results-similar-s0.json"]
    report = tmp_path / "report"
    result = invoke("evaluate", *common, "--split", "10i,similar", "--fold", "0", "--out", out, "--report", report)
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "graspnet 10i: classic + handcrafted" in text and "graspnet similar: classic + handcrafted" in text
    assert (report / "10i" / "index.html").is_file() and (report / "similar" / "index.html").is_file()

    # every split is checked before the first runs: nothing written for 'similar'
    for args in (["--split", "similar,bogus"], ["--split", "similar,novel", "--fold", "0"], ["--split", "similar,similar"]):
        result = invoke("evaluate", *common, *args, "--out", tmp_path / "refused")
        assert result.exit_code == 2 and "Traceback" not in result.output, result.output
        assert not (tmp_path / "refused").exists() or not any((tmp_path / "refused").iterdir())
    result = invoke("evaluate", *common, "--split", "similar,novel", "--shots", 3, "--out", tmp_path / "refused")
    assert result.exit_code == 2 and "no episodes file" in result.output and "similar-3shot" in result.output
    assert not any((tmp_path / "refused").glob("*"))
    for args in (["--fold", ","], ["--fold", "0,0"], ["--shots", "1,1"]):
        result = invoke("score", *common, "--split", "10i,similar", "--fold", "0", *args)
        assert result.exit_code == 2 and "each once" in result.output, result.output

    # a later split's episodes sampled under other labels: refused before the first split is written
    tampered = tmp_path / "tampered"
    shutil.copytree(proposed, tampered)
    with h5py.File(tampered / name, "r+") as f:
        f.attrs["labels"] = json.dumps({"grasp_assignment": "mask"})
    args = ["--root", synth_root, "--cache", tampered, "--split", "10i,similar", "--fold", "0", "--shots", "1,2"]
    result = invoke("evaluate", "graspnet", *args, "--out", tmp_path / "refused")
    text = " ".join(result.output.split())
    assert result.exit_code == 2 and "episodes-similar-2shot-s0.h5: sampled with grasp_assignment=mask" in text, text
    assert not any((tmp_path / "refused").glob("*"))


def test_one_call_over_splits_refuses_a_later_split_without_candidates(synth_root, tmp_path):
    """Candidates of the training frames only: scoring train and similar writes nothing at all."""
    cache = tmp_path / "cache"
    common = ["graspnet", "--root", synth_root, "--cache", cache]
    assert invoke("propose", *common, "--split", "train").exit_code == 0
    result = invoke("score", *common, "--split", "train,similar", "-n", 4)
    assert result.exit_code == 2 and "run `sgcli propose` on that split" in " ".join(result.output.split())
    assert not list(cache.rglob("episodes-*"))
