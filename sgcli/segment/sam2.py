"""``sam2``: SAM 2's automatic mask generation, doing only the work that is kept.

The output is exactly what the ``sam2`` package's
``SAM2AutomaticMaskGenerator(model, points_per_side, points_per_batch,
pred_iou_thresh, stability_score_thresh, stability_score_offset,
mask_threshold, box_nms_thresh, crop_n_layers, crop_nms_thresh,
crop_overlap_ratio, crop_n_points_downscale_factor, min_mask_region_area,
use_m2m, multimask_output)`` returns for the same model and image: the same
masks in the same order, with the same predicted IoU, stability score and
prompt point. Its two other arguments change nothing that is kept:
``output_mode`` is only the masks' encoding (sgcli keeps COCO RLEs), and
``point_grids`` is the prompt grid given as arrays instead of
``points_per_side`` (not a setting one types; the grids are
``build_all_layer_point_grids(points_per_side, crop_n_layers,
crop_n_points_downscale_factor)``, as the official default).

The pipeline is the official one, crop by crop (the full image, then
``crop_n_layers`` layers of overlapping crops):

1. the image encoder runs once per crop (``SAM2ImagePredictor.set_image``:
   the crop resized to SAM 2's square 1024x1024 input, RGB);
2. the crop's grid of single foreground points (float32, as the official
   generator makes them) is decoded ``points_per_batch`` at a time by SAM 2's
   prompt encoder and mask decoder (its high-resolution features included),
   with ``multimask_output`` (3 masks per point) or without (1);
3. with ``use_m2m`` every output is decoded again with its own low-res
   logits (clamped to +-32, as the predictor returns them) as mask prompt,
   single-mask, ``points_per_batch`` at a time;
4. masks whose predicted IoU is not above ``pred_iou_thresh`` are dropped;
5. the low-res logits are upsampled to the crop (``SAM2Transforms.postprocess_masks``,
   which first fills holes and removes sprinkles up to ``min_mask_region_area``
   where SAM 2's CUDA extension is built: elsewhere it warns and skips, as the
   official generator does); the stability score is the IoU of these logits
   thresholded at ``mask_threshold + offset`` and ``mask_threshold - offset``;
   masks below ``stability_score_thresh`` are dropped;
6. boxes of the binary masks (logits > ``mask_threshold``), the crop-edge
   filter, then one box NMS per crop (predicted IoU as score), the boxes and
   points moved to the frame, and when there is more than one crop an NMS
   over all crops that prefers the smaller crop (``crop_nms_thresh``).

What is not the official code's is only where the work goes: the IoU filter
runs on the decoder's predictions before anything is upsampled (the
official predictor upsamples every output of every prompt to the crop first;
upsampling is per mask, so the survivors' logits are the same bits); the
survivors are upsampled in chunks, so memory stays bounded; the binary masks
that pass the filters stay bit-packed (8 per byte) until the NMS; only the
masks NMS keeps are placed in the frame and run-length encoded, by
pycocotools (``sgcli.structures.rle``) rather than the official Python loop,
and nothing is deep-copied. The decoder is SAM 2's own (``model.sam_mask_decoder``),
called exactly as ``SAM2ImagePredictor._predict`` calls it.

The low-res heatmap of a kept mask is the sigmoid of its 256x256 low-res
logits (clamped to +-32, the ones the official generator keeps; after
``use_m2m``, the refined ones), which cover the whole crop (SAM 2 resizes a
crop to its square input without padding), resampled bilinearly at the
heatmap grid's pixel centres (:func:`~sgcli.segment.base.heatmap_shape`,
long side 256; 0 outside the mask's crop), quantised to uint8.

Weights are never downloaded: :func:`load_sam2` reads a checkpoint as Meta
releases it (``sam2.1_hiera_tiny.pt``, ``sam2.1_hiera_small.pt``,
``sam2.1_hiera_base_plus.pt``, ``sam2.1_hiera_large.pt``, and SAM 2.0's
``sam2_hiera_*.pt``: ``{"model": state dict}``), finds the model from its
tensors (the Hiera trunk's width and block count, and whether it has SAM 2.1's
``no_obj_embed_spatial``), builds it from the ``sam2`` package's own config and
loads it strictly; it says what is wrong with any other file.
"""

