"""Metrics against hand-computed cases, and COCO against pycocotools run directly."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from sgcli.metrics.coco import CocoCollector, coco_metrics
from sgcli.metrics.grasping import fsgnet_patches, grasp_hits, paired_comparison, patch_hit
from sgcli.metrics.segmentation import IoUAccumulator, mask_iou
from sgcli.structures import rle as rle_utils


def box(h, w, y0, y1, x0, x1):
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


def test_miou_accumulates_per_class_not_per_episode():
    acc = IoUAccumulator()
    # Class 1, episode a: a big object predicted exactly (I=100, U=100).
    acc.add(1, box(20, 20, 0, 10, 0, 10), box(20, 20, 0, 10, 0, 10))
    # Class 1, episode b: a tiny object missed (I=0, U=1).
    acc.add(1, np.zeros((20, 20), bool), box(20, 20, 15, 16, 15, 16))
    # Class 2: half of a 2x10 object (I=10, U=20).
    acc.add(2, box(20, 20, 0, 1, 0, 10), box(20, 20, 0, 2, 0, 10))
    per_class = acc.class_iou()
    assert per_class[1] == pytest.approx(100 / 101) and per_class[2] == pytest.approx(0.5)
    assert acc.miou() == pytest.approx((100 / 101 + 0.5) / 2)
    per_episode_mean = np.mean([1.0, 0.0, 0.5])
    assert abs(acc.miou() - per_episode_mean) > 0.2  # the accumulated one is what is reported
    # FB-IoU: accumulated foreground and background over all episodes.
    fg = (100 + 0 + 10) / (100 + 1 + 20)
    bg = (300 + 399 + 380) / (300 + 400 + 390)
    assert acc.fb_iou() == pytest.approx((fg + bg) / 2)
    assert mask_iou(np.zeros((2, 2), bool), np.zeros((2, 2), bool)) == 1.0


def test_grasp_hits_hand_cases():
    gt = np.array([[100.0, 100.0, 0.0, 40.0, 20.0]])
    assert grasp_hits(np.array([105.0, 100.0, math.radians(20), 40.0, 20.0]), gt) == (True, True)
    # Centre inside but 40 degrees off: A_sem only.
    assert grasp_hits(np.array([100.0, 100.0, math.radians(40), 40.0, 20.0]), gt) == (True, False)
    # Same angle, shifted out of the rectangle: neither.
    assert grasp_hits(np.array([100.0, 140.0, 0.0, 40.0, 20.0]), gt) == (False, False)
    # +89 vs -89 degrees is 2 degrees apart.
    gt_vertical = np.array([[50.0, 50.0, math.radians(89), 40.0, 20.0]])
    assert grasp_hits(np.array([50.0, 50.0, math.radians(-89), 40.0, 20.0]), gt_vertical) == (True, True)
    assert grasp_hits(None, gt) == (False, False)
    assert grasp_hits(gt[0], np.zeros((0, 5))) == (False, False)


def test_paired_comparison_is_the_exact_mcnemar_test():
    """Counts of the discordant pairs, and the two-sided binomial test (p = 1/2) on them: scipy's
    binomtest, and for small counts the sum of exact binomial coefficients."""
    from scipy.stats import binomtest

    rng = np.random.default_rng(3)
    cases = ((100, 0.72, 0.76), (100, 0.89, 0.67), (40, 0.5, 0.5), (7, 1.0, 0.0), (0, 0.5, 0.5), (100_000, 0.5, 0.51))
    for n, p_first, p_second in cases:
        first, second = rng.random(n) < p_first, rng.random(n) < p_second
        c = paired_comparison(first.tolist(), second.tolist())
        assert c["first_only"] == int((first & ~second).sum()) and c["second_only"] == int((second & ~first).sum())
        assert c["both"] == int((first & second).sum()) and c["neither"] == int((~first & ~second).sum())
        discordant = c["first_only"] + c["second_only"]
        expected = binomtest(c["first_only"], discordant, 0.5).pvalue if discordant else 1.0
        assert math.isclose(c["p_value"], expected, rel_tol=1e-9)
        if discordant <= 200:
            small = min(c["first_only"], c["second_only"])
            exact = min(1.0, 2 * sum(math.comb(discordant, i) for i in range(small + 1)) / 2**discordant)
            assert math.isclose(c["p_value"], exact, rel_tol=1e-9)
        assert paired_comparison(second.tolist(), first.tolist())["p_value"] == c["p_value"]
    # 5 against 9 of 14 discordant pairs, by hand: 2 x (1 + 14 + 91 + 364 + 1001 + 2002) / 2^14
    hand = paired_comparison([True] * 5 + [False] * 9, [False] * 5 + [True] * 9)
    assert math.isclose(hand["p_value"], 2 * 3473 / 16384)
    with pytest.raises(ValueError, match="per episode"):
        paired_comparison([True], [True, False])


def test_a_sem_fsgnet_patch_rule_is_the_compact_patch():
    """FSG-Net's semantic hit: the centre in a patch of a sixth of the opening and half the jaw."""
    gt = np.array([[100.0, 100.0, 0.0, 60.0, 20.0]])  # opening along x: 60 px; jaws 20 px
    # the patch spans x in [95, 105] (60/6) and y in [95, 105] (20/2)
    np.testing.assert_allclose(fsgnet_patches(gt), [[100.0, 100.0, 0.0, 10.0, 10.0]])
    inside_rect_only = np.array([120.0, 100.0, 0.0, 40.0, 20.0])  # in the rectangle, out of the patch
    assert grasp_hits(inside_rect_only, gt)[0] and not patch_hit(inside_rect_only, gt)
    assert patch_hit(np.array([104.0, 104.0, 0.0, 40.0, 20.0]), gt)
    assert not patch_hit(np.array([100.0, 106.0, 0.0, 40.0, 20.0]), gt)
    # rotated by 90 degrees (opening along y on screen): the patch turns with it
    vertical = np.array([[100.0, 100.0, math.pi / 2 - 1e-9, 60.0, 20.0]])
    assert patch_hit(np.array([100.0, 104.0, 0.0, 1.0, 1.0]), vertical)
    assert not patch_hit(np.array([100.0, 108.0, 0.0, 1.0, 1.0]), vertical)
    assert patch_hit(np.array([104.0, 100.0, 0.0, 1.0, 1.0]), vertical)
    assert not patch_hit(None, gt) and not patch_hit(gt[0], np.zeros((0, 5)))

