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
from sgcli.report.page import MIN_BARS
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
    out = viz.grasp_overlay(rgb, mask, (50, 35, 0.0, 30, 15), [mask, other], scale=1)
    assert out.shape == rgb.shape and out.dtype == np.uint8
    assert (out[20, 40:60] == 255).all() and (out[35, 50] == viz.GREEN).all()  # outlined; the grasp
    outlined = viz.grasp_overlay(rgb, mask, scale=1)
    assert (outlined[23:47, 33:67] == 100).all()  # the chosen mask's inside: not tinted
    assert (out[5, 90:110] != 100).any()  # the other candidate's outline
    assert (out[75, 5] == 100).all()  # far from everything: untouched
    assert viz.grasp_overlay(rgb, scale=1).shape == rgb.shape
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

    # The chosen candidate is outlined white on a black rim in the query panel, its inside left as
    # the frame has it (no tint); the rest of the frame is untouched.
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
    assert np.mean(diff[inside] == 0) > 0.5  # a label or the grasp may lie on it, no fill
    assert np.median(diff[far]) == 0
    big = np.repeat(np.repeat(chosen, s, axis=0), s, axis=1).astype(np.uint8)
    ring = cv2.dilate(big, np.ones((7, 7), np.uint8)) > cv2.erode(big, np.ones((7, 7), np.uint8))
    white = (panel[ring] == 255).all(axis=-1).mean()
    black = (panel[ring] == 0).all(axis=-1).mean()
    assert white > 0.2 and black > 0.15, (white, black)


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
    tag = "10i-f0-1shot-s0+heads-cpu"
    assert f"{tag}-iou-histogram.png" in names  # 10 bins: a chart
    # fold 0 of 10i holds fewer classes than a chart needs bars: its per-class figures are tables
    assert f"{tag}-class-iou.png" not in names and f"{tag}-class-grasp.png" not in names
    for title in ("class IoU", "A_sem and A_semGR per class"):
        n = re.search(rf"{title} \(%\) \((\d+) class(es)?: a table, not a chart\)</caption>", text)
        assert n and 0 < int(n.group(1)) < MIN_BARS, title
    episodes = [s for s in sources if "-ep" in s]
    assert 3 <= len(episodes) <= 5
    for source in sources:
        image = read_rgb(out / source)
        if source.endswith("-thumb.webp"):  # a sampled episode: half the full picture's scale
            assert image.shape[1] == expected_width(scale=SCALE / 2) and image.std() > 20
        elif "-ep" in source:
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
    worst = [i for *_, i in failed[:2]]
    for i in worst:
        assert f"{tag}-ep{i:04d}.webp" in names  # the worst at full size
    for i in set(range(len(rows))) - set(worst):
        assert f"{tag}-ep{i:04d}.webp" not in names


# ---- the pictures a person reads (issue 28) ---------------------------------------------------


@pytest.fixture(scope="module")
def demo_frames(tmp_path_factory):
    """Two frames of the demo's size (320x240) from the synthetic generator."""
    from sgcli.datasets.synth import SynthConfig, generate_synthetic

    root = tmp_path_factory.mktemp("demo-size") / "graspnet"
    generate_synthetic(root, SynthConfig(scenes=2, frames=1, classes=8, width=320, height=240, seed=0))
    dataset = open_dataset("graspnet", root)
    return [dataset.load(f"scene_000{i}/kinect/0000") for i in range(2)]


def _ring(mask: np.ndarray, width: int) -> np.ndarray:
    """The pixels within ``width`` of the mask's border, inside and out."""
    m = mask.astype(np.uint8)
    kernel = np.ones((2 * width + 1, 2 * width + 1), np.uint8)
    return cv2.dilate(m, kernel) > cv2.erode(m, kernel)