from __future__ import annotations

import functools
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from sam2.build_sam import build_sam2
from sam2.modeling.sam2_base import SAM2Base
from sam2.sam2_image_predictor import SAM2ImagePredictor
from sam2.utils.amg import (
    batched_mask_to_box,
    build_all_layer_point_grids,
    calculate_stability_score,
    generate_crop_boxes,
    is_box_near_crop_edge,
    uncrop_boxes_xyxy,
    uncrop_points,
)
from torchvision.ops.boxes import batched_nms, box_area

from sgcli.device import resolve_device
from sgcli.errors import ConfigError
from sgcli.segment.base import Segmentator
from sgcli.segment.sam import _check_image, _describe, _first_line, _Kept, _state_dict_mismatch
from sgcli.store.digest import checkpoint_digest, state_sha256
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals, heatmap_shape, quantise_heatmap

#: size -> (the config's short name, the Hiera trunk's width, its number of blocks)
_SIZES = {
    "tiny": ("t", 96, 12),
    "small": ("s", 96, 16),
    "base_plus": ("b+", 112, 24),
    "large": ("l", 144, 48),
}
#: model name (the released checkpoint's file name without ``.pt``) -> its config in the sam2 package
MODELS = {
    f"{version}_hiera_{size}": f"configs/{version}/{version}_hiera_{short}.yaml"
    for version in ("sam2.1", "sam2")
    for size, (short, _, _) in _SIZES.items()
}
#: the checkpoint file Meta released for each model
CHECKPOINT_NAMES = {name: f"{name}.pt" for name in MODELS}
#: the tensor whose out channels give the Hiera trunk's width
WIDTH_KEY = "image_encoder.trunk.patch_embed.proj.weight"
#: a tensor only SAM 2.1's models have (``no_obj_embed_spatial: true`` in their configs)
SAM21_KEY = "no_obj_embed_spatial"
#: SAM 2's low-res logits are clamped to this magnitude where the predictor returns them
LOW_RES_CLAMP = 32.0
#: about how many float32 values one upsampling chunk may hold (64 MB)
_CHUNK_VALUES = 1 << 24
#: hex digits of the SHA-256 kept in ``config()``
_SHA_DIGITS = 12
_BLOCK = re.compile(r"image_encoder\.trunk\.blocks\.(\d+)\.")
_HINT = f"pass a checkpoint Meta released, e.g. {CHECKPOINT_NAMES['sam2.1_hiera_tiny']}"


class Sam2CheckpointError(ConfigError):
    """The file given as SAM 2 checkpoint is missing, unreadable or of another model."""


