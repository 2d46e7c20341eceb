"""Floors on the real labelled RGB-D frames (issue 25; the measures in tests/realdata/labelled.py).

The floors keep what is reached, a little below the figures measured (the
figures: docs/propose.md and docs/experiments/grasp.md; ``benchmarks/bench_realframes.py``
prints them per frame). A change that loses on these frames fails here.
"""

from __future__ import annotations

import pytest

from sgcli.pipeline import Pipeline
from tests.realdata import labelled as L


@pytest.fixture(scope="module")
def frames(realdata):
    found = L.labelled_frames(realdata)
    assert len(found) >= 4, [f.key for f in found]  # 2 GraspNet views, 2 M2T2 frames
    return found


def test_the_frames_hold_what_the_measures_need(frames):
    graspnet = [f for f in frames if len(f.frame.grasps.rects)]
    assert len(graspnet) == 2 and all(len(f.frame.grasps.rects) > 600 for f in graspnet)
    objects = sum(len(f.identity) for f in frames)
    assert objects == 42
    # every object but the toy plane's parts that M2T2 labelled in one frame only (named after
    # their frame) has its support picture from another frame
    same = [(f.key, f.identity[i]) for at, f in enumerate(frames) for i in f.identity
            if L.support_for(frames, at, i)[1] == "same frame"]  # fmt: skip
    assert len(same) == 4 and all(name.startswith(key.replace("/", "-") + "_") for key, name in same), same


def test_the_search_grasps_true_masks_without_a_wrong_refusal(frames):
    search = L.first_grasps_on_truth(frames, Pipeline(grasp_rule="search"))
    axis = L.first_grasps_on_truth(frames, Pipeline(grasp_rule="axis"))
    assert len(search) == len(axis) == 15
    hits = {name: sum(bool(r[2]) for r in rows) for name, rows in (("search", search), ("axis", axis))}
    wrong = {name: sum(r[3] for r in rows) for name, rows in (("search", search), ("axis", axis))}
    print(f"\nfirst grasp on the true masks: {hits} of 15; wrong refusals {wrong}")
    # measured: the search 6 of 15 and no refusal; the axis rule (the robot path before) 2 and 6 wrong
    assert wrong["search"] == 0 and wrong["axis"] > 0
    assert hits["search"] >= 5 and hits["search"] > hits["axis"]


def test_the_robot_path_keeps_its_floors(frames):
    results = L.run_frames(frames, Pipeline())
    objects = [o for fr in results for o in fr.objects]
    recall_50 = sum(o.best_iou >= 0.5 for o in objects)
    right = sum(o.right for o in objects)
    wrong_refusals = sum(o.refused and o.narrowest_label_m <= 0.08 for o in objects if o.labelled)
    print(f"\n{len(objects)} objects: recall@0.5 {recall_50}, right {right}, wrong refusals {wrong_refusals}")
    # measured (classic + handcrafted, the search): recall 18, right 13, no refusal
    assert recall_50 >= 16 and right >= 11 and wrong_refusals == 0
