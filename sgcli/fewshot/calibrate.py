"""Calibrating the multi-instance threshold (beyond the paper, METHOD.md section 1.5).

The paper returns the single best candidate, even when the target is not in
the scene. With an absolute cosine threshold T, every candidate at or above T
is returned and "absent" is answered when none is. T is picked on episodes of
a held-out split: each sampled (positive) episode is paired with a negative
one, the same supports against a query frame of the split that does not show
the class (seeded; ``sgcli.datasets.episodes.negative_episodes``). "Present" is predicted when the best candidate reaches T;
T maximises the F1 score of that decision, and its precision and recall are
reported.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.errors import ConfigError
from sgcli.fewshot.ranking import prototype
from sgcli.store.embeddings import EmbeddingStore
from sgcli.structures.episodes import Episode


@dataclass
class Calibration:
    threshold: float
    precision: float
    recall: float
    f1: float
    positives: int
    negatives: int


def best_similarity(episodes: list[Episode], embeddings: EmbeddingStore) -> np.ndarray:
    """Highest candidate similarity of each episode (-inf when the query has no candidate)."""
    out = np.full(len(episodes), -np.inf, np.float32)
    for i, e in enumerate(episodes):
        proto = prototype(np.stack([embeddings.support(s.key, s.instance_id) for s in e.supports]))
        sims = embeddings.candidates_of(e.query) @ proto
        if len(sims):
            out[i] = sims.max()
    return out


def calibrate(positive_scores: np.ndarray, negative_scores: np.ndarray) -> Calibration:
    """The threshold with the best F1 of the present/absent decision."""
    if len(negative_scores) == 0:
        raise ConfigError("every frame of the split shows the classes: no negative episode to calibrate on")
    scores = np.concatenate([positive_scores, negative_scores])
    labels = np.concatenate([np.ones(len(positive_scores), bool), np.zeros(len(negative_scores), bool)])
    finite = np.isfinite(scores)
    candidates = np.unique(scores[finite])
    best = Calibration(float("inf"), 0.0, 0.0, 0.0, int(labels.sum()), int((~labels).sum()))
    for t in candidates:
        predicted = scores >= t
        tp = int((predicted & labels).sum())
        if tp == 0:
            continue
        precision = tp / int(predicted.sum())
        recall = tp / int(labels.sum())
        f1 = 2 * precision * recall / (precision + recall)
        if f1 > best.f1:
            best = Calibration(float(t), precision, recall, f1, best.positives, best.negatives)
    return best