@dataclass(frozen=True)
class Sam2Config:
    """Settings of the SAM 2 backend (``SAM2AutomaticMaskGenerator``'s names and defaults)."""

    checkpoint: Path | None  # SAM 2 checkpoint (.pt) as Meta releases it; None with a given model
    #: the checkpoint's model (e.g. sam2.1_hiera_tiny), checked against its tensors; None: read from them
    model: str | None = None
    points_per_side: int = 32  # the prompt grid is points_per_side x points_per_side points
    points_per_batch: int = 64  # prompts decoded at once (memory only, not the output)
    pred_iou_thresh: float = 0.8  # keep masks whose predicted IoU is above this (0 = all)
    stability_score_thresh: float = 0.95  # keep masks at least this stable (0 = all)
    stability_score_offset: float = 1.0  # logit offset of the stability score's two thresholds
    mask_threshold: float = 0.0  # logit threshold of a binary mask
    box_nms_thresh: float = 0.7  # box IoU above which NMS drops the lower-scored mask
    crop_n_layers: int = 0  # layers of crops run again (layer i has (2**i)**2 crops; 0 = none)
    crop_nms_thresh: float = 0.7  # box IoU of the NMS between crops (smaller crops preferred)
    crop_overlap_ratio: float = 512 / 1500  # overlap of the first layer's crops, of the short side
    crop_n_points_downscale_factor: int = 1  # crop layer i has points_per_side / factor**i points a side
    #: fill holes and drop islands up to this area in the low-res masks (needs SAM 2's CUDA extension)
    min_mask_region_area: int = 0
    use_m2m: bool = False  # decode every mask once more with its own logits as mask prompt
    multimask_output: bool = True  # 3 masks per point (False: 1)
    device: str = "cpu"  # torch device: cpu, cuda, cuda:N

    def __post_init__(self) -> None:
        if self.model is not None and self.model not in MODELS:
            raise ConfigError(_unknown_model(self.model))
        if self.points_per_side < 1 or self.points_per_batch < 1:
            raise ConfigError(
                f"--points-per-side ({self.points_per_side}) and --points-per-batch "
                f"({self.points_per_batch}) must be at least 1"
            )
        if self.stability_score_offset < 0:
            raise ConfigError(
                f"--stability-score-offset is {self.stability_score_offset}; give a value >= 0"
            )
        if self.crop_n_layers < 0 or self.crop_n_points_downscale_factor < 1:
            raise ConfigError(
                f"crop_n_layers ({self.crop_n_layers}) must be >= 0 and "
                f"crop_n_points_downscale_factor ({self.crop_n_points_downscale_factor}) >= 1"
            )
        if not 0 <= self.crop_overlap_ratio < 1 or self.min_mask_region_area < 0:
            raise ConfigError(
                f"crop_overlap_ratio ({self.crop_overlap_ratio}) must be in [0, 1) and "
                f"min_mask_region_area ({self.min_mask_region_area}) >= 0"
            )
        last = self.points_per_side / self.crop_n_points_downscale_factor**self.crop_n_layers
        if int(last) < 1:  # build_all_layer_point_grids' points a side of the last layer
            raise ConfigError(
                f"--points-per-side {self.points_per_side} leaves no point in crop layer "
                f"{self.crop_n_layers} at crop_n_points_downscale_factor "
                f"{self.crop_n_points_downscale_factor}; give more points or fewer layers"
            )