def test_the_chosen_candidate_shows_on_an_object_of_its_old_tint():
    """A magenta object (the colour the chosen candidate was tinted) chosen: its outline is white
    on black, colours no object hides, and its inside keeps the object's colour; the overlay of
    a 320x240 frame is drawn at 2x (640x480), its lines finer than the frame's pixels."""
    rgb = np.full((240, 320, 3), (90, 120, 60), np.uint8)
    mask = np.zeros((240, 320), bool)
    mask[80:160, 100:220] = True
    rgb[mask] = (255, 0, 255)
    out = viz.grasp_overlay(rgb, mask)
    assert out.shape == (480, 640, 3)
    big = np.repeat(np.repeat(mask, 2, axis=0), 2, axis=1)
    ring = out[_ring(big, 3)]
    assert (ring == 255).all(axis=-1).mean() > 0.2 and (ring == 0).all(axis=-1).mean() > 0.15
    inside = cv2.erode(big.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)
    assert (out[inside] == (255, 0, 255)).all()  # no tint
    assert (out[~cv2.dilate(big.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool)] == (90, 120, 60)).all()
    # in the episode figure too: white and black around the chosen, its inside as the frame has it
    fig = viz.episode_figure(rgb, [mask], 0, None, [], scale=2, candidate_labels=[""])
    x0, y0 = (round(v + 0.5) for v in viz.query_to_figure(-0.5, -0.5, 2))
    panel = fig[y0 : y0 + 480, x0 : x0 + 640]
    ring = panel[_ring(big, 3)]
    assert (ring == 255).all(axis=-1).mean() > 0.2 and (ring == 0).all(axis=-1).mean() > 0.15
    assert (panel[inside] == (255, 0, 255)).all()


def test_the_overlay_is_drawn_at_the_frame_resolution_or_finer():
    big = np.zeros((720, 1280, 3), np.uint8)
    assert viz.grasp_overlay(big).shape == big.shape  # never reduced
    assert viz.overlay_scale(120, 160) == 4 and viz.overlay_scale(240, 320) == 2 and viz.overlay_scale(720, 1280) == 1
    # the grasp lands where its frame pixels are: frame pixel (50, 35) covers [100, 102) x [70, 72)
    out = viz.grasp_overlay(np.zeros((240, 320, 3), np.uint8), None, (50, 35, 0.0, 30, 15))
    assert (out[70:72, 100:102] == viz.GREEN).all()
    with pytest.raises(ValueError, match="shape"):
        viz.grasp_overlay(np.zeros((240, 320, 3), np.uint8), np.zeros((120, 160), bool))


def test_only_the_best_ground_truth_grasps_are_drawn_thin():
    """30 ground-truth grasps on the target: the figure draws the MAX_GT_GRASPS best-scored
    (near copies of one grasp count once), exactly as if only those were given."""
    rng = np.random.default_rng(0)
    rgb = np.full((120, 160, 3), 80, np.uint8)
    rects = np.column_stack([rng.uniform(40, 120, 30), rng.uniform(30, 90, 30), rng.uniform(-1.5, 1.5, 30),
                             np.full(30, 24.0), np.full(30, 10.0)])  # fmt: skip
    rects[1] = rects[0] + (0.5, 0.5, 0.1, 0, 0)  # a near copy of the best
    scores = np.linspace(1.0, 0.1, 30)
    chosen = viz.best_grasps(rects, scores, 5)
    assert len(chosen) == 5 and chosen[0] == 0 and 1 not in chosen and list(chosen[1:]) == [2, 3, 4, 5]
    assert set(viz.best_grasps(rects[:3], None, 5)) == {0, 1, 2}  # fewer than n: all, near copies too
    every = viz.episode_figure(rgb, [], -1, None, [], gt_grasps=rects, gt_scores=scores, scale=4)
    best = viz.episode_figure(rgb, [], -1, None, [], gt_grasps=rects[chosen], scale=4)
    x0 = 2 * viz.PAD + 640
    y0 = viz.PAD + viz.TITLE_H + viz.LABEL_H
    assert np.array_equal(every[y0 : y0 + 480, x0:], best[y0 : y0 + 480, x0:])
    yellow = (np.abs(every[y0 : y0 + 480, x0:].astype(int) - viz.YELLOW).sum(axis=-1) < 60).sum()
    assert 0 < yellow < 5 * 2 * (24 + 10) * 4 * 3  # five rectangles of thin lines, not thirty


