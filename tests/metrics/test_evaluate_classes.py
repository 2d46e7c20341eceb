"""evaluate's mIoU over the split's classes (PFENet): an unsampled class scores 0 and is named."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.errors import SgcliError
from sgcli.fewshot.handcrafted import HandcraftedEmbedder
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.classic import ClassicSegmentator
from sgcli.stages.evaluate import EvaluateRequest, run_evaluate
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.stages.score import ScoreRequest, run_score

pytestmark = pytest.mark.usefixtures("one_thread")


class _ListedClasses(GraspNetDataset):
    """The synthetic dataset, whose split lists ``split_classes`` once they are set."""

    split_classes: tuple[int, ...] | None = None

    def split_spec(self, split, fold=None):
        spec = super().split_spec(split, fold)
        return spec if self.split_classes is None else dataclasses.replace(spec, classes=self.split_classes)


def evaluated(dataset, cache, **kwargs):
    (run,), results_json = run_evaluate(EvaluateRequest(dataset, cache, "train", **kwargs))
    return run, json.loads(results_json.read_text())


def test_evaluate_miou_over_the_split_classes(synth_root, tmp_path):
    dataset = _ListedClasses(synth_root)
    run_propose(ProposeRequest(dataset, ClassicSegmentator(), FilterConfig(), tmp_path, limit=9))
    score = ScoreRequest(dataset, HandcraftedEmbedder(), cache=tmp_path, split="train", fold=None, shots=1, episodes=3, seed=0)
    run_score(score)
    first, summary = evaluated(dataset, tmp_path, miou_classes="seen")
    assert first.extra["absent_classes"] == [] and summary["config"]["miou_classes"] == "seen"
    assert first.miou == pytest.approx(np.mean(list(first.class_iou.values())))
    # The split redefined to list the classes the episodes saw and 999, which no frame has: the
    # episodes scored before are refused (issue 27), scored again they are of the new split, and
    # PFENet's mIoU divides by every class of the split, 999 scoring 0.
    dataset.split_classes = (*first.class_iou, 999)
    with pytest.raises(SgcliError, match="defined otherwise"):
        evaluated(dataset, tmp_path)
    run_score(score)
    seen, _ = evaluated(dataset, tmp_path, miou_classes="seen")
    ious = list(seen.class_iou.values())
    run, summary = evaluated(dataset, tmp_path)
    assert run.miou == pytest.approx(sum(ious) / len(dataset.split_classes)) and run.miou < seen.miou
    assert run.fb_iou == seen.fb_iou
    assert 999 in run.extra["absent_classes"] and "999" in run.extra["warnings"][0]
    assert summary["config"]["miou_classes"] == "all"
    assert 999 in summary["runs"][0]["extra"]["absent_classes"]
    assert len(summary["warnings"]) == 1 and "999" in summary["warnings"][0]
    # seen, asked for, keeps the earlier number
    assert evaluated(dataset, tmp_path, miou_classes="seen")[0].miou == seen.miou
