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

**Hubness reduction (beyond the paper, off by default).** Among a query's
candidates, one that is average (close to the mean of all of them) is similar
to every prototype and wins for many targets: a *hub*. ``hubness="centre"``
ranks by the cosine of the features after subtracting the mean of the query's
candidate features from both the candidates and the prototype (centring,
Suzuki et al. 2013), so that what a candidate shares with every other one
counts for nothing. ``hubness="csls"`` ranks by CSLS (Lample et al. 2018):
``2 cos(c, p) - r(c)``, where ``r(c)`` is the mean cosine of candidate ``c``
with its ``CSLS_K`` most similar other candidates (the prototype's own term is
the same for every candidate and drops out). The reported similarity is then
the adjusted score. Default ``"none"``: the paper's rule, for every embedder
(the PMF and DINO paths stay paper-faithful). Centring helps the handcrafted
embedder on the real frames (3 of 78 OCID trials) but costs the synthetic demo
9 points of 1-shot mIoU (docs/score.md), so it is not the default of any
embedder; ``sgcli score --hubness``, ``sgcli grasp --hubness`` and
``Pipeline(hubness=...)`` pass it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.errors import ConfigError

TOP_K = 5
#: neighbours of a candidate in the CSLS penalty
CSLS_K = 5
#: hubness-reduction modes of :func:`rank`
HUBNESS = ("none", "centre", "csls")


def check_hubness(hubness: str) -> None:
    """Refuse a hubness mode that is not one of :data:`HUBNESS`."""
    if hubness not in HUBNESS:
        raise ConfigError(f"--hubness {hubness!r}: use one of {', '.join(HUBNESS)}")


def prototype(support_features: np.ndarray) -> np.ndarray:
    """(k, D) raw support features -> (D,) unit prototype: their mean, normalised (PMF)."""
    mean = np.asarray(support_features, np.float32).mean(axis=0)
    return mean / max(float(np.linalg.norm(mean)), 1e-12)


@dataclass
class Ranking:
    """Candidates of one query ranked against a prototype.

    Attributes:
        chosen: index of the best candidate in the frame, or -1 (no candidate).
        similarity: its similarity (cosine, or the hubness-adjusted score; NaN if none).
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


def similarities(candidates: np.ndarray, proto: np.ndarray, hubness: str = "none") -> np.ndarray:
    """(n,) scores of a query's (n, D) unit candidate features against a (D,) prototype."""
    check_hubness(hubness)
    feats = np.asarray(candidates, np.float32)
    proto = np.asarray(proto, np.float32)
    n = len(feats)
    if hubness == "none" or n < 3:  # with one or two candidates there is no hub to discount
        return feats @ proto
    if hubness == "centre":
        mean = feats.mean(axis=0)
        f = feats - mean
        f /= np.maximum(np.linalg.norm(f, axis=1, keepdims=True), 1e-12)
        p = proto - mean
        p /= max(float(np.linalg.norm(p)), 1e-12)
        return f @ p
    gram = feats @ feats.T
    np.fill_diagonal(gram, -np.inf)
    k = min(CSLS_K, n - 1)
    r = np.sort(gram, axis=1)[:, -k:].mean(axis=1)
    return 2 * (feats @ proto) - r


def rank(
    candidates: np.ndarray, proto: np.ndarray, threshold: float | None = None, hubness: str = "none"
) -> Ranking:
    """Rank a query's (n, D) unit candidate features against a (D,) prototype.

    Ties keep the earlier candidate (a stable sort), so results are reproducible.
    ``hubness`` (default "none", the paper's cosine): see the module docstring.
    """
    sims = similarities(candidates, proto, hubness)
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