def test_candidate_labels_never_overlap():
    """Sixteen candidates on one object (a segmentator's near-identical masks): every label placed,
    no two labels' boxes overlap and all lie inside the panel (the former placement, 12 tries
    up then down, overlapped 24 pairs here)."""
    masks = []
    for i in range(16):
        m = np.zeros((120, 160), bool)
        m[50 + i % 3 : 70, 70 - i % 4 : 90] = True
        masks.append(m)
    labels = [f"#{i} 0.{90 - i}" for i in range(16)]
    placed = viz.label_positions(masks, labels, 5, 4.0, (640, 480))
    assert sorted(placed) == list(range(16))
    boxes = [viz._label_box(labels[i], *placed[i]) for i in range(16)]
    for a in range(16):
        assert boxes[a][0] >= 0 and boxes[a][1] >= 0 and boxes[a][2] <= 640 and boxes[a][3] <= 480
        for b in range(a):
            p, q = boxes[a], boxes[b]
            assert min(p[2], q[2]) <= max(p[0], q[0]) or min(p[3], q[3]) <= max(p[1], q[1]), (a, b, p, q)
    # the chosen's label goes first, just above its mask
    top = np.flatnonzero(masks[5].any(axis=1))[0] * 4
    assert top - 20 < boxes[5][3] <= top


def test_support_captions_are_whole():
    """A support's key is written whole under its tile, broken after '/' (not cut to '..0001#3')."""
    key = "scene_0004/kinect/0001#3"
    lines = viz.break_text(key, viz.TILE)
    assert "".join(lines) == key and len(lines) > 1
    assert all(viz.text_width(line, viz.CAPTION_SCALE) <= viz.TILE for line in lines)
    assert lines[0] == "scene_0004/kinect/"
    assert viz.break_text("short", viz.TILE) == ["short"]
    rgb = np.full((120, 160, 3), 80, np.uint8)
    mask = np.zeros((120, 160), bool)
    mask[40:80, 50:90] = True
    one_line = viz.episode_figure(rgb, [mask], 0, None, [(rgb, mask)] * 5, support_labels=["s"] * 5)
    keys = viz.episode_figure(rgb, [mask], 0, None, [(rgb, mask)] * 5, support_labels=[key] * 5)
    assert keys.shape[0] == one_line.shape[0] + (len(lines) - 1) * viz.CAPTION_STEP


def test_the_report_keeps_to_its_byte_budget(pipeline, demo_frames):
    """Every episode picture of a report is WebP, the worst at full size and the rest as
    thumbnails; together they take at most EPISODE_BYTES a picture (what keeps the demo's report,
    4 runs x 16 pictures, under 5 MB), measured on the test run's 160x120 frames and on a picture
    of the demo's 320x240 frames drawn both ways."""
    from sgcli.report import page as report_page

    out = pipeline["tmp"] / "report-budget"
    write_report(pipeline["dataset"], pipeline["results"] / "results-10i-s0+heads-cpu.json", pipeline["paths"],
                 out, samples=8, failures=8, seed=0)  # fmt: skip
    pictures = sorted((out / "images").glob("*-ep*"))
    charts = sorted((out / "images").glob("*.png"))
    assert pictures and all(p.suffix == ".webp" for p in pictures)
    assert {p.name.endswith("-thumb.webp") for p in pictures} == {True, False}
    assert sum(p.stat().st_size for p in pictures) <= len(pictures) * report_page.EPISODE_BYTES
    assert sum(p.stat().st_size for p in charts) <= report_page.CHART_BYTES  # one run
    # at the demo's frame size: a full picture and a thumbnail within two pictures' budget
    query, support = demo_frames
    masks = [query.instance_mask(i) for i in sorted(query.instance_classes)]
    target = sorted(query.instance_classes)[0]
    heat = cv2.GaussianBlur(masks[0].astype(np.float32), (0, 0), 6)
    rects = query.grasps.rects[query.grasps.instance_ids == target]
    args = (query.rgb, masks, 0, heat / heat.max(), [(support.rgb, support.instance_mask(sorted(support.instance_classes)[0]))])
    lines = ["similarity 0.9 | mask IoU 0.9 | A_sem hit | A_semGR hit"] * 7
    sizes = []
    for scale in (None, report_page.thumbnail_scale(240, 320)):
        figure = viz.episode_figure(*args, rects[0], rects, masks[0], "title", lines, scale=scale)
        sizes.append(report_page.write_picture(out / f"demo-size-{scale}.webp", figure))
    assert sizes[1] < sizes[0] <= 2 * report_page.EPISODE_BYTES - sizes[1], sizes


