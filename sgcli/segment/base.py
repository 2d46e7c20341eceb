"""The segmentator interface.

A segmentator turns one frame into candidate masks. Every backend returns the
same record, and the paper's filter (``sgcli.segment.candidate_filter``) runs
after any of them. A new backend is one module and one line in
``SEGMENTATORS`` (``sgcli.segment.registry``).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals


class Segmentator(ABC):
    """Proposes candidate masks for a frame."""

    #: registry name, stored in the cache
    name: str = ""
    #: the candidate filter's floor for flat objects when ``--flat-min-area`` is not given
    #: (``sgcli.segment.candidate_filter``); 0 keeps the paper's 0.3 % rule alone
    flat_min_area: float = 0.0

    @abstractmethod
    def config(self) -> dict:
        """JSON-serialisable settings that change the output (hashed into the cache)."""

    @abstractmethod
    def propose(self, frame: Frame) -> Proposals:
        """Candidate masks of ``frame`` (before the paper's filter)."""
