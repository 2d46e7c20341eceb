"""Episode pictures, the HTML report and ``sgcli show`` on a tiny pipeline run through the CLI."""

from __future__ import annotations

import json
import math
import re

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.datasets.registry import open_dataset
from sgcli.report import drawing as viz
from sgcli.report import episode_details, render_episode, write_report
from sgcli.store.candidates import open_candidates
from sgcli.store.episodes import read_episodes
from sgcli.store.layout import CacheLayout
from sgcli.structures import rle as rle_utils

runner = CliRunner()
SIZE = (160, 120)  # synthetic frame width, height
SCALE = viz.display_scale(SIZE[1], SIZE[0])  # 4: frames enlarged to 640 px


def invoke(*args):
    return runner.invoke(app, ["--quiet", *[str(a) for a in args]])


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory):
    """synth -> propose -> score (train, 10i fold 0) -> train-heads (1 epoch) -> evaluate with heads."""
    tmp = tmp_path_factory.mktemp("viz")
    root, cache = tmp / "ds", tmp / "cache"
    common = ["--root", root, "--cache", cache]
    steps = [
        [
            "synth",
            root,
            "--scenes",
            6,
            "--frames",
            2,
            "--size",
            f"{SIZE[0]}x{SIZE[1]}",
            "--seed",
            1,
        ],
        ["propose", "graspnet", *common],
        ["score", "graspnet", *common, "--split", "train", "-n", 8],
        ["score", "graspnet", *common, "--split", "10i", "--fold", 0, "--shots", 1, "-n", 10],
        ["train-heads", "graspnet", *common, "--epochs", 1],
    ]
    for args in steps:
        result = invoke(*args)
        assert result.exit_code == 0, (args, result.output)
    heads = cache / "graspnet-kinect" / "classic+handcrafted" / "heads-cpu.pt"
    out = tmp / "results"
    result = invoke(
        "evaluate",
        "graspnet",
        *common,
        "--split",
        "10i",
        "--fold",
        0,
        "--heads",
        heads,
        "--out",
        out,
    )
    assert result.exit_code == 0, result.output
    dataset = open_dataset("graspnet", root)
    paths = CacheLayout.of(cache, dataset).run("classic", "handcrafted")
    return {"tmp": tmp, "root": root, "cache": cache, "common": common, "heads": heads, "results": out,
            "dataset": dataset, "paths": paths}  # fmt: skip


def expected_width(width: int = SIZE[0], scale: float = SCALE) -> int:
    return 3 * viz.PAD + 2 * round(width * scale)


def read_rgb(path):
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert image is not None, path
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


# ---- drawing --------------------------------------------------------------------------------


def test_draw_grasp_pixels():
    blank = np.zeros((100, 100, 3), np.uint8)
    # theta 0: the opening runs along x, so the jaw plates are vertical, at x = 50 -+ 20.
    out = viz.draw_grasp(blank, (50, 50, 0.0, 40, 20), (0, 255, 0), 3)
    assert not blank.any(), "draw_grasp draws on a copy"
    on = out[..., 1] > 100
    assert on[50, 30] and on[50, 70] and on[45, 29] and on[55, 71]  # the plates, thick
    assert on[40, 50] and on[60, 50] and on[50, 50]  # the opening edges (thin) and the centre
    assert not on[30, 50] and not on[50, 10] and not on[50, 85] and not on[45, 40]
    plate = on[50, 25:36].sum()  # across the plate at x = 30
    edge = on[35:46, 40].sum()  # across the edge at y = 40
    assert plate >= 3 and edge <= 2 and plate > edge
    # theta 90 degrees: the opening runs along y (u = (0, -1)): plates horizontal at y = 50 -+ 20.
    turned = (
        viz.draw_grasp(blank, (50, 50, math.pi / 2 - 1e-9, 40, 20), (0, 255, 0), 3)[..., 1] > 100
    )
    assert turned[30, 50] and turned[70, 50] and turned[29, 45] and turned[71, 55]
    assert turned[50, 40] and turned[50, 60] and not turned[50, 30]
    assert turned[25:36, 50].sum() > turned[50, 35:46].sum()


