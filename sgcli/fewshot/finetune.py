"""Optional PMF-style fine-tuning of the ViT on each episode's supports (off by default).

PMF (Hu et al., CVPR 2022) fine-tunes the backbone on the support set of each
test task before classifying. With the roles inverted there is one class (the
target), and PMF's cross-entropy over one class is always zero, so fine-tuning
needs negatives. The choice here: the other labelled objects of the support
images themselves, each its own class. They are true negatives (the
ground-truth masks say so), they come with every support picture a user
takes, and they never include the query's candidates, whose labels are
unknown (treating them as negatives would push the target away too).

Each step: the target's prototype is the mean feature of its (unaugmented)
support crops, each negative is a prototype of its own; the augmented crops
(random flips and crop jitter) are classified with PMF's ProtoNet logit
``scale * (cos + bias)`` and the backbone takes an Adam step on the
cross-entropy. Then the query's candidates are embedded with the fine-tuned
copy, so every episode costs forward passes: this mode does not use the
candidate embedding cache (``benchmarks/bench_score.py`` shows what that costs).
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from sgcli.errors import ConfigError
from sgcli.fewshot.base import Embedder


@dataclass(frozen=True)
class FinetuneConfig:
    steps: int = 0  # Adam steps per episode (0 = off, the paper's setting)
    lr: float = 1e-5  # learning rate of the backbone
    scale: float = 10.0  # ProtoNet logit scale (PMF's scale_cls initial value)
    max_negatives: int = 16  # other-object crops used as negative classes, at most

    def to_json(self) -> dict:
        return asdict(self)


def _augment(x: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Random horizontal flips and a random 90-100 % crop resized back, per image."""
    n, _, h, w = x.shape
    out = []
    for i in range(n):
        img = x[i : i + 1]
        if torch.rand(1, generator=generator).item() < 0.5:
            img = img.flip(-1)
        side = int(h * (0.9 + 0.1 * torch.rand(1, generator=generator).item()))
        y0 = int(torch.randint(0, h - side + 1, (1,), generator=generator))
        x0 = int(torch.randint(0, w - side + 1, (1,), generator=generator))
        img = F.interpolate(img[..., y0 : y0 + side, x0 : x0 + side], size=(h, w), mode="bilinear", align_corners=False)
        out.append(img)
    return torch.cat(out)


def finetuned(
    embedder: Embedder, support_crops: np.ndarray, negative_crops: np.ndarray, config: FinetuneConfig, seed: int
) -> tuple[Embedder, list[float]]:
    """A copy of a ViT embedder fine-tuned on one episode's supports; and the loss of each step.

    Args:
        support_crops: (k, S, S, 3) uint8 masked crops of the target.
        negative_crops: (m, S, S, 3) uint8 masked crops of other objects (m >= 1).
    """
    if not embedder.finetunable:
        raise ConfigError(f"--finetune-steps needs a ViT embedder (pmf or dino), not {embedder.name}")
    if len(negative_crops) == 0:
        raise ConfigError("fine-tuning needs negatives: the support images show no other labelled object")
    tuned = copy.copy(embedder)
    tuned.model = copy.deepcopy(embedder.model)
    model = tuned.model
    device = tuned.device
    crops = np.concatenate([support_crops, negative_crops[: config.max_negatives]])
    x = torch.from_numpy(np.ascontiguousarray(crops)).to(device).permute(0, 3, 1, 2).float().div_(255.0)
    x = (x - tuned._mean) / tuned._std
    k = len(support_crops)
    labels = torch.tensor([0] * k + list(range(1, len(x) - k + 1)), device=device)
    bias = float(getattr(embedder, "bias", 0.0) or 0.0)
    optim = torch.optim.Adam(model.parameters(), lr=config.lr)
    generator = torch.Generator().manual_seed(seed)
    losses = []
    model.train()
    with torch.enable_grad():
        for _ in range(config.steps):
            # PMF's prototype: the mean of raw features, normalised by the cosine classifier
            features = model(x)
            prototypes = F.normalize(torch.cat([features[:k].mean(0, keepdim=True), features[k:]]), dim=-1)
            queries = F.normalize(model(_augment(x, generator)), dim=-1)
            logits = config.scale * (queries @ prototypes.T + bias)
            loss = F.cross_entropy(logits, labels)
            optim.zero_grad()
            loss.backward()
            optim.step()
            losses.append(float(loss.detach()))
    model.eval()
    return tuned, losses
