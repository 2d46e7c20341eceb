""":class:`ClassicSegmentator`: the registry's ``classic`` backend, choosing a path per frame.

A frame with depth of the RGB image's shape and at least ``min_valid_fraction``
valid pixels takes the RGB-D path (``sgcli.segment.classic.rgbd``); any other
takes the colour-only path (``sgcli.segment.classic.colour``). Both candidate
lists are packed the same way (``sgcli.segment.classic.candidates``).
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from sgcli.segment.base import Segmentator
from sgcli.segment.classic.candidates import pack
from sgcli.segment.classic.colour import colour_candidates
from sgcli.segment.classic.config import ClassicConfig
from sgcli.segment.classic.rgbd import rgbd_candidates
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals


class ClassicSegmentator(Segmentator):
    """Support plane + height above it + cautious colour split (RGB-D); colour hierarchy (RGB)."""

    name = "classic"
    #: its small candidates stand above the plane by construction: the filter keeps flat ones
    flat_min_area = 0.001

    def __init__(self, config: ClassicConfig = ClassicConfig()) -> None:
        self._config = config

    def config(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self._config).items()}

    def propose(self, frame: Frame) -> Proposals:
        """Candidate masks of ``frame``: the plane first, then objects (best first)."""
        c = self._config
        depth = frame.depth
        usable = depth is not None and depth.shape == frame.rgb.shape[:2]
        if usable:
            valid = np.isfinite(depth) & (depth > 0)
            usable = float(valid.mean()) >= c.min_valid_fraction
        if usable:
            candidates = rgbd_candidates(c, frame.rgb, depth, valid, frame.intrinsics)
        else:
            candidates = colour_candidates(c, frame.rgb)
        return pack(c, frame.height, frame.width, candidates)