def test_grasp_overlay_and_bar_chart():
    rgb = np.full((80, 120, 3), 100, np.uint8)
    mask = np.zeros((80, 120), bool)
    mask[20:50, 30:70] = True
    other = np.zeros_like(mask)
    other[5:15, 90:110] = True
    out = viz.grasp_overlay(rgb, mask, (50, 35, 0.0, 30, 15), [mask, other])
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert (out[30:40, 35:40] != 100).any(axis=-1).all()  # the chosen mask is tinted
    assert (out[5, 90:110] != 100).any()  # the other candidate's outline
    assert (out[75, 5] == 100).all()  # far from everything: untouched
    assert viz.grasp_overlay(rgb).shape == rgb.shape
    chart = viz.bar_chart(["a", "b", "c"], [0.2, float("nan"), 1.0], "title", width=300, height=200)
    assert chart.shape == (200, 300, 3) and (chart != 255).any()
    grouped = viz.bar_chart(
        [f"class {i}" for i in range(12)],
        np.random.default_rng(0).random((12, 2)),
        "t",
        legend=["x", "y"],
    )
    assert grouped.shape[0] == 300 and grouped.shape[1] >= 360


# ---- sgcli show -----------------------------------------------------------------------------


def test_show_writes_the_episode(pipeline):
    out = pipeline["tmp"] / "pictures" / "ep.png"
    result = invoke("show", "graspnet", *pipeline["common"], "--split", "10i", "--fold", 0, "--shots", 1,
                    "--episode", 3, "--out", out, "--results", pipeline["results"])  # fmt: skip
    assert result.exit_code == 0, result.output
    assert str(out) in result.output.replace("\n", "") and "mask IoU" in result.output
    image = read_rgb(out)
    assert image.shape[1] == expected_width()
    assert image.shape[0] > viz.PAD + viz.TITLE_H + viz.LABEL_H + SIZE[1] * SCALE + viz.TILE
    assert image.std() > 20  # not blank

    # The chosen candidate is tinted magenta in the query panel; the rest of the frame is not.
    dataset, paths = pipeline["dataset"], pipeline["paths"]
    scored = read_episodes(paths.folder / "episodes-10i-f0-1shot-s0.h5")
    episode, row = scored.episodes[3], int(scored.chosen_row[3])
    assert row >= 0
    frame = dataset.load(episode.query)
    with open_candidates(paths.candidates) as candidates:
        rles = candidates.rles(episode.query)
        masks = rle_utils.decode(rles)
        chosen = masks[row - candidates.rows_of(episode.query).start]
    x0, y0 = (round(v + 0.5) for v in viz.query_to_figure(-0.5, -0.5, SCALE))  # the panel's corner
    s = int(SCALE)
    panel = image[y0 : y0 + SIZE[1] * s, x0 : x0 + SIZE[0] * s].astype(np.int16)
    original = np.repeat(np.repeat(frame.rgb, s, axis=0), s, axis=1).astype(np.int16)
    inside = cv2.erode(chosen.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    inside = np.repeat(np.repeat(inside, s, axis=0), s, axis=1)
    far = ~cv2.dilate(masks.any(axis=0).astype(np.uint8) | frame.class_mask(episode.class_id).astype(np.uint8),
                      np.ones((25, 25), np.uint8)).astype(bool)  # fmt: skip
    far = np.repeat(np.repeat(far, s, axis=0), s, axis=1)
    far[-40:] = False  # a predicted grasp may lie anywhere; keep clear of the bottom band too
    assert inside.sum() > 50 and far.sum() > 1000
    diff = np.abs(panel - original).sum(axis=-1)
    assert np.median(diff[inside]) > 60
    assert np.median(diff[far]) == 0
    tinted = panel[inside].mean(axis=0) - original[inside].mean(
        axis=0
    )  # towards magenta: more red and blue
    assert tinted[0] > 0 and tinted[2] > 0 and tinted[1] < 0


def test_show_bad_input(pipeline, tmp_path):
    common = ["show", "graspnet", *pipeline["common"], "--split", "10i", "--fold", 0]
    result = invoke(*common, "--episode", 10, "--out", tmp_path / "x.png")
    assert result.exit_code == 2
    assert (
        "--episode 10" in result.output
        and "has 10 episodes" in result.output
        and "0..9" in result.output
    )
    result = invoke(*common, "--episode", -1, "--out", tmp_path / "x.png")
    assert result.exit_code == 2 and "0..9" in result.output
    result = invoke(*common, "--shots", 5, "--out", tmp_path / "x.png")
    assert result.exit_code == 2 and "sgcli score" in result.output  # no 5-shot episodes file
    blocker = tmp_path / "file"
    blocker.write_text("")
    result = invoke(*common, "--out", blocker / "x.png")
    assert (
        result.exit_code == 2
        and "cannot write" in result.output
        and "Traceback" not in result.output
    )
    result = invoke(*common, "--out", tmp_path / "x.gif")
    assert result.exit_code == 2 and ".png" in result.output
    assert not (tmp_path / "x.png").exists()


def test_render_episode_with_heads(pipeline):
    dataset, paths = pipeline["dataset"], pipeline["paths"]
    scored = read_episodes(paths.folder / "episodes-10i-f0-1shot-s0.h5")
    details = episode_details(dataset, paths, (scored, 0), pipeline["heads"])
    assert details.grasp_source == "heads" and details.grasp is not None
    assert isinstance(details.row["a_sem"], bool) and "diagnosis" in " ".join(details.lines())
    rows = [
        json.loads(line) for line in (pipeline["results"] / "episodes-10i-f0-1shot-s0+heads-cpu.jsonl").open()
    ]
    # the stored row gives the grasp evaluate counted, and the same mask IoU
    stored = episode_details(dataset, paths, rows[0])
    assert stored.grasp_source == "results" and stored.row["a_sem"] == rows[0]["a_sem"]
    assert stored.row["mask_iou"] == pytest.approx(details.row["mask_iou"])
    image = render_episode(dataset, paths, rows[0], scale=1)
    assert image.shape[1] == expected_width(scale=1) and image.dtype == np.uint8


# ---- the report -----------------------------------------------------------------------------


def test_report(pipeline):
    dataset, paths = pipeline["dataset"], pipeline["paths"]
    out = pipeline["tmp"] / "report"
    page = write_report(
        dataset, pipeline["results"] / "results-10i-s0+heads-cpu.json", paths, out, samples=3, failures=2, seed=0
    )
    assert page == out / "index.html" and page.is_file()
    text = page.read_text()
    for word in (
        "10i fold 0, 1-shot",
        "mIoU",
        "FB-IoU",
        "AP50",
        "AR1",
        "A_sem",
        "A_semGR",
        "Configuration",
        "classic",
        "handcrafted",
        "sgcli show graspnet",
    ):
        assert word in text, word
    sources = re.findall(r"<img src='([^']+)'", text)
    assert all(not s.startswith(("/", "http")) for s in sources)
    names = [s.rsplit("/", 1)[-1] for s in sources]
    assert "10i-f0-1shot-s0+heads-cpu-class-iou.png" in names and "10i-f0-1shot-s0+heads-cpu-class-grasp.png" in names
    episodes = [s for s in sources if "-ep" in s]
    assert 3 <= len(episodes) <= 5
    for source in sources:
        image = read_rgb(out / source)
        if "-ep" in source:
            assert image.shape[1] == expected_width() and image.std() > 20
        else:
            assert image.shape[0] == 300 and image.shape[1] >= 360  # bar charts
    # the failures are the episodes with the lowest mask IoU (or a missed grasp)
    rows = [
        json.loads(line) for line in (pipeline["results"] / "episodes-10i-f0-1shot-s0+heads-cpu.jsonl").open()
    ]
    failed = sorted(
        (r["mask_iou"], r["a_sem"], r["a_sem_gr"], i)
        for i, r in enumerate(rows)
        if r["mask_iou"] < 0.5 or not r["a_sem"] or not r["a_sem_gr"]
    )
    for *_, i in failed[:2]:
        assert f"10i-f0-1shot-s0+heads-cpu-ep{i:04d}.png" in names
