"""Optional PMF-style fine-tuning on each episode's supports, with a small random ViT."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.errors import ConfigError
from sgcli.fewshot.crops import masked_crops
from sgcli.fewshot.finetune import FinetuneConfig, finetuned
from sgcli.fewshot.handcrafted import HandcraftedEmbedder
from sgcli.fewshot.vit import PmfEmbedder, VitConfig, build_vit
from sgcli.segment.candidate_filter import FilterConfig
from sgcli.segment.classic import ClassicSegmentator
from sgcli.stages.evaluate import EvaluateRequest, run_evaluate
from sgcli.stages.propose import ProposeRequest, run_propose
from sgcli.stages.score import ScoreRequest, run_score
from sgcli.store.episodes import read_episodes

pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def embedder():
    torch.manual_seed(0)
    model = build_vit("vit_small_patch16", 64)
    return PmfEmbedder(VitConfig(checkpoint=None, arch="vit_small_patch16", input_size=64), model=model)


def test_loss_falls_and_the_original_is_untouched(synth_root, embedder):
    frame = GraspNetDataset(synth_root).load("scene_0000/kinect/0000")
    ids = sorted(frame.instance_classes)
    crops, _ = masked_crops(frame.rgb, np.stack([frame.instance_mask(i) for i in ids]), 64)
    before = {k: v.clone() for k, v in embedder.model.state_dict().items()}
    tuned, losses = finetuned(embedder, crops[:1], crops[1:], FinetuneConfig(steps=6, lr=1e-4), seed=0)
    assert len(losses) == 6 and losses[-1] < losses[0]
    for k, v in embedder.model.state_dict().items():
        assert torch.equal(v, before[k])  # fine-tuning works on a copy
    assert not np.allclose(tuned.embed(crops, None), embedder.embed(crops, None))


def test_score_with_finetuning(synth_root, embedder, tmp_path):
    dataset = GraspNetDataset(synth_root)
    run_propose(ProposeRequest(dataset, ClassicSegmentator(), FilterConfig(), tmp_path, limit=9))
    kwargs = dict(cache=tmp_path, split="train", fold=None, shots=1, episodes=3, seed=0, segmentator="classic")
    plain = run_score(ScoreRequest(dataset, embedder, **kwargs))
    tuned = run_score(ScoreRequest(dataset, embedder, finetune=FinetuneConfig(steps=2, lr=1e-4), **kwargs))
    assert tuned.episodes_path.name.endswith("-ft2.h5") and plain.episodes_path != tuned.episodes_path
    a, b = read_episodes(plain.episodes_path), read_episodes(tuned.episodes_path)
    assert [e.query for e in a.episodes] == [e.query for e in b.episodes]
    assert not np.allclose(a.similarity, b.similarity)
    # evaluate reads the fine-tuned episodes, into files of their own
    evaluated = {}
    for steps in (0, 2):
        request = EvaluateRequest(dataset, tmp_path, "train", embedder="pmf", finetune_steps=steps)
        (run,), results_json = run_evaluate(request)
        assert run.episodes == 3 and run.extra["episodes_h5"] == str((tuned if steps else plain).episodes_path)
        assert json.loads(results_json.read_text())["config"]["finetune_steps"] == steps
        evaluated[steps] = (run.episodes_file, results_json)
    assert evaluated[0][0] != evaluated[2][0] and evaluated[0][1] != evaluated[2][1]
    assert evaluated[2][0].endswith("-ft2.jsonl")
    with pytest.raises(ConfigError, match="ViT embedder"):
        run_score(ScoreRequest(dataset, HandcraftedEmbedder(), finetune=FinetuneConfig(steps=1), **kwargs))
