"""Grasps from trained heads: depth + a candidate's heatmap -> the decoded grasp.

The one place that runs the three heads for inference; ``evaluate``,
``sgcli.Pipeline``, the report pictures and the tests all call it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from sgcli.device import resolve_device
from sgcli.grasp.checkpoint import HeadsCheckpoint
from sgcli.grasp.decode import DecodedGrasp, decode_grasp, decode_grasps, grasp_at, softmax
from sgcli.grasp.heads import HEADS
from sgcli.grasp.targets import WorkGrid, head_inputs


class GraspPredictor:
    """A heads checkpoint with its three models built once.

    Args:
        heads: a ``HeadsCheckpoint`` or the path of one.
        device: torch device of the heads.
        seed: seed of the decoder's tie-break (one generator for the predictor's life,
            unless :meth:`grasp` is given its own).
    """

    def __init__(self, heads: HeadsCheckpoint | Path, device: str = "cpu", seed: int = 0) -> None:
        self.checkpoint = heads if isinstance(heads, HeadsCheckpoint) else HeadsCheckpoint.load(Path(heads))
        self.device = resolve_device(device)
        self.models = {h: self.checkpoint.model(h).to(self.device).eval() for h in HEADS}
        self.rng = np.random.default_rng(seed)

    def maps(self, inputs: np.ndarray) -> dict[str, np.ndarray]:
        """Logits of every head for one (2, Hp, Wp) input: head -> (C, Hp, Wp) float32."""
        with torch.inference_mode():
            x = torch.from_numpy(inputs)[None].to(self.device)
            return {h: m(x)[0].float().cpu().numpy() for h, m in self.models.items()}

    def grasp(
        self, depth: np.ndarray, heatmap: np.ndarray, fx: float | None, rng: np.random.Generator | None = None
    ) -> DecodedGrasp:
        """The grasp of one frame.

        Args:
            depth: (H, W) float32 metres, NaN = invalid.
            heatmap: the chosen candidate's heatmap (uint8, any size of the frame's aspect).
            fx: focal length in pixels (metric width bins need it).
        """
        ck = self.checkpoint
        grid = WorkGrid.for_frame(depth.shape[0], depth.shape[1], ck.preset.long_side)
        maps = self.maps(head_inputs(depth, heatmap, grid, ck.depth_fill))
        return decode_grasp(
            maps["quality"], maps["angle"], maps["width"], grid, ck.bins, depth, fx, rng or self.rng
        )

    def grasp_at(self, depth: np.ndarray, heatmap: np.ndarray, fx: float | None, x: float, y: float) -> DecodedGrasp:
        """The angle and width heads' grasp at a given frame pixel ``(x, y)`` (the quality head's
        Q_f there as its quality): the heads' orientation and opening without their choice of
        centre, e.g. to compare them with a fixed angle and width at the same point."""
        ck = self.checkpoint
        grid = WorkGrid.for_frame(depth.shape[0], depth.shape[1], ck.preset.long_side)
        maps = self.maps(head_inputs(depth, heatmap, grid, ck.depth_fill))
        gx = min(max(int(round(x * grid.scale)), 0), grid.grid_width - 1)
        gy = min(max(int(round(y * grid.scale)), 0), grid.grid_height - 1)
        q = softmax(maps["quality"][:, : grid.grid_height, : grid.grid_width].astype(np.float64))[1]
        return grasp_at(gx, gy, q, maps["angle"], maps["width"], grid, ck.bins, depth, fx)

    def grasps(
        self,
        depth: np.ndarray,
        heatmap: np.ndarray,
        fx: float | None,
        rng: np.random.Generator | None = None,
        k: int = 16,
    ) -> list[DecodedGrasp]:
        """Up to ``k`` ranked grasps of one frame (:func:`~sgcli.grasp.decode.decode_grasps`):
        :meth:`grasp`'s first, then alternatives by decreasing Q_f."""
        ck = self.checkpoint
        grid = WorkGrid.for_frame(depth.shape[0], depth.shape[1], ck.preset.long_side)
        maps = self.maps(head_inputs(depth, heatmap, grid, ck.depth_fill))
        return decode_grasps(
            maps["quality"], maps["angle"], maps["width"], grid, ck.bins, depth, fx, rng or self.rng, k
        )
