"""``sgcli.Pipeline``: one RGB-D frame and a few pictures of the target -> a grasp, for a robot.

Models load once; :meth:`Pipeline.grasp` runs the whole method on one frame:
zero-shot proposals, the paper's filter, the inverted few-shot classifier
against the supports' prototype, the heads on depth + the chosen heatmap,
decoding, and reprojection into the camera frame. The command ``sgcli grasp``
is this class behind a command line.

For a robot (docs/api.md): the approach is the table's normal (fitted on the
plane proposal's depth; the optical axis when no plane is found), the grasp
must fit the gripper's stroke ``max_opening`` (else the next-best ranked
grasp that fits, else "not found" with a reason), and the grasp point lies
``min(height / 2, finger_depth)`` below the object's top. ``found`` means a grasp in metres:
a target without valid depth at its grasps is "not found" too, with its reason.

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

from sgcli.errors import ConfigError, DataError, check_number
from sgcli.fewshot.crops import CropConfig, masked_crops
from sgcli.fewshot.ranking import check_hubness, prototype, rank
from sgcli.fewshot.registry import build_embedder
from sgcli.geometry.camera import (
    Plane,
    band_extent,
    grasp_depth,
    lower_to_grasp_depth,
    object_height,
    reproject,
    table_plane,
)
from sgcli.grasp.decode import MASK_MARGIN, mask_axis_grasps
from sgcli.grasp.predict import GraspPredictor
from sgcli.grasp.search import search_grasps
from sgcli.segment.candidate_filter import FilterConfig, filter_candidates
from sgcli.segment.registry import build_segmentator
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals
from sgcli.structures.supports import SupportPicture

#: the Franka Emika hand of the paper: 80 mm stroke
DEFAULT_MAX_OPENING_M = 0.08
#: how far below an object's top the fingertips may reach (the Franka fingertips' usable length)
DEFAULT_FINGER_DEPTH_M = 0.03
#: ranked grasps considered against the stroke (heads: decoded + alternatives by Q_f)
RANKED_GRASPS = 16
#: the grasp rules without heads (Pipeline's ``grasp_rule``)
GRASP_RULES = ("search", "axis")


@dataclass
class GraspResult:
    """What the pipeline decided for one frame.

    Attributes:
        found: a candidate was chosen (above the threshold, in multi-instance mode).
        grasp_px: (5,) ``[x, y, theta, w, h]`` pixels and radians, or None.
        grasp_source: ``heads``, ``mask-search`` (no heads given: the search
            over the chosen mask, :mod:`sgcli.grasp.search`) or ``mask-axis``
            (``grasp_rule="axis"``, or no depth to search on: the mask's minor axis).
        quality: Q_f at the grasp centre (heads only).
        similarity: the chosen candidate's cosine similarity to the prototype.
        mask_rle: the chosen mask (COCO RLE), or None.
        position_m, opening_m, closing, approach: the grasp in the camera frame
            (metres; unit vectors); set whenever ``found`` (a target whose grasps have no
            valid depth is not found: no grasp in metres, no grasp).
            ``position_m`` is the grasp point, ``grasp_depth_m`` below the
            object's top along the approach; ``surface_m`` the depth at the
            grasp centre (the top surface there).
        approach_source: ``table-normal`` (``approach = -table_plane.normal``)
            or ``optical-axis`` (no table plane found).
        table_plane: the table in the camera frame (normal toward the camera), or None.
        object_height_m: the object's top above the table (90th percentile of
            its mask's heights), None without a plane.
        grasp_rank: index of the returned grasp in the ranked list (0: the best).
        skipped: the better-ranked grasps passed over: rank, opening, why.
        reason: why ``found`` is False (None when found).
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
    surface_m: np.ndarray | None = None
    grasp_depth_m: float | None = None
    object_height_m: float | None = None
    approach_source: str = "optical-axis"
    table_plane: Plane | None = None
    grasp_rank: int | None = None
    skipped: list[dict] = field(default_factory=list)
    reason: str | None = None
    max_opening_m: float = DEFAULT_MAX_OPENING_M
    finger_depth_m: float = DEFAULT_FINGER_DEPTH_M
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
            "reason": self.reason,
            "grasp_px": grasp,
            "grasp_source": self.grasp_source,
            "grasp_rank": self.grasp_rank,
            "quality": self.quality,
            "similarity": self.similarity,
            "mask_rle": None if self.mask_rle is None else rle_utils.to_json(self.mask_rle),
            "camera_frame": None
            if self.position_m is None
            else {
                "position_m": listify(self.position_m),
                "surface_m": listify(self.surface_m),
                "grasp_depth_m": self.grasp_depth_m,
                "object_height_m": self.object_height_m,
                "opening_m": self.opening_m,
                "closing": listify(self.closing),
                "approach": listify(self.approach),
                "approach_source": self.approach_source,
            },
            "table_plane": None if self.table_plane is None else self.table_plane.to_json(),
            "gripper": {"max_opening_m": self.max_opening_m, "finger_depth_m": self.finger_depth_m},
            "skipped": self.skipped,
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
            chosen mask by ``grasp_rule``.
        grasp_rule: without heads, ``search`` (default: every part of the mask,
            every closing direction, openings measured on the depth, room for
            the jaws checked; :mod:`sgcli.grasp.search`) or ``axis`` (the
            mask-axis rule: closing directions through the pixel nearest the
            centroid, minor axis first; sgcli before issue 25).
        threshold: multi-instance threshold: no candidate at or above it means
            "target not found" (``found`` False); None always takes the best.
        hubness: hubness reduction of the ranking (``sgcli.fewshot.ranking``):
            ``none`` (the paper's cosine, default), ``centre`` or ``csls``.
        max_opening: the gripper's stroke in metres (default 0.08, the Franka
            hand): the best ranked grasp that opens no wider is returned; none
            fits -> ``found`` False with a ``reason``. So does a target none of whose
            grasps has valid depth (no grasp in metres).
        finger_depth: metres the fingertips may reach below the object's top
            (default 0.03); the grasp point lies ``min(height / 2, finger_depth)``
            below the top.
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
        max_opening: float = DEFAULT_MAX_OPENING_M,
        finger_depth: float = DEFAULT_FINGER_DEPTH_M,
        hubness: str = "none",
        grasp_rule: str = "search",
    ) -> None:
        if grasp_rule not in GRASP_RULES:
            raise ConfigError(f"unknown --grasp-rule {grasp_rule!r}; choose {' or '.join(GRASP_RULES)}")
        if not max_opening > 0:
            raise ConfigError(f"--max-opening must be > 0 metres, got {max_opening}")
        if not finger_depth >= 0:
            raise ConfigError(f"--finger-depth must be >= 0 metres, got {finger_depth}")
        check_number("--threshold", threshold, minimum=-1, maximum=1)  # a cosine similarity
        check_hubness(hubness)
        self.segmentator = build_segmentator(segmentator, None, device=device, **(segmentator_options or {}))
        self.embedder = build_embedder(embedder, device=device, **(embedder_options or {}))
        self.predictor = GraspPredictor(heads, device, seed) if heads is not None else None
        self.threshold = threshold
        self.hubness = hubness
        self.filter_config = filter_config.for_segmentator(self.segmentator.flat_min_area)
        self.crop_config = crop_config
        self.seed = seed
        self.max_opening = float(max_opening)
        self.finger_depth = float(finger_depth)
        self.grasp_rule = grasp_rule

    def prototype(self, supports: list[SupportPicture]) -> np.ndarray:
        """(D,) unit prototype of the supports (the normalised mean of their raw features, as PMF)."""
        if not supports:
            raise DataError("no support picture given; pass at least one --support")
        features = []
        for s in supports:
            crops, masks = masked_crops(s.rgb, s.mask[None], self.embedder.input_size, self.crop_config)
            features.append(self.embedder.embed_raw(crops, masks)[0])  # PMF averages raw features
        return prototype(np.stack(features))

    def propose(self, frame: Frame) -> Proposals:
        """The candidates of one frame: the segmentator's proposals the paper's filter keeps."""
        return self._propose(frame)[0]

    def _propose(self, frame: Frame) -> tuple[Proposals, Plane | None]:
        """The kept candidates and the table plane in the camera frame (None: not found).

        The plane is fitted on the valid depth of the filter's plane proposal
        (the largest), not of its hole-filled region: the convex-hull fill
        covers the objects standing on the table.
        """
        proposals = self.segmentator.propose(frame)
        filtered = filter_candidates(proposals, self.filter_config, frame.depth, frame.intrinsics)
        plane = None
        if filtered.plane_index >= 0 and frame.depth is not None and frame.intrinsics is not None:
            region = rle_utils.decode_one(proposals.rles[filtered.plane_index])
            plane = table_plane(frame.depth, frame.intrinsics, region, seed=self.seed)
        return proposals.select(filtered.keep), plane

    def ranked_grasps(self, frame: Frame, candidates: Proposals, chosen: int, mask: np.ndarray):
        """(rects (M, 5), qualities (M,) or None, source): the chosen candidate's grasps, best first."""
        if self.predictor is not None:
            heatmap = candidates.heatmaps[chosen] if candidates.heatmaps is not None else mask.astype(np.uint8) * 255
            # A fresh generator per call: the same frame always gives the same grasp.
            decoded = self.predictor.grasps(
                frame.depth, heatmap, float(frame.intrinsics[0, 0]), np.random.default_rng(self.seed), RANKED_GRASPS
            )
            return np.stack([d.rect for d in decoded]), np.array([d.quality for d in decoded]), "heads"
        return mask_axis_grasps(mask), None, "mask-axis"

    def _searched(self, result: GraspResult, searched, frame: Frame, K: np.ndarray, mask: np.ndarray, plane) -> GraspResult:
        """``result`` completed with the search's first grasp (or "not found": no part fits)."""
        result.grasp_source = "mask-search"
        if len(searched) == 0:
            result.found = False
            result.reason = _searched_reason(searched, self.max_opening)
            return result
        rect = searched.rects[0]
        result.grasp_px, result.grasp_rank = rect, 0
        camera = reproject(rect, frame.depth, K, plane=plane, heights=searched.levels[:1] if plane is not None else None)
        if not bool(camera.valid[0]):
            return _without_depth(result, _skipped(camera, 1))
        result.surface_m = camera.position[0]
        result.opening_m = float(searched.openings[0])
        result.closing = camera.closing[0]
        result.approach = camera.approach[0]
        result.approach_source = "table-normal" if plane is not None else "optical-axis"
        # the fingertips below the top of the part grasped: the surface at the grasp centre
        # (without a table, the part's top above the local table around the mask)
        if plane is not None:
            top = float(plane.height(result.surface_m))
            height = object_height(frame.depth, K, mask, plane)
            result.object_height_m = float(height) if np.isfinite(height) else None
            result.grasp_depth_m = grasp_depth(top, self.finger_depth)
            result.position_m = lower_to_grasp_depth(result.surface_m, plane, top, result.grasp_depth_m)
        else:
            result.grasp_depth_m = grasp_depth(float(searched.tops[0]), self.finger_depth)
            result.position_m = result.surface_m + result.grasp_depth_m * result.approach
        return result

    def first_grasp_on_mask(self, depth: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None):
        """The first grasp of ``grasp_rule`` (no heads) on a given mask that fits the stroke:
        (5,) pixels, or None when none fits (what :meth:`grasp` does after choosing a mask)."""
        if self.grasp_rule == "search":
            found = search_grasps(mask, depth, K, plane, self.max_opening, self.finger_depth)
            return found.rects[0] if len(found) else None
        height = object_height(depth, K, mask, plane) if plane is not None else float("nan")
        heights = height if plane is not None and np.isfinite(height) else None
        rects, camera = axis_grasps(mask_axis_grasps(mask), depth, K, mask, plane, heights)
        fits = camera.valid & (camera.width <= self.max_opening)
        return rects[int(np.flatnonzero(fits)[0])] if fits.any() else None

    def proposed(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray) -> tuple[Proposals, Plane | None]:
        """The kept candidates and the table plane of one frame, for :meth:`grasp`'s ``proposed``
        (several targets in the same frame: the segmentator runs once)."""
        K = check_frame(rgb, depth, K)
        return self._propose(Frame("query", rgb, depth.astype(np.float32), np.zeros(rgb.shape[:2], np.int32), {}, K))

    def grasp(
        self,
        rgb: np.ndarray,
        depth: np.ndarray,
        K: np.ndarray,
        supports: list[SupportPicture],
        proposed: tuple[Proposals, Plane | None] | None = None,
    ) -> GraspResult:
        """The grasp of the target in one frame.

        Args:
            rgb: (H, W, 3) uint8 RGB.
            depth: (H, W) float32 metres, NaN where invalid.
            K: (3, 3) camera intrinsics.
            supports: 1-5 pictures of the target with masks.
            proposed: :meth:`proposed` of the same frame (None: computed here).
        """
        K = check_frame(rgb, depth, K)
        proto = self.prototype(supports)
        frame = Frame("query", rgb, depth.astype(np.float32), np.zeros(rgb.shape[:2], np.int32), {}, K)
        candidates, plane = self._propose(frame) if proposed is None else proposed
        gripper = {"max_opening_m": self.max_opening, "finger_depth_m": self.finger_depth, "table_plane": plane}
        if len(candidates) == 0:
            return GraspResult(found=False, reason="no candidate mask left after the filter", **gripper)
        masks = rle_utils.decode(candidates.rles)
        crops, crop_masks = masked_crops(rgb, masks, self.embedder.input_size, self.crop_config)
        features = self.embedder.embed(crops, crop_masks)
        ranking = rank(features, proto, self.threshold, self.hubness)
        sims = features @ proto
        boxes = candidates.boxes
        listed = [
            {"bbox": [float(v) for v in boxes[i]], "score": float(candidates.scores[i]), "similarity": float(sims[i])}
            for i in range(len(candidates))
        ]
        if self.threshold is not None and len(ranking.above) == 0:
            reason = f"no candidate at or above the threshold {self.threshold:g} (best similarity {ranking.similarity:.3f})"
            return GraspResult(
                found=False, similarity=ranking.similarity, candidates=listed, reason=reason, **gripper
            )
        chosen = ranking.chosen
        result = GraspResult(
            found=True,
            similarity=ranking.similarity,
            mask_rle=candidates.rles[chosen],
            candidates=listed,
            above_threshold=[int(i) for i in ranking.above],
            **gripper,
        )
        if self.predictor is None and self.grasp_rule == "search":
            searched = search_grasps(masks[chosen], frame.depth, K, plane, self.max_opening, self.finger_depth)
            if searched.measured:  # with depth to measure on, the search decides (else the axis rule's pixels)
                return self._searched(result, searched, frame, K, masks[chosen], plane)
        rects, qualities, result.grasp_source = self.ranked_grasps(frame, candidates, chosen, masks[chosen])
        height = object_height(frame.depth, K, masks[chosen], plane) if plane is not None else float("nan")
        known = plane is not None and np.isfinite(height)
        heights = height if known else None
        if result.grasp_source == "mask-axis":
            rects, camera = axis_grasps(rects, frame.depth, K, masks[chosen], plane, heights)
        else:
            camera = reproject(rects, frame.depth, K, plane=plane, heights=heights)
        fits = camera.valid & (camera.width <= self.max_opening)
        if fits.any():
            pick = int(np.flatnonzero(fits)[0])
        elif not camera.valid.any():
            return _without_depth(result, _skipped(camera, len(rects)))
        else:
            narrowest = float(np.nanmin(camera.width))
            result.found = False
            result.reason = (
                f"no grasp of the target fits the gripper: the narrowest of {len(rects)} ranked grasps "
                f"opens {narrowest:.3f} m, wider than --max-opening {self.max_opening:.3f} m"
            )
            result.skipped = _skipped(camera, len(rects))
            return result
        result.skipped = _skipped(camera, pick)
        result.grasp_px, result.grasp_rank = rects[pick], pick
        result.quality = None if qualities is None else float(qualities[pick])
        # pick fits, so it has depth: the grasp in the camera frame
        surface = camera.position[pick]
        result.surface_m = surface
        result.opening_m = float(camera.width[pick])
        result.closing = camera.closing[pick]
        result.approach = camera.approach[pick]
        result.approach_source = "table-normal" if plane is not None else "optical-axis"
        if known:
            result.object_height_m = float(height)
            result.grasp_depth_m = grasp_depth(height, self.finger_depth)
            result.position_m = lower_to_grasp_depth(surface, plane, height, result.grasp_depth_m)
        else:  # no table: the height is unknown, the grasp point stays on the surface
            result.grasp_depth_m = 0.0
            result.position_m = surface
        return result