def test_the_report_says_what_applies(pipeline):
    """The report links docs/visualize.md, leaves out configuration fields that do not apply
    (``grasp_assignment: None`` of GraspNet), and says why A_sem rule equals A_sem when it does."""
    from sgcli.report import page as report_page

    out = pipeline["tmp"] / "report-says"
    text = write_report(pipeline["dataset"], pipeline["results"] / "results-10i-s0+heads-cpu.json",
                        pipeline["paths"], out, samples=1, failures=1).read_text()  # fmt: skip
    link = re.search(r"<a href='(file://[^']+)'>docs/visualize.md</a>", text)
    assert link and link.group(1).endswith("/docs/visualize.md")
    assert "grasp_assignment" not in text and "None" not in re.sub(r"<details>.*?</details>", "", text, flags=re.S)
    config = report_page.config_section({"dataset": "graspnet", "grasp_assignment": None, "folds": [None], "heads": None})
    assert "grasp_assignment" not in "".join(config) and "folds" not in "".join(config)
    assert "heads" in "".join(config) and "none" in "".join(config)

    def plan(pairs):
        rows = [{"a_sem": a, "a_sem_rule": b} for a, b in pairs]
        run = {"split": "similar", "fold": None, "shots": 1, "episodes": len(rows), "miou": 0.5,
               "a_sem": np.mean([a for a, _ in pairs]), "a_sem_rule": np.mean([b for _, b in pairs])}  # fmt: skip
        return report_page.RunPlan(run, "t", None, rows, [], [])

    same = "".join(report_page.metrics_section([plan([(True, True), (False, False)])]))
    assert "A_sem and A_sem rule agree in all 2 episodes" in same and "ground-truth rectangles" in same
    differ = "".join(report_page.metrics_section([plan([(True, False), (False, False)])]))
    assert "agree in all" not in differ


def test_a_chart_of_fewer_than_three_bars_is_a_table():
    from sgcli.report import page as report_page

    rows = [{"class_id": c, "mask_iou": 0.5, "a_sem": True, "a_sem_gr": False} for c in (1, 2)]
    run = {"split": "similar", "fold": None, "shots": 1, "class_iou": {"1": 0.25, "2": 0.75}}
    charts = {c.name: c for c in report_page._run_charts(run, rows, "t", {1: "mug"})}
    assert charts["t-class-iou.png"].as_table and charts["t-class-grasp.png"].as_table
    assert not charts["t-iou-histogram.png"].as_table  # 10 bins
    table = charts["t-class-iou.png"].html()
    assert "<td class='l'>1 mug</td><td>25.0</td>" in table and "75.0" in table
    grasp = charts["t-class-grasp.png"].html()
    assert "<th>A_sem</th><th>A_semGR</th>" in grasp and "<td>100.0</td><td>0.0</td>" in grasp
    run["class_iou"]["3"] = 0.5
    assert not {c.name: c for c in report_page._run_charts(run, rows, "t", {})}["t-class-iou.png"].as_table
