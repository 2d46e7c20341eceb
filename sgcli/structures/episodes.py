"""Few-shot episodes and the classifier's choices for them.

An :class:`Episode` is a query frame, a target class present in it and k
supports (:class:`~sgcli.structures.supports.SupportRef`); the sampler is
``sgcli.datasets.episodes``. :class:`EpisodeResults` holds one row per
episode of what ``score`` chose; ``sgcli.store.episodes`` reads and writes it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sgcli.structures.supports import SupportRef

#: where an episode's supports come from: another frame (PFENet's, the default) or the query
#: itself (GSMR-CNN's OCID protocol)
SUPPORT_MODES = ("other-image", "same-image")
DEFAULT_SUPPORT_MODE = "other-image"


@dataclass(frozen=True)
class Episode:
    """A query frame, its target class and the k supports."""

    query: str
    class_id: int
    supports: tuple[SupportRef, ...]

    def to_json(self) -> dict:
        return {
            "query": self.query,
            "class_id": self.class_id,
            "supports": [{"key": s.key, "instance_id": s.instance_id} for s in self.supports],
        }


@dataclass
class EpisodeResults:
    """Episodes with the classifier's choice, as arrays (one row per episode)."""

    episodes: list[Episode]
    n_candidates: np.ndarray
    chosen_row: np.ndarray
    similarity: np.ndarray
    top_rows: np.ndarray
    top_similarity: np.ndarray
    above_start: np.ndarray
    above_rows: np.ndarray
    attrs: dict

    def above(self, i: int) -> np.ndarray:
        return self.above_rows[self.above_start[i] : self.above_start[i + 1]]