def axis_grasps(
    rects: np.ndarray, depth: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None, heights
) -> tuple[np.ndarray, object]:
    """The mask-axis rule's ranked grasps (:func:`~sgcli.grasp.decode.mask_axis_grasps`) with
    metric openings, the alternatives to the minor axis narrowest first, and their camera frame."""
    camera = reproject(rects, depth, K, plane=plane, heights=heights)
    rects = metric_openings(rects, camera, depth, K, mask, plane)
    camera = reproject(rects, depth, K, plane=plane, heights=heights)
    widths = np.where(camera.valid, camera.width, np.inf)[1:]
    order = np.concatenate([[0], 1 + np.argsort(widths, kind="stable")])
    return rects[order], camera.take(order)


def _without_depth(result: GraspResult, skipped: list[dict]) -> GraspResult:
    """``result`` as "not found": the target was chosen, but none of its ranked grasps has valid
    depth near its centre, so none can be given in metres (a robot gets no grasp, exit 3)."""
    which = "the target's grasp" if len(skipped) == 1 else f"any of the target's {len(skipped)} ranked grasps"
    result.found, result.grasp_px, result.grasp_rank, result.skipped = False, None, None, skipped
    result.reason = (
        f"no valid depth at the centre of {which} (0 or NaN there), so no grasp in metres; "
        "check that the depth image is registered to the colour image and covers the target"
    )
    return result


