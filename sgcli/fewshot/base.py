"""The embedder interface and its registry contract.

An embedder maps masked crops (``sgcli.fewshot.crops``) to L2-normalised
feature vectors; the inverted few-shot classifier compares them by cosine
similarity. A new embedder is one module and one line in
``sgcli.fewshot.registry.EMBEDDERS``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class Embedder(ABC):
    """Masked crops -> unit feature vectors."""

    #: registry name, stored in the cache
    name: str = ""
    #: side of the square crops it takes, pixels
    input_size: int = 224
    #: feature dimension
    dim: int = 0
    #: Whether ``sgcli.fewshot.finetune`` can fine-tune it on an episode's supports
    #: (``score --finetune-steps``). An embedder that says True provides ``model``
    #: (a ``torch.nn.Module`` mapping (N, 3, S, S) float32 crops normalised by
    #: ``_mean`` and ``_std``, (1, 3, 1, 1) tensors, to (N, D) features), the
    #: ``device`` it runs on, and an ``embed`` that reads ``model``, so that a
    #: shallow copy with a tuned ``model`` embeds with the tuned weights.
    finetunable: bool = False

    @abstractmethod
    def config(self) -> dict:
        """JSON-serialisable settings that change the features (hashed into the cache)."""

    @abstractmethod
    def embed(self, crops: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """Features of a batch.

        Args:
            crops: (N, S, S, 3) uint8 RGB masked crops, S = ``input_size``.
            masks: (N, S, S) bool, the mask inside each crop.

        Returns:
            (N, D) float32, each row of unit L2 norm.
        """

    def embed_raw(self, crops: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """Features before the L2 norm (what PMF's prototype averages); same arguments as ``embed``.

        An embedder whose feature is a unit vector by construction (the
        handcrafted one) keeps this default: its raw feature is its unit feature.
        """
        return self.embed(crops, masks)


def l2_normalise(features: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Rows scaled to unit L2 norm (zero rows stay zero)."""
    features = np.asarray(features, np.float32)
    norms = np.linalg.norm(features, axis=1, keepdims=True)
    return features / np.maximum(norms, eps)