class Sam2Segmentator(Segmentator):
    """SAM 2's automatic mask generation (see the module docstring) behind ``Segmentator``."""

    name = "sam2"

    def __init__(self, config: Sam2Config, model: SAM2Base | None = None) -> None:
        """
        Arguments:
          config: the settings; ``checkpoint`` is read unless ``model`` is given.
          model: an already built ``SAM2Base`` to use as it is (on its own device),
            e.g. a randomly initialised hiera-tiny in tests.
        """
        self.settings = config
        if model is None:
            if config.checkpoint is None:
                raise Sam2CheckpointError(
                    "no SAM 2 checkpoint given; pass --sam-checkpoint PATH to "
                    f"{CHECKPOINT_NAMES['sam2.1_hiera_tiny']} (or _small, _base_plus, _large)"
                )
            model = load_sam2(Path(config.checkpoint), config.device, config.model)
        self.model: SAM2Base = model.eval()
        area = config.min_mask_region_area
        with warnings.catch_warnings():  # SAM2Transforms scripts its resize: deprecated in torch 2.14
            warnings.filterwarnings("ignore", message=".*torch.jit.script.*", category=FutureWarning)
            self.predictor = SAM2ImagePredictor(self.model, max_hole_area=area, max_sprinkle_area=area)
        #: per crop layer, (P, 2) float64 prompt grid in [0, 1]^2, (x, y), row-major
        self.point_grids = build_all_layer_point_grids(
            config.points_per_side, config.crop_n_layers, config.crop_n_points_downscale_factor
        )
        self._weights: dict | None = None

    # ------------------------------------------------------------------ config
    def config(self) -> dict:
        """Every setting that changes the proposals, and which weights made them.

        ``device`` and ``points_per_batch`` are left out: they do not change the
        output (beyond float rounding in the decoder's batched products).
        """
        c = self.settings
        return {
            **self._weights_info(),
            "points_per_side": c.points_per_side,
            "pred_iou_thresh": c.pred_iou_thresh,
            "stability_score_thresh": c.stability_score_thresh,
            "stability_score_offset": c.stability_score_offset,
            "mask_threshold": c.mask_threshold,
            "box_nms_thresh": c.box_nms_thresh,
            "crop_n_layers": c.crop_n_layers,
            "crop_nms_thresh": c.crop_nms_thresh,
            "crop_overlap_ratio": c.crop_overlap_ratio,
            "crop_n_points_downscale_factor": c.crop_n_points_downscale_factor,
            "min_mask_region_area": c.min_mask_region_area,
            "use_m2m": c.use_m2m,
            "multimask_output": c.multimask_output,
            "heatmap": "sigmoid of low-res logits, long side 256",
        }

    def _weights_info(self) -> dict:
        if self._weights is None:
            path = self.settings.checkpoint
            if path is not None and Path(path).is_file():
                self._weights = {
                    "model": self.settings.model or model_name(self.model),
                    **checkpoint_digest(path, _SHA_DIGITS),
                }
            else:  # a model given in memory: name what it is and hash its tensors
                self._weights = {
                    "model": model_name(self.model),
                    "checkpoint": None,
                    "weights_sha256": state_sha256(self.model.state_dict(), typed=True)[:_SHA_DIGITS],
                }
        return dict(self._weights)

    # ----------------------------------------------------------------- propose
    @torch.inference_mode()
    def propose(self, frame: Frame) -> Proposals:
        """Candidate masks of ``frame`` (its ``rgb``, (H, W, 3) uint8 RGB).

        Returns the official generator's masks in its order: ``rles`` (N COCO
        RLEs), ``scores`` (N,) predicted IoU, ``stability`` (N,), ``points``
        (N, 2) prompt ``(x, y)`` in pixels, ``heatmaps`` (N, h, w) uint8.
        """
        image = _check_image(frame)
        if not image.flags.writeable:  # torchvision's to_tensor warns on a read-only array
            image = image.copy()
        height, width = image.shape[:2]
        c = self.settings
        crop_boxes, layers = generate_crop_boxes((height, width), c.crop_n_layers, c.crop_overlap_ratio)
        crops = [self._process_crop(image, box, layer) for box, layer in zip(crop_boxes, layers)]
        return self._proposals(crops, len(crop_boxes), height, width)

    def _process_crop(self, image: np.ndarray, crop_box: list[int], layer: int) -> _Crop:
        """The masks of one crop after its NMS, boxes and points in frame pixels."""
        x0, y0, x1, y1 = crop_box
        height, width = image.shape[:2]
        cropped = image[y0:y1, x0:x1, :]
        crop_hw = cropped.shape[:2]
        self.predictor.set_image(cropped)
        kept = _Kept()
        try:
            # the official points: the grid scaled to the crop, float32 on the model's device
            points = self.point_grids[layer] * np.array(crop_hw)[None, ::-1]
            step = self.settings.points_per_batch
            geometry = _CropGeometry(crop_box, height, width)
            for start in range(0, len(points), step):
                self._process_batch(points[start : start + step], geometry, kept)
        finally:
            self.predictor.reset_predictor()
        crop = _Crop(crop_box)
        if kept.empty:
            return crop
        boxes, iou_preds, stability, crop_points = kept.tensors()
        keep = batched_nms(
            boxes.float(),
            iou_preds,
            torch.zeros_like(boxes[:, 0]),  # one category
            iou_threshold=self.settings.box_nms_thresh,
        )
        order = keep.cpu().numpy()
        crop.boxes = uncrop_boxes_xyxy(boxes[keep], crop_box)
        crop.iou_preds = iou_preds[keep]
        crop.stability = stability[keep]
        crop.points = uncrop_points(crop_points[keep], crop_box)
        crop.packed = kept.packed()[order]
        crop.heatmaps = kept.heatmaps()[order]
        return crop

    def _process_batch(self, points: np.ndarray, geometry: _CropGeometry, kept: _Kept) -> None:
        """Decode B prompts (``points``: (B, 2) float64 crop pixels) and keep what passes."""
        c = self.settings
        transforms = self.predictor._transforms
        crop_hw = geometry.crop_hw
        points_t = torch.as_tensor(points, dtype=torch.float32, device=self.predictor.device)
        in_points = transforms.transform_coords(points_t, normalize=True, orig_hw=crop_hw)
        in_labels = torch.ones(in_points.shape[0], dtype=torch.int, device=in_points.device)
        low_res, iou_preds = self._decode(in_points[:, None, :], in_labels[:, None], None, c.multimask_output)
        outputs = low_res.shape[1]
        low_res = low_res.flatten(0, 1)  # (B*K, L, L) logits, prompt-major
        iou_preds = iou_preds.flatten(0, 1)
        mask_points = points_t.repeat_interleave(outputs, dim=0)
        if c.use_m2m:
            low_res, iou_preds = self._refine(mask_points, low_res, crop_hw)

        if c.pred_iou_thresh > 0.0:
            index = torch.nonzero(iou_preds > c.pred_iou_thresh).flatten()
        else:
            index = torch.arange(len(iou_preds), device=iou_preds.device)
        if len(index) == 0:
            return
        chunk = max(1, _CHUNK_VALUES // (crop_hw[0] * crop_hw[1]))
        for part in torch.split(index, chunk):
            self._process_chunk(low_res[part], iou_preds[part], mask_points[part], geometry, kept)

    def _decode(
        self,
        point_coords: torch.Tensor,
        point_labels: torch.Tensor,
        mask_input: torch.Tensor | None,
        multimask_output: bool,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """SAM 2's prompt encoder and mask decoder, as ``SAM2ImagePredictor._predict`` runs them.

        Arguments:
          point_coords: (B, N, 2) float32 points in the model's input pixels.
          point_labels: (B, N) int labels.
          mask_input: (B, 1, L, L) low-res logits as mask prompts, or None.

        Returns:
          (B, K, L, L) low-res logits (not clamped) and (B, K) predicted IoU;
          the predictor's upsampling is left to the caller.
        """
        sparse, dense = self.model.sam_prompt_encoder(
            points=(point_coords, point_labels), boxes=None, masks=mask_input
        )
        features = self.predictor._features
        high_res = [level[-1].unsqueeze(0) for level in features["high_res_feats"]]
        low_res, iou_preds, _, _ = self.model.sam_mask_decoder(
            image_embeddings=features["image_embed"][-1].unsqueeze(0),
            image_pe=self.model.sam_prompt_encoder.get_dense_pe(),
            sparse_prompt_embeddings=sparse,
            dense_prompt_embeddings=dense,
            multimask_output=multimask_output,
            repeat_image=point_coords.shape[0] > 1,
            high_res_features=high_res,
        )
        return low_res, iou_preds

    def _refine(
        self, points: torch.Tensor, low_res: torch.Tensor, crop_hw: tuple[int, int]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``use_m2m``: every output decoded again, single-mask, with its own logits as mask prompt.

        As ``SAM2AutomaticMaskGenerator.refine_with_m2m``: (M, 2) float32 crop
        points and (M, L, L) logits, ``points_per_batch`` at a time; returns the
        refined (M, L, L) logits and (M,) predicted IoU.
        """
        in_points = self.predictor._transforms.transform_coords(points, normalize=True, orig_hw=crop_hw)
        labels = torch.ones(in_points.shape[0], dtype=torch.int, device=in_points.device)
        mask_input = torch.clamp(low_res, -LOW_RES_CLAMP, LOW_RES_CLAMP)  # as _predict returns it
        step = self.settings.points_per_batch
        refined, ious = [], []
        for start in range(0, len(in_points), step):
            part = slice(start, start + step)
            out, iou = self._decode(
                in_points[part, None, :], labels[part, None], mask_input[part, None, :], False
            )
            refined.append(out[:, 0])
            ious.append(iou[:, 0])
        return torch.cat(refined), torch.cat(ious)

    def _process_chunk(
        self,
        low_res: torch.Tensor,
        iou_preds: torch.Tensor,
        points: torch.Tensor,
        geometry: _CropGeometry,
        kept: _Kept,
    ) -> None:
        """Stability, binary masks and boxes of C masks that passed the IoU filter.

        Arguments:
          low_res: (C, L, L) low-res logits.
          iou_preds: (C,) predicted IoU.
          points: (C, 2) float32 prompt points in crop pixels.
        """
        c = self.settings
        # (C, h, w) logits over the crop, as SAM2Transforms.postprocess_masks gives them
        logits = self.predictor._transforms.postprocess_masks(low_res[:, None], geometry.crop_hw)[:, 0]
        stability = calculate_stability_score(logits, c.mask_threshold, c.stability_score_offset)
        if c.stability_score_thresh > 0.0:
            keep = stability >= c.stability_score_thresh
            logits, low_res, iou_preds, stability, points = (
                logits[keep],
                low_res[keep],
                iou_preds[keep],
                stability[keep],
                points[keep],
            )
        masks = logits > c.mask_threshold  # (C, h, w) bool
        del logits
        boxes = batched_mask_to_box(masks)  # (C', 4) XYXY, crop pixels
        edge = is_box_near_crop_edge(boxes, geometry.crop_box, [0, 0, geometry.width, geometry.height])
        if bool(edge.any()):
            keep = ~edge
            masks, low_res, boxes = masks[keep], low_res[keep], boxes[keep]
            iou_preds, stability, points = iou_preds[keep], stability[keep], points[keep]
        if len(masks) == 0:
            return
        kept.add(
            boxes=boxes,
            iou_preds=iou_preds,
            stability=stability,
            points=points,
            packed=np.packbits(masks.flatten(1).cpu().numpy(), axis=1),
            heatmaps=geometry.heatmaps(torch.clamp(low_res, -LOW_RES_CLAMP, LOW_RES_CLAMP)),
        )

    def _proposals(self, crops: list[_Crop], n_crops: int, height: int, width: int) -> Proposals:
        """The NMS between crops (if several), then the kept masks placed in the frame and encoded."""
        crops = [crop for crop in crops if crop.boxes is not None]
        if not crops:
            return Proposals(
                height,
                width,
                [],
                np.zeros(0, np.float32),
                np.zeros(0, np.float32),
                np.zeros((0, 2), np.float32),
                np.zeros((0, *heatmap_shape(height, width)), np.uint8),
            )
        boxes = torch.cat([crop.boxes for crop in crops])
        iou_preds = torch.cat([crop.iou_preds for crop in crops]).cpu()
        stability = torch.cat([crop.stability for crop in crops]).cpu()
        points = torch.cat([crop.points for crop in crops]).cpu()
        heatmaps = np.concatenate([crop.heatmaps for crop in crops])
        source = np.concatenate([np.full(len(crop.boxes), i) for i, crop in enumerate(crops)])
        row = np.concatenate([np.arange(len(crop.boxes)) for crop in crops])
        if n_crops > 1:  # the official generator's NMS between crops: smaller crops preferred
            crop_boxes = torch.tensor([crop.box for crop in crops for _ in range(len(crop.boxes))])
            scores = (1 / box_area(crop_boxes)).to(boxes.device)
            keep = batched_nms(
                boxes.float(),
                scores,
                torch.zeros_like(boxes[:, 0]),  # one category
                iou_threshold=self.settings.crop_nms_thresh,
            ).cpu()
        else:
            keep = torch.arange(len(boxes))
        order = keep.numpy()
        masks = np.zeros((len(order), height, width), bool)
        for i, crop in enumerate(crops):
            mine = np.flatnonzero(source[order] == i)
            if len(mine) == 0:
                continue
            x0, y0, x1, y1 = crop.box
            size = (y1 - y0) * (x1 - x0)
            bits = np.unpackbits(crop.packed[row[order[mine]]], axis=1, count=size)
            masks[mine, y0:y1, x0:x1] = bits.reshape(-1, y1 - y0, x1 - x0).view(bool)
        return Proposals(
            height,
            width,
            rle_utils.encode(masks),
            iou_preds[keep].numpy(),
            stability[keep].numpy(),
            points[keep].numpy(),
            heatmaps[order],
        )


class _Crop:
    """The masks of one crop after its NMS (None until some pass), boxes and points in the frame."""

    def __init__(self, box: list[int]) -> None:
        self.box = box
        self.boxes: torch.Tensor | None = None  # (M, 4) XYXY frame pixels
        self.iou_preds: torch.Tensor | None = None  # (M,)
        self.stability: torch.Tensor | None = None  # (M,)
        self.points: torch.Tensor | None = None  # (M, 2) float32 frame pixels
        self.packed: np.ndarray | None = None  # (M, ceil(h*w/8)) uint8, crop-sized masks
        self.heatmaps: np.ndarray | None = None  # (M, h', w') uint8, frame heatmap grid


@dataclass(frozen=True)
class _CropGeometry:
    """Where one crop lies in the frame (SAM 2's low-res logits cover the whole crop)."""

    crop_box: list[int]  # x0, y0, x1, y1 in frame pixels
    height: int  # the frame
    width: int

    @property
    def crop_hw(self) -> tuple[int, int]:
        x0, y0, x1, y1 = self.crop_box
        return y1 - y0, x1 - x0

    @functools.cached_property
    def _grid(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(1, h', w', 2) grid_sample grid of the frame's heatmap pixel centres in the crop's
        low-res logits, and (h', w') float32: 1 where the centre lies in the crop."""
        h, w = heatmap_shape(self.height, self.width)
        x0, y0, x1, y1 = self.crop_box
        # heatmap pixel centres in frame pixels, then in [0, 1] across the crop
        ys = ((torch.arange(h, dtype=torch.float64) + 0.5) * self.height / h - y0) / (y1 - y0)
        xs = ((torch.arange(w, dtype=torch.float64) + 0.5) * self.width / w - x0) / (x1 - x0)
        grid = torch.stack(torch.meshgrid(xs * 2 - 1, ys * 2 - 1, indexing="xy"), dim=-1)
        inside = ((ys >= 0) & (ys <= 1))[:, None] & ((xs >= 0) & (xs <= 1))[None, :]
        return grid[None].float(), inside.float()

    def heatmaps(self, low_res: torch.Tensor) -> np.ndarray:
        """(C, L, L) low-res logits over the crop -> (C, h', w') uint8 sigmoid probabilities."""
        grid, inside = self._grid
        grid = grid.to(low_res.device).expand(len(low_res), -1, -1, -1)
        x = F.grid_sample(
            low_res[:, None], grid, mode="bilinear", padding_mode="border", align_corners=False
        )
        probabilities = torch.sigmoid(x[:, 0]) * inside.to(low_res.device)
        return quantise_heatmap(probabilities.cpu().numpy())


# ---------------------------------------------------------------------- loading
def load_sam2(checkpoint: Path, device: str, model: str | None = None) -> SAM2Base:
    """Build the SAM 2 model of ``checkpoint`` (found from its tensors) with its weights on ``device``.

    The file is read with ``torch.load(weights_only=True)``; its model is found
    from its tensor shapes before anything is built (and checked against
    ``model`` when given), built from the sam2 package's config for it (with the
    postprocessing settings ``build_sam2`` applies by default), and the state
    dict is loaded with ``strict=True``. Every failure is a one-line
    :class:`Sam2CheckpointError` or :class:`~sgcli.errors.ConfigError`.
    """
    if model is not None and model not in MODELS:
        raise ConfigError(_unknown_model(model))
    torch_device = resolve_device(device)
    checkpoint = Path(checkpoint)
    state = read_state_dict(checkpoint)
    found = checkpoint_model(state, checkpoint)
    if model is not None and found != model:
        raise Sam2CheckpointError(
            f"{checkpoint}: a {found} checkpoint, but the model asked for is {model}; "
            f"leave the model out (it is read from the checkpoint) or pass {found}"
        )
    sam2_model = build_sam2(MODELS[found], None, device="cpu", mode="eval")
    problem = _state_dict_mismatch(sam2_model, state)
    if problem:
        raise Sam2CheckpointError(
            f"{checkpoint}: does not fit SAM 2 {found} ({problem}); "
            f"pass the checkpoint Meta released, {CHECKPOINT_NAMES[found]}"
        )
    try:
        sam2_model.load_state_dict(state, strict=True)
    except RuntimeError as err:  # anything the check above did not foresee
        raise Sam2CheckpointError(
            f"{checkpoint}: does not fit SAM 2 {found} ({_first_line(err)}); "
            f"pass the checkpoint Meta released, {CHECKPOINT_NAMES[found]}"
        ) from err
    del state
    return sam2_model.to(torch_device).eval()


def read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of a released SAM 2 checkpoint (``{"model": state dict}``, on the CPU),
    or a one-line Sam2CheckpointError."""
    path = Path(path)
    if path.is_dir():
        raise Sam2CheckpointError(
            f"{path}: a directory, not a SAM 2 checkpoint; pass --sam-checkpoint PATH to "
            f"{CHECKPOINT_NAMES['sam2.1_hiera_tiny']} (or _small, _base_plus, _large)"
        )
    if not path.is_file():
        raise Sam2CheckpointError(
            f"{path}: SAM 2 checkpoint not found; pass --sam-checkpoint PATH to "
            f"{CHECKPOINT_NAMES['sam2.1_hiera_tiny']} (or _small, _base_plus, _large)"
        )
    try:
        content = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch.load raises many types (unpickling, zip, EOF, ...)
        raise Sam2CheckpointError(
            f"{path}: not a SAM 2 checkpoint (torch.load failed: {_first_line(err)}); {_HINT}"
        ) from err
    if isinstance(content, dict) and "model" not in content and "image_encoder.patch_embed.proj.weight" in content:
        raise Sam2CheckpointError(
            f"{path}: a SAM (1) state dict, not a SAM 2 checkpoint; use it with --segmentator sam, "
            f"or {_HINT}"
        )
    if not isinstance(content, dict) or not isinstance(content.get("model"), dict):
        raise Sam2CheckpointError(
            f"{path}: not a SAM 2 checkpoint (it holds {_describe(content)}, not "
            f"{{'model': state dict}} as Meta releases them); {_HINT}"
        )
    state = content["model"]
    if not state:
        raise Sam2CheckpointError(f"{path}: not a SAM 2 checkpoint (its 'model' is empty); {_HINT}")
    bad = [k for k, v in state.items() if not isinstance(k, str) or not torch.is_tensor(v)]
    if bad:
        key = bad[0]
        raise Sam2CheckpointError(
            f"{path}: not a SAM 2 checkpoint ({len(bad)} of the {len(state)} entries of its 'model' "
            f"are not named tensors, e.g. {str(key)[:60]!r}: {_describe(state[key])}); {_HINT}"
        )
    return state


def checkpoint_model(state: dict[str, torch.Tensor], path: Path) -> str:
    """The model (e.g. ``sam2.1_hiera_tiny``) of a SAM 2 state dict, from its tensors:
    the Hiera trunk's width and number of blocks, and SAM 2.1's ``no_obj_embed_spatial``."""
    weight = state.get(WIDTH_KEY)
    if weight is None:
        example = next(iter(state))
        raise Sam2CheckpointError(
            f"{path}: not a SAM 2 checkpoint (no {WIDTH_KEY} among its {len(state)} tensors, "
            f"e.g. {example[:60]!r}); {_HINT}"
        )
    width = int(weight.shape[0]) if weight.ndim == 4 else -1
    blocks = len({int(m.group(1)) for k in state if (m := _BLOCK.match(k))})
    version = "sam2.1" if SAM21_KEY in state else "sam2"
    for size, (_, size_width, size_blocks) in _SIZES.items():
        if (width, blocks) == (size_width, size_blocks):
            return f"{version}_hiera_{size}"
    known = ", ".join(f"{size} ({w} wide, {b} blocks)" for size, (_, w, b) in _SIZES.items())
    raise Sam2CheckpointError(
        f"{path}: its Hiera trunk is {width} wide with {blocks} blocks, none of "
        f"{known}; {_HINT}"
    )


def model_name(model: torch.nn.Module) -> str:
    """The model name of a built SAM 2 (e.g. ``sam2.1_hiera_tiny``), else ``custom-<width>x<blocks>``."""
    try:
        width = int(model.image_encoder.trunk.patch_embed.proj.weight.shape[0])
        blocks = len(model.image_encoder.trunk.blocks)
    except AttributeError:
        return "custom"
    version = "sam2.1" if getattr(model, SAM21_KEY, None) is not None else "sam2"
    for size, (_, size_width, size_blocks) in _SIZES.items():
        if (width, blocks) == (size_width, size_blocks):
            return f"{version}_hiera_{size}"
    return f"custom-{width}x{blocks}"


def _unknown_model(model: str) -> str:
    return f"unknown SAM 2 model {model!r}; choose {', '.join(MODELS)}"
