"""FSG-Net's target and model choices (issue 11 item 1) and their sgcli alternatives."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sgcli.errors import ConfigError
from sgcli.grasp.bins import Bins
from sgcli.grasp.checkpoint import HeadsCheckpoint
from sgcli.grasp.heads import build_head, get_preset
from sgcli.grasp.targets import TargetRules, WorkGrid, grasp_targets, select_grasps
from sgcli.grasp.train import augment


def test_width_classes_fsg_and_sgcli():
    fsg, old = Bins(width_classes="fsg"), Bins(width_classes="sgcli")
    widths = np.array([5.0, 10.0, 149.0, 150.0, 200.0])
    assert fsg.width_class(widths).tolist() == [0, 1, 14, 15, 15]  # class 0 = background and [0, 10)
    assert old.width_class(widths).tolist() == [1, 2, 15, 15, 15]  # class 0 = background only
    assert fsg.width_centre(np.array([1, 15])).tolist() == [15.0, 155.0]
    assert old.width_centre(np.array([1, 15])).tolist() == [5.0, 145.0]
    assert fsg.width_weights()[0] == pytest.approx(0.1) and len(fsg.width_weights()) == 16
    with pytest.raises(ConfigError, match="--width-classes"):
        Bins.for_widths((150.0, "mm"), "nope")


def test_fsg_patch_is_half_the_sgcli_one():
    grid = WorkGrid.for_frame(240, 320, 320)
    bins = Bins(width_max=90.0, width_unit="px")
    rect = np.array([[160.0, 120.0, 0.3, 60.0, 40.0]])
    areas = {}
    for patch in ("fsg", "sgcli"):
        q, _, _, _ = grasp_targets(rect, np.full(1, 0.5), rect[:, 3], grid, bins, rules=TargetRules(patch=patch))
        areas[patch] = int(q.sum())
    assert areas["fsg"] == pytest.approx(areas["sgcli"] / 2, rel=0.2), areas


def test_maps_from_every_object_leave_quality_to_the_target():
    grid = WorkGrid.for_frame(120, 160, 160)
    bins = Bins(width_max=90.0, width_unit="px")
    rects = np.array([[40.0, 40.0, 0.0, 30.0, 20.0], [120.0, 80.0, 1.0, 30.0, 20.0]])
    is_target = np.array([True, False])
    ids = np.array([1, 2])
    for maps, other_drawn in (("all", True), ("target", False)):
        q, a, w, labelled = grasp_targets(rects, np.full(2, 0.5), rects[:, 3], grid, bins, is_target=is_target,
                                          object_ids=ids, rules=TargetRules(maps=maps))  # fmt: skip
        assert q[40, 40] == 1 and q[80, 120] == 0
        # the labelled region (``--loss-region labelled``): every drawn patch, the target's included
        assert labelled[40, 40] == 1 and labelled[80, 120] == other_drawn and labelled[5, 5] == 0
        assert (labelled >= q).all()
        assert (a[80, 120] == bins.angle_class(np.array(1.0))) == other_drawn
        assert (w[80, 120] > 0) == other_drawn


def test_stride_selection_filters_scores_then_subsamples():
    scores = np.r_[np.full(900, 0.5), np.full(50, 1.05)]  # the last 50 fail FSG-Net's < 1.0 filter
    ids = np.zeros(950, np.int64)
    chosen = select_grasps(scores, ids, "stride")
    assert chosen.tolist() == list(range(0, 900, 3))
    top = select_grasps(scores, ids, "top")
    assert len(top) == 300 and set(range(900, 950)) <= set(top.tolist())  # the best scores


def test_rotating_augmentations_keep_the_rectangles_on_the_image():
    h, w = 120, 160
    depth = np.full((h, w), 0.6, np.float32)
    depth[28:33, 98:103] = 0.5  # a marker under the grasp centre
    heat = np.zeros((h, w), np.float32)
    rects = np.array([[100.0, 30.0, 0.4, 20.0, 10.0]])
    extra = np.array([[0.5, 20.0, 1.0, 1.0]])
    for mode in ("fsg", "rotate", "flip"):
        for seed in range(5):
            d, _, r, e = augment(depth, heat, rects, extra, np.random.default_rng(seed), mode)
            if len(r):
                x, y = int(round(r[0, 0])), int(round(r[0, 1]))
                assert d[y, x] == pytest.approx(0.5), (mode, seed)
                assert e.shape == (len(r), 4)
    # fsg: rotations within +-5 degrees, zoom 1-1.35
    d, _, r, _ = augment(depth, heat, rects, extra, np.random.default_rng(0), "fsg")
    assert abs(math.remainder(r[0, 2] - 0.4, math.pi)) <= math.radians(5) + 1e-9
    assert 20.0 <= r[0, 3] <= 27.0 + 1e-9


def test_bilinear_heads_are_lighter_and_old_checkpoints_keep_their_rules(tmp_path):
    bilinear, transposed = get_preset("cpu"), get_preset("cpu", "transposed")
    assert bilinear.upsample == "bilinear"
    count = lambda p: sum(x.numel() for x in build_head("angle", p, 18).parameters())  # noqa: E731
    assert count(bilinear) < count(transposed)
    out = build_head("angle", bilinear, 18)(torch.zeros(1, 2, 32, 48))
    assert out.shape == (1, 18, 32, 48)
    with pytest.raises(ConfigError, match="--upsample"):
        get_preset("cpu", "nearest")
    # a checkpoint written before the options: no upsample, width_classes, targets, augmentation
    ck = HeadsCheckpoint(transposed, Bins(width_classes="sgcli"), "graspnet", "candidate")
    ck.save(tmp_path / "old.pt")
    data = torch.load(tmp_path / "old.pt", weights_only=True)
    del data["preset"]["upsample"], data["bins"]["width_classes"], data["targets"], data["augmentation"]
    torch.save(data, tmp_path / "old.pt")
    old = HeadsCheckpoint.load(tmp_path / "old.pt")
    assert old.preset.upsample == "transposed" and old.bins.width_classes == "sgcli"
    assert old.targets == {"patch": "sgcli", "maps": "target", "selection": "top"} and old.augmentation == "flip"