def _searched_reason(searched, max_opening: float) -> str:
    narrowest = (
        f"narrowest opening {searched.narrowest_m:.3f} m"
        if np.isfinite(searched.narrowest_m)
        else "no closing line with antipodal contacts"
    )
    return (
        f"no grasp of the target fits the gripper: every part of it opens wider than --max-opening "
        f"{max_opening:.3f} m or leaves no room for a jaw or no antipodal contacts ({narrowest}; "
        f"of {searched.lines} closing lines {searched.too_wide} too wide, {searched.blocked} blocked beside a jaw, "
        f"{searched.slipping} off the contacts' friction cones)"
    )


def metric_openings(
    rects: np.ndarray, camera, depth: np.ndarray, K: np.ndarray, mask: np.ndarray, plane: Plane | None
) -> np.ndarray:
    """Mask-axis grasps re-opened to the object's metric width (plus the rule's margin).

    Each grasp's opening becomes the extent of the mask's 3-D points across
    its closing line (:func:`~sgcli.geometry.camera.band_extent`) times
    ``1 + MASK_MARGIN``; the pixel width is scaled to match (h = w / 2), so
    reprojecting the rectangle gives that opening. Grasps without the depth
    for it keep the silhouette's width.
    """
    rects = rects.copy()
    for i in range(len(rects)):
        if not camera.valid[i]:
            continue
        extent = band_extent(depth, K, mask, rects[i], camera.closing[i], plane=plane)
        if np.isfinite(extent) and extent > 0 and camera.width[i] > 0:
            rects[i, 3] *= extent * (1 + MASK_MARGIN) / camera.width[i]
            rects[i, 4] = rects[i, 3] / 2
    return rects


def _skipped(camera, upto: int) -> list[dict]:
    """The ranked grasps before ``upto``: why each was passed over."""
    return [
        {
            "rank": j,
            "opening_m": float(camera.width[j]) if camera.valid[j] else None,
            "why": "wider than max_opening" if camera.valid[j] else "no valid depth",
        }
        for j in range(upto)
    ]