def fill_collector(collector: CocoCollector, n: int, seed: int = 0) -> CocoCollector:
    rng = np.random.default_rng(seed)
    for i in range(n):
        gt_masks = [box(60, 80, 10 + i % 20, 30 + i % 20, 5, 25), box(60, 80, 35, 55, 40 + i % 9, 70)]
        shift = int(rng.integers(0, 12))
        pred = box(60, 80, 10 + i % 20 + shift, 30 + i % 20 + shift, 5, 25) if i % 4 else None
        collector.add(f"frame{i}", 3 if i % 2 else 4, gt_masks, None if pred is None else rle_utils.encode(pred)[0], float(rng.random()))
        if i % 5 == 0:  # a skipped pair: ground truth, no detection
            collector.add_missed(f"frame{i}", 5, [box(60, 80, 0, 20, 0, 20)])
    return collector


@pytest.mark.parametrize("chunk", [1, 4, 7, 1000])
def test_chunked_coco_equals_one_pycocotools_run_on_the_written_files(tmp_path, chunk):
    # Chunks of 1 hold images without any detection (loadRes refuses an empty list); every
    # chunk size gives the numbers of one COCOeval over the whole files, bit for bit.
    collector = fill_collector(CocoCollector({3: "mug", 4: "ball"}, chunk_images=chunk), 40)
    gt_path, dt_path = collector.write(tmp_path)
    assert collector.metrics() == coco_metrics(gt_path, dt_path)
    # the files are what json.dumps writes, whole (ids numbered over the run, not the chunk)
    gt = json.loads(gt_path.read_text())
    assert json.dumps(gt) == gt_path.read_text() and gt == collector.ground_truth()
    assert [a["id"] for a in gt["annotations"]] == list(range(1, len(gt["annotations"]) + 1))
    assert [c["id"] for c in gt["categories"]] == [3, 4, 5]
    assert json.dumps(json.loads(dt_path.read_text())) == dt_path.read_text()
    collector.close()


