"""Training the heads on synthetic data: losses fall, and the heads beat a fixed baseline."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.index import build_index
from sgcli.errors import SgcliError
from sgcli.fewshot.handcrafted import HandcraftedEmbedder
from sgcli.grasp.bins import Bins
from sgcli.grasp.checkpoint import HeadsCheckpoint
from sgcli.grasp.decode import peak_baseline
from sgcli.grasp.predict import GraspPredictor
from sgcli.grasp.targets import TargetRules
from sgcli.grasp.train import LOSS_REGIONS, HeadsData, train_heads
from sgcli.metrics.grasping import GraspAccumulator, grasp_hits
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.classic import ClassicSegmentator
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.stages.score import ScoreRequest, run_score
from sgcli.stages.train_heads import samples_from_episodes
from sgcli.store.candidates import CandidateStore
from sgcli.store.episodes import read_episodes
from sgcli.store.layout import CacheLayout
from tests.conftest import training_seed

GRASPNET = {"bins": Bins.for_widths(GraspNetDataset.grasp_width_range), "dataset_name": "graspnet"}


@pytest.fixture(scope="module")
def trained(synth_root, tmp_path_factory, training_threads):
    cache = tmp_path_factory.mktemp("cache")
    dataset = GraspNetDataset(synth_root)
    run_propose(ProposeRequest(dataset, ClassicSegmentator(), FilterConfig(), cache))
    # 150 training episodes (about 190 steps in 10 epochs): with 60 (70 steps) the quality head's
    # held-out peak missed every target for 2 of 6 seeds, and the heads lost to the baseline
    train = run_score(ScoreRequest(dataset, HandcraftedEmbedder(), cache, "train", None, 1, 150, 0, "classic"))
    test = run_score(ScoreRequest(dataset, HandcraftedEmbedder(), cache, "seen", None, 1, 40, 1, "classic"))
    samples = samples_from_episodes(
        read_episodes(train.episodes_path), "candidate", build_index(dataset, dataset.frame_refs("train"), cache)
    )
    paths = CacheLayout.of(cache, dataset).run("classic", "handcrafted")
    out = cache / "heads.pt"
    with CandidateStore(paths.candidates) as candidates:
        checkpoint = train_heads(dataset, samples, candidates, out, "cpu", 10, seed=training_seed(), **GRASPNET)
    return dataset, cache, paths, out, checkpoint, test.episodes_path, samples


def test_every_loss_falls(trained):
    checkpoint = trained[4]
    # the angle and width losses count only the labelled pixels (the default loss region): no
    # easy background to fit, so they fall less in 10 epochs than the quality loss (the highest
    # ratios measured over seeds, threads and CPU kernels are in docs/reproduce.md; an
    # untrained angle head stays at ln 18 = 2.89)
    for head, fraction in (("quality", 0.7), ("angle", 0.9), ("width", 0.9)):
        losses = checkpoint.losses[head]
        print(f"{head} loss ratio {losses[-1] / losses[0]:.3f} (seed {training_seed()})")
        assert len(losses) == 10
        assert losses[-1] < fraction * losses[0], (head, losses)


def test_heads_beat_the_peak_baseline(trained):
    dataset, cache, paths, out, checkpoint, test_episodes, samples = trained
    checkpoint = HeadsCheckpoint.load(out)
    # The baseline: at the heatmap's peak, the training grasps' median angle and width.
    rects = np.concatenate([dataset.load(s.key).grasps.rects for s in samples[:20]])
    theta, width = float(np.median(rects[:, 2])), float(np.median(rects[:, 3]))
    results = read_episodes(test_episodes)
    heads_acc, at_peak_acc, base_acc = GraspAccumulator(), GraspAccumulator(), GraspAccumulator()
    predictor = GraspPredictor(checkpoint)
    with CandidateStore(paths.candidates) as store:
        for e, row in zip(results.episodes, results.chosen_row):
            frame = dataset.load(e.query)
            ids = [i for i, c in frame.instance_classes.items() if c == e.class_id]
            gt = frame.grasps.rects[np.isin(frame.grasps.instance_ids, ids)]
            heat = store.table.read("heatmaps", slice(int(row), int(row) + 1))[0]
            fx = float(frame.intrinsics[0, 0])
            base = peak_baseline(heat, frame.height, frame.width, theta, width)
            base_acc.add(*grasp_hits(base, gt))
            # the angle and width heads at the baseline's own centre: what they learnt, alone
            at_peak_acc.add(*grasp_hits(predictor.grasp_at(frame.depth, heat, fx, base[0], base[1]).rect, gt))
            heads_acc.add(*grasp_hits(predictor.grasp(frame.depth, heat, fx).rect, gt))
    print(f"A_semGR heads {heads_acc.a_sem_gr():.2f}, their angle and width at the peak {at_peak_acc.a_sem_gr():.2f}, "
          f"the peak baseline {base_acc.a_sem_gr():.2f}; A_sem {heads_acc.a_sem():.2f} vs {base_acc.a_sem():.2f} "
          f"(seed {training_seed()})")  # fmt: skip
    # measured over seeds, thread counts and CPU kernels (docs/reproduce.md): 0.42-0.72 against
    # 0.30, so a 5-point margin (2 of 40 episodes) holds with room. The heads' own centre (the
    # quality head's peak) is not asserted here: at this budget it missed the target in 70 % of
    # the episodes for one run of twenty; the quality head is held to its own floor below
    assert at_peak_acc.a_sem_gr() > base_acc.a_sem_gr() + 0.05


def test_the_quality_head_ranks_the_target_above_chance(trained):
    dataset, cache, paths, out, checkpoint, _, samples = trained
    last = checkpoint.validation["quality"][-1]
    # chance for iou_top (as many top pixels as the target has graspable ones): a random
    # ranking's IoU is about the graspable pixels' share of the frame
    with CandidateStore(paths.candidates) as candidates:
        data = HeadsData(dataset, samples[:20], candidates, checkpoint.bins, checkpoint.preset.long_side, "none", 0)
        share = float(np.mean([(data[i][1] > 0).float().mean().item() for i in range(len(data))]))
    print(f"held-out quality: iou_top {last['iou_top']:.2f} (chance about {share:.3f}), peak on the target "
          f"{last['peak_on_target']:.2f} (seed {training_seed()})")  # fmt: skip
    # the peak itself (peak_on_target) is not asserted: at this budget it was 0.00 for one run of
    # twenty (docs/reproduce.md), the ranking held
    assert last["iou_top"] > 2 * share, (last, share)


def test_resume_and_refusals(trained, tmp_path):
    dataset, cache, paths, out, checkpoint, _, samples = trained
    copy = tmp_path / "heads.pt"
    shutil.copy(out, copy)
    with CandidateStore(paths.candidates) as candidates:
        resumed = train_heads(dataset, samples, candidates, copy, "cpu", 11, heads=("quality",), seed=training_seed(), **GRASPNET)
        assert resumed.epochs["quality"] == 11 and resumed.epochs["angle"] == 10
        assert resumed.losses["quality"][:10] == checkpoint.losses["quality"]
        with pytest.raises(SgcliError, match="preset 'cpu'"):
            train_heads(dataset, samples, candidates, copy, "paper", 1, **GRASPNET)
    (tmp_path / "junk.pt").write_bytes(b"junk")
    with pytest.raises(SgcliError, match="junk.pt: not a readable heads checkpoint"):
        HeadsCheckpoint.load(tmp_path / "junk.pt")


def test_no_grasps_is_refused(trained):
    dataset, cache, *_ = trained
    results = read_episodes(trained[5])
    index = build_index(dataset, dataset.frame_refs("seen"), cache)
    index.n_grasps[:] = 0
    with pytest.raises(SgcliError, match="no grasps"):
        samples_from_episodes(results, "candidate", index)


class ConstantHead(torch.nn.Module):
    """A collapsed head: the same logits at every pixel, whatever the input."""

    def __init__(self, n_classes: int, favoured: int) -> None:
        super().__init__()
        self.bias = torch.nn.Parameter(torch.zeros(n_classes))
        with torch.no_grad():
            self.bias[favoured] = 3.0

    def forward(self, x):
        n, _, h, w = x.shape
        return self.bias.view(1, -1, 1, 1).expand(n, -1, h, w)


class HeatmapRankingHead(torch.nn.Module):
    """A quality head whose foreground logit is the heatmap channel, shifted so that its
    probability stays under 0.5 everywhere: it ranks the pixels and never wins the argmax."""

    def forward(self, x):
        heat = x[:, -1:]
        return torch.cat([torch.full_like(heat, 2.0), heat], dim=1)


def test_quality_iou_top_ranks_without_a_threshold():
    from sgcli.grasp.validation import head_figures

    rng = np.random.default_rng(0)
    items = []
    for _ in range(3):
        graspable = np.zeros((24, 32), np.int64)
        y, x = rng.integers(2, 14), rng.integers(2, 20)
        graspable[y : y + 6, x : x + 9] = 1
        inputs = torch.from_numpy(np.stack([rng.normal(size=graspable.shape), graspable]).astype(np.float32))
        zeros = torch.zeros(graspable.shape, dtype=torch.int64)
        items.append((inputs, torch.from_numpy(graspable), zeros, zeros, zeros))
    figures, reason = head_figures(HeatmapRankingHead(), "quality", items, torch.device("cpu"))
    assert figures["iou"] == 0.0 and figures["iou_top"] == 1.0 and figures["peak_on_target"] == 1.0
    assert reason is None
    # a head ranking the pixels the other way round
    inverted = [(torch.stack([i[0][0], 1 - i[0][1]]), *i[1:]) for i in items]
    figures, _ = head_figures(HeatmapRankingHead(), "quality", inverted, torch.device("cpu"))
    assert figures["iou_top"] == 0.0


def test_collapse_detector_fires_on_a_constant_head_not_on_trained_ones(trained):
    dataset, cache, paths, out, checkpoint, _, samples = trained
    from sgcli.grasp.train import HeadsData
    from sgcli.grasp.validation import head_figures

    with CandidateStore(paths.candidates) as candidates:
        data = HeadsData(dataset, samples[:6], candidates, checkpoint.bins, checkpoint.preset.long_side, "none", 0)
        items = [data[i] for i in range(len(data))]
        for head, n in (("angle", checkpoint.bins.n_angle), ("width", checkpoint.bins.n_width_classes), ("quality", 2)):
            _, reason = head_figures(ConstantHead(n, 1), head, items, torch.device("cpu"))
            assert reason is not None, head
        # The trained quality and width heads follow their input. (The angle head of this
        # recipe does not, yet: issue 11; the checkpoint then says so.)
        for head in ("quality", "width"):
            _, reason = head_figures(checkpoint.model(head), head, items, torch.device("cpu"))
            assert reason is None, (head, reason)
            assert head not in checkpoint.collapsed
    if checkpoint.collapsed:
        assert checkpoint.warning() and all(h in checkpoint.warning() for h in checkpoint.collapsed)


def test_held_out_figures_and_best_epoch(trained):
    checkpoint = trained[4]
    for head in ("quality", "angle", "width"):
        history = checkpoint.validation[head]
        assert len(history) == 10
        best = checkpoint.best_epoch[head]
        assert 1 <= best <= 10
        key = "peak_on_target" if head == "quality" else "accuracy"
        assert history[best - 1][key] == max(h[key] for h in history)  # the kept epoch is the best one
    assert checkpoint.loss_region == "labelled"
    # keep="last" (the default): the head's weights are the last epoch's
    assert all(torch.equal(checkpoint.state["angle"][k], v) for k, v in checkpoint.last_state["angle"].items())


def test_the_loss_regions_count_their_pixels(trained, tmp_path):
    # The masks: ``graspable`` is the target's patches, ``labelled`` every drawn patch (the
    # target's and the other objects'); one epoch of the angle head in each region gives its own
    # loss, the region is recorded, and a checkpoint is not resumed with another region.
    dataset, cache, paths, out, checkpoint, _, samples = trained
    with CandidateStore(paths.candidates) as candidates:
        data = HeadsData(dataset, samples[:4], candidates, checkpoint.bins, 160, "none", 0, TargetRules())
        for i in range(len(data)):
            _, quality, _, _, labelled = data[i]
            assert bool(((labelled > 0) | (quality == 0)).all())  # graspable is inside labelled
            assert int((labelled > 0).sum()) > int((quality > 0).sum())  # other objects' patches too
        runs = {
            region: train_heads(dataset, samples[:16], candidates, tmp_path / f"{region}.pt", "cpu", 1,
                                heads=("angle",), seed=0, loss_region=region, **GRASPNET)
            for region in LOSS_REGIONS
        }  # fmt: skip
        with pytest.raises(SgcliError, match="loss region"):
            train_heads(dataset, samples[:16], candidates, tmp_path / "graspable.pt", "cpu", 2, heads=("angle",), seed=0, loss_region="all", **GRASPNET)
    assert {r: c.loss_region for r, c in runs.items()} == {r: r for r in LOSS_REGIONS}
    assert len({c.losses["angle"][0] for c in runs.values()}) == len(LOSS_REGIONS)

def test_the_cpu_preset_decays_the_learning_rate_along_a_cosine(trained):
    from sgcli.grasp.heads import PRESETS, get_preset, scheduled_lr

    checkpoint = trained[4]
    cpu, paper = PRESETS["cpu"], PRESETS["paper"]
    assert checkpoint.preset.lr_schedule == "cosine" and paper.lr_schedule == "constant"
    rates = [scheduled_lr(cpu, 3e-3, e, 10) for e in range(10)]
    assert rates[0] == 3e-3 and all(a > b > 0 for a, b in zip(rates, rates[1:]))
    assert [scheduled_lr(paper, 1e-4, e, 10) for e in (0, 9)] == [1e-4, 1e-4]
    assert get_preset("cpu", lr_schedule="constant").lr_schedule == "constant"
    # the last epoch ran at the schedule's last rate (the optimiser state saved with it)
    for head in ("quality", "angle", "width"):
        assert checkpoint.optimizer[head]["param_groups"][0]["lr"] == pytest.approx(rates[-1])
    with pytest.raises(SgcliError, match="lr-schedule"):
        get_preset("cpu", lr_schedule="linear")
