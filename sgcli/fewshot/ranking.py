"""The inverted few-shot classifier (PMF with roles swapped, METHOD.md section 1.3).

The k support embeddings form ONE prototype; every candidate mask of the
query is a "class"; the candidate whose embedding has the highest
cosine similarity to the prototype is chosen. PMF's ProtoNet logit is
``scale * (cos + bias)``, a monotone map of the cosine, so ranking by cosine
is ranking by PMF's logit.

The prototype follows PMF's ProtoNet (``models/protonet.py``): the mean of the
supports' raw backbone features, L2-normalised afterwards by its cosine
classifier. For one shot that is the support's unit feature; for five, a
support with a larger feature norm weighs more than in a mean of unit vectors.
The caches keep each support's unit feature and its raw norm
(``sgcli.store.embeddings``), so the raw feature is ``unit * norm``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TOP_K = 5


def prototype(support_features: np.ndarray) -> np.ndarray:
    """(k, D) raw support features -> (D,) unit prototype: their mean, normalised (PMF)."""
    mean = np.asarray(support_features, np.float32).mean(axis=0)
    return mean / max(float(np.linalg.norm(mean)), 1e-12)


@dataclass
class Ranking:
    """Candidates of one query ranked against a prototype.

    Attributes:
        chosen: index of the best candidate in the frame, or -1 (no candidate).
        similarity: its cosine similarity (NaN if none).
        top: (TOP_K,) best candidate indices, -1 padded.
        top_similarity: (TOP_K,) their similarities, NaN padded.
        above: indices of every candidate whose similarity reaches the
            threshold, best first (multi-instance mode; empty without one).
    """

    chosen: int
    similarity: float
    top: np.ndarray
    top_similarity: np.ndarray
    above: np.ndarray


def rank(candidates: np.ndarray, proto: np.ndarray, threshold: float | None = None) -> Ranking:
    """Rank a query's (n, D) unit candidate features against a (D,) prototype.

    Ties keep the earlier candidate (a stable sort), so results are reproducible.
    """
    sims = np.asarray(candidates, np.float32) @ np.asarray(proto, np.float32)
    order = np.argsort(-sims, kind="stable")
    top = np.full(TOP_K, -1, np.int64)
    top_sim = np.full(TOP_K, np.nan, np.float32)
    k = min(TOP_K, len(order))
    top[:k] = order[:k]
    top_sim[:k] = sims[order[:k]]
    if len(order) == 0:
        return Ranking(-1, float("nan"), top, top_sim, np.zeros(0, np.int64))
    above = order[sims[order] >= threshold] if threshold is not None else np.zeros(0, np.int64)
    return Ranking(int(order[0]), float(sims[order[0]]), top, top_sim, above.astype(np.int64))