def test_chunked_coco_without_any_detection_is_zero(tmp_path):
    collector = CocoCollector(chunk_images=2)
    for i in range(3):
        collector.add_missed(f"frame{i}", 1, [box(60, 80, 0, 20, 0, 20)])
    gt_path, dt_path = collector.write(tmp_path)
    assert collector.metrics() == coco_metrics(gt_path, dt_path) == {"AP": 0.0, "AP50": 0.0, "AR1": 0.0}


def test_coco_matches_pycocotools_on_the_same_files(tmp_path):
    collector = fill_collector(CocoCollector({3: "mug", 4: "ball"}), 12)
    gt_path, dt_path = collector.write(tmp_path)
    ours = coco_metrics(gt_path, dt_path)
    gt = COCO(str(gt_path))
    dt = gt.loadRes(json.loads(dt_path.read_text()))
    direct = COCOeval(gt, dt, iouType="segm")
    direct.evaluate()
    direct.accumulate()
    direct.summarize()
    assert ours == {"AP": direct.stats[0], "AP50": direct.stats[1], "AR1": direct.stats[6]}
    assert 0 < ours["AP50"] <= 1


def pfenet_miou(episodes, fold_classes):
    """PFENet's test loop: I and U summed per class, IoU = I / (U + 1e-10), mean over
    every class of the fold (a class without episode has I = U = 0: IoU 0)."""
    inter = {c: 0 for c in fold_classes}
    union = {c: 0 for c in fold_classes}
    for c, pred, gt in episodes:
        inter[c] += int(np.logical_and(pred, gt).sum())
        union[c] += int(np.logical_or(pred, gt).sum())
    return float(np.mean([inter[c] / (union[c] + 1e-10) for c in fold_classes]))


def test_miou_over_the_fold_scores_an_absent_class_zero_as_pfenet():
    episodes = [
        (1, box(20, 20, 0, 10, 0, 10), box(20, 20, 0, 10, 0, 10)),
        (2, box(20, 20, 0, 1, 0, 10), box(20, 20, 0, 2, 0, 10)),
    ]
    acc = IoUAccumulator()
    for c, pred, gt in episodes:
        acc.add(c, pred, gt)
    fold = (1, 2, 3)  # class 3: no episode sampled
    assert acc.absent(fold) == [3]
    assert acc.miou(fold) == pytest.approx(pfenet_miou(episodes, fold)) == pytest.approx(0.5)
    assert acc.miou() == pytest.approx(0.75)  # --miou-classes seen: sgcli's earlier rule
    assert acc.absent((1, 2)) == [] and acc.miou((1, 2)) == acc.miou()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_failed_part_write_is_one_error_and_closing_after_it_is_quiet():
    # /dev/full fails every write: the short image line fails in add, stays in its buffer, and
    # would fail again when the file is closed or collected; the collector closes its files at
    # the failure and discards it
    from sgcli.errors import SgcliError

    collector = CocoCollector()
    collector._parts["images"].close()
    collector._parts["images"] = open("/dev/full", "w+", buffering=1)
    with pytest.raises(SgcliError, match="cannot hold the COCO files' parts"):
        collector.add("frame0", 1, [box(60, 80, 0, 20, 0, 20)], None, 0.0)
    assert all(handle.closed for handle in collector._parts.values())
    collector.close()  # again: nothing raised
