"""``sgcli.Pipeline``: one RGB-D frame and a few pictures of the target -> a grasp, for a robot.

Models load once; :meth:`Pipeline.grasp` runs the whole method on one frame:
zero-shot proposals, the paper's filter, the inverted few-shot classifier
against the supports' prototype, the heads on depth + the chosen heatmap,
decoding, and reprojection into the camera frame. The command ``sgcli grasp``
is this class behind a command line.

    from sgcli import Pipeline, load_supports
    pipeline = Pipeline(segmentator="classic", embedder="handcrafted", heads="heads-cpu.pt")
    result = pipeline.grasp(rgb, depth, K, load_supports("supports/mug"))
    if result.found:
        x, y, z = result.position_m
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sgcli.errors import DataError
from sgcli.fewshot.crops import CropConfig, masked_crops
from sgcli.fewshot.ranking import prototype, rank
from sgcli.fewshot.registry import build_embedder
from sgcli.geometry.camera import reproject
from sgcli.grasp.decode import mask_axis_grasp
from sgcli.grasp.predict import GraspPredictor
from sgcli.segment.candidate_filter import FilterConfig, filter_candidates
from sgcli.segment.registry import build_segmentator
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals
from sgcli.structures.supports import SupportPicture


@dataclass
class GraspResult:
    """What the pipeline decided for one frame.

    Attributes:
        found: a candidate was chosen (above the threshold, in multi-instance mode).
        grasp_px: (5,) ``[x, y, theta, w, h]`` pixels and radians, or None.
        grasp_source: ``heads`` or ``mask-axis`` (no heads given: the chosen
            mask's minor axis).
        quality: Q_f at the grasp centre (heads only).
        similarity: the chosen candidate's cosine similarity to the prototype.
        mask_rle: the chosen mask (COCO RLE), or None.
        position_m, opening_m, closing, approach: the grasp in the camera frame
            (metres; unit vectors), None without valid depth at the centre.
        candidates: every candidate considered: box, segmentator score, similarity.
    """

    found: bool
    grasp_px: np.ndarray | None = None
    grasp_source: str = ""
    quality: float | None = None
    similarity: float | None = None
    mask_rle: dict | None = None
    position_m: np.ndarray | None = None
    opening_m: float | None = None
    closing: np.ndarray | None = None
    approach: np.ndarray | None = None
    candidates: list[dict] = field(default_factory=list)
    above_threshold: list[int] = field(default_factory=list)

    def to_json(self) -> dict:
        def listify(v):
            return None if v is None else [float(x) for x in np.asarray(v).reshape(-1)]

        grasp = None
        if self.grasp_px is not None:
            x, y, theta, w, h = (float(v) for v in self.grasp_px)
            grasp = {"x": x, "y": y, "theta": theta, "w": w, "h": h}
        return {
            "found": self.found,
            "grasp_px": grasp,
            "grasp_source": self.grasp_source,
            "quality": self.quality,
            "similarity": self.similarity,
            "mask_rle": None if self.mask_rle is None else rle_utils.to_json(self.mask_rle),
            "camera_frame": None
            if self.position_m is None
            else {
                "position_m": listify(self.position_m),
                "opening_m": self.opening_m,
                "closing": listify(self.closing),
                "approach": listify(self.approach),
            },
            "candidates": self.candidates,
            "above_threshold": self.above_threshold,
        }


def check_frame(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, source: str = "frame") -> np.ndarray:
    """Validate one RGB-D frame; returns K as (3, 3) float64."""
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise DataError(f"{source}: rgb of shape {rgb.shape} and dtype {rgb.dtype}, expected HxWx3 uint8")
    if depth.shape != rgb.shape[:2]:
        raise DataError(
            f"{source}: depth of size {depth.shape[::-1]} and rgb of size {rgb.shape[1::-1]}; "
            "give the registered depth image of the same frame"
        )
    K = np.asarray(K, np.float64)
    if K.shape != (3, 3):
        raise DataError(f"{source}: intrinsics of shape {K.shape}, expected a 3x3 matrix")
    return K


class Pipeline:
    """Loads the segmentator, the embedder and the heads once; grasps frame after frame.

    Args:
        segmentator: registry name (``classic``, ``sam``, ...).
        embedder: embedder registry name (``handcrafted``, ``pmf``, ``dino``).
        heads: a heads checkpoint of ``sgcli train-heads``; None grasps the
            chosen mask across its minor axis.
        threshold: multi-instance threshold: no candidate at or above it means
            "target not found" (``found`` False); None always takes the best.
        segmentator_options, embedder_options: keyword options of the builders
            (e.g. ``{"sam_checkpoint": ..., "model": "vit_h"}``, ``{"checkpoint": ...}``).
    """

    def __init__(
        self,
        segmentator: str = "classic",
        embedder: str = "handcrafted",
        heads: Path | None = None,
        threshold: float | None = None,
        device: str = "cpu",
        filter_config: FilterConfig = FilterConfig(),
        crop_config: CropConfig = CropConfig(),
        segmentator_options: dict | None = None,
        embedder_options: dict | None = None,
        seed: int = 0,
    ) -> None:
        self.segmentator = build_segmentator(segmentator, None, device=device, **(segmentator_options or {}))
        self.embedder = build_embedder(embedder, device=device, **(embedder_options or {}))
        self.predictor = GraspPredictor(heads, device, seed) if heads is not None else None
        self.threshold = threshold
        self.filter_config = filter_config
        self.crop_config = crop_config
        self.seed = seed

    def prototype(self, supports: list[SupportPicture]) -> np.ndarray:
        """(D,) unit prototype of the supports."""
        if not supports:
            raise DataError("no support picture given; pass at least one --support")
        features = []
        for s in supports:
            crops, masks = masked_crops(s.rgb, s.mask[None], self.embedder.input_size, self.crop_config)
            features.append(self.embedder.embed(crops, masks)[0])
        return prototype(np.stack(features))

    def propose(self, frame: Frame) -> Proposals:
        proposals = self.segmentator.propose(frame)
        return proposals.select(filter_candidates(proposals, self.filter_config).keep)

    def grasp(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, supports: list[SupportPicture]) -> GraspResult:
        """The grasp of the target in one frame.

        Args:
            rgb: (H, W, 3) uint8 RGB.
            depth: (H, W) float32 metres, NaN where invalid.
            K: (3, 3) camera intrinsics.
            supports: 1-5 pictures of the target with masks.
        """
        K = check_frame(rgb, depth, K)
        proto = self.prototype(supports)
        frame = Frame("query", rgb, depth.astype(np.float32), np.zeros(rgb.shape[:2], np.int32), {}, K)
        candidates = self.propose(frame)
        if len(candidates) == 0:
            return GraspResult(found=False)
        masks = rle_utils.decode(candidates.rles)
        crops, crop_masks = masked_crops(rgb, masks, self.embedder.input_size, self.crop_config)
        features = self.embedder.embed(crops, crop_masks)
        ranking = rank(features, proto, self.threshold)
        sims = features @ proto
        boxes = candidates.boxes
        listed = [
            {"bbox": [float(v) for v in boxes[i]], "score": float(candidates.scores[i]), "similarity": float(sims[i])}
            for i in range(len(candidates))
        ]
        if self.threshold is not None and len(ranking.above) == 0:
            return GraspResult(found=False, similarity=ranking.similarity, candidates=listed)
        chosen = ranking.chosen
        result = GraspResult(
            found=True,
            similarity=ranking.similarity,
            mask_rle=candidates.rles[chosen],
            candidates=listed,
            above_threshold=[int(i) for i in ranking.above],
        )
        if self.predictor is not None:
            heatmap = candidates.heatmaps[chosen] if candidates.heatmaps is not None else masks[chosen].astype(np.uint8) * 255
            # A fresh generator per call: the same frame always gives the same grasp.
            decoded = self.predictor.grasp(frame.depth, heatmap, float(K[0, 0]), np.random.default_rng(self.seed))
            result.grasp_px, result.quality, result.grasp_source = decoded.rect, decoded.quality, "heads"
        else:
            result.grasp_px, result.grasp_source = mask_axis_grasp(masks[chosen]), "mask-axis"
        camera = reproject(result.grasp_px, frame.depth, K)
        if bool(camera.valid[0]):
            result.position_m = camera.position[0]
            result.opening_m = float(camera.width[0])
            result.closing = camera.closing[0]
            result.approach = camera.approach[0]
        return result
