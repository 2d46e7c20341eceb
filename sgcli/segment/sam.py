"""``sam``: Segment Anything's automatic mask generation, doing only the work that is kept.

The output is exactly what segment-anything's
``SamAutomaticMaskGenerator(model, points_per_side, points_per_batch,
pred_iou_thresh, stability_score_thresh, stability_score_offset,
box_nms_thresh, crop_n_layers=0, min_mask_region_area=0,
output_mode="binary_mask")`` returns for the same model and image: the same
masks in the same order, with the same predicted IoU, stability score and
prompt point. The pipeline is the official one:

1. the image encoder runs once (``SamPredictor.set_image``, RGB, HWC uint8);
2. a regular grid of ``points_per_side**2`` single foreground points is
   decoded ``points_per_batch`` at a time with ``multimask_output=True``
   (3 masks per point) by SAM's mask decoder;
3. masks whose predicted IoU is not above ``pred_iou_thresh`` are dropped;
4. the stability score is the IoU of the full-resolution logits thresholded
   at ``mask_threshold + offset`` and ``mask_threshold - offset``; masks below
   ``stability_score_thresh`` are dropped;
5. boxes of the binary masks (logits > ``mask_threshold``), the crop-edge
   filter of the full-image crop (which keeps every box), then one box NMS
   (torchvision's ``batched_nms``, predicted IoU as the score) over all
   batches.

What is not the official code's is only where the work goes:

- the decoder (:mod:`sgcli.segment.sam_decoder`) computes the image-side
  work all prompts of a batch share once, and the mask branch (output
  upscaling, hypernetwork product) only for prompts with an output whose
  predicted IoU is above ``pred_iou_thresh``, and on a CPU runs the
  image-side work on small groups of prompts (``CPU_CHUNK_BYTES``); its
  outputs are the official decoder's bits;
- the IoU filter runs on the decoder's (3B,) IoU predictions before anything
  is upsampled; the official code upsamples every mask to full resolution
  first. Upsampling is per mask, so the survivors' logits are bit-identical;
- the first upsampling (low-res -> the square model input) is computed only
  over the rows and columns the unpadded image covers (plus one low-res row
  and column of support); the official code computes the whole square and
  then crops the padding off. The interpolation weights of a kept output
  pixel depend only on its index and the scale (exactly 1/4 in both), so
  those pixels are bit-identical;
- survivors are processed in chunks, so memory stays bounded;
- the binary masks that pass the filters are kept bit-packed (8 per byte)
  until NMS; only NMS's survivors are run-length encoded, by pycocotools
  (``sgcli.structures.rle``) rather than the official Python loop, and nothing
  is deep-copied (``MaskData.cat``/``filter`` copy every RLE list).

The low-res heatmap of a kept mask is the sigmoid of its low-res (for SAM,
256x256) logits, resampled bilinearly from the part of the low-res grid that
covers the unpadded image to :func:`~sgcli.segment.base.heatmap_shape` (long
side 256), quantised to uint8.

Weights are never downloaded: :func:`load_sam` reads a state dict as Meta
releases it (``sam_vit_h_4b8939.pth``, ``sam_vit_l_0b3195.pth``,
``sam_vit_b_01ec64.pth``) and says what is wrong with any other file.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from segment_anything import SamPredictor, sam_model_registry
from segment_anything.modeling import Sam
from segment_anything.utils.amg import (
    batched_mask_to_box,
    build_point_grid,
    calculate_stability_score,
    is_box_near_crop_edge,
)
from torchvision.ops.boxes import batched_nms

from sgcli.device import resolve_device
from sgcli.errors import ConfigError, DataError
from sgcli.segment.base import Segmentator
from sgcli.segment.sam_decoder import CPU_CHUNK_BYTES, DecodedPrompts, decode_prompts
from sgcli.store.digest import checkpoint_digest, state_sha256
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals, heatmap_shape, quantise_heatmap

#: the model sizes Meta released, by the width of their image encoder
MODELS = {"vit_h": 1280, "vit_l": 1024, "vit_b": 768}
#: the checkpoint file Meta released for each model size
CHECKPOINT_NAMES = {
    "vit_h": "sam_vit_h_4b8939.pth",
    "vit_l": "sam_vit_l_0b3195.pth",
    "vit_b": "sam_vit_b_01ec64.pth",
}
#: encoder autocast settings -> the autocast dtype (None: float32, no autocast)
ENCODER_AUTOCAST = {"off": None, "bf16": torch.bfloat16, "fp16": torch.float16}
#: the tensor whose out channels give a state dict's model size
WIDTH_KEY = "image_encoder.patch_embed.proj.weight"
#: about how many float32 values one upsampling chunk may hold (64 MB)
_CHUNK_VALUES = 1 << 24
#: hex digits of the SHA-256 kept in ``config()``
_SHA_DIGITS = 12


class SamCheckpointError(ConfigError):
    """The file given as SAM checkpoint is missing, unreadable or of another model."""


@dataclass(frozen=True)
class SamConfig:
    """Settings of the SAM backend (segment-anything's names and defaults)."""

    checkpoint: Path | None  # SAM state dict (.pth) as Meta releases it; None with a given model
    model: str = "vit_h"  # model size of the checkpoint: vit_h, vit_l or vit_b
    points_per_side: int = 32  # the prompt grid is points_per_side x points_per_side points
    points_per_batch: int = 64  # prompts decoded at once (memory only, not the output)
    pred_iou_thresh: float = 0.88  # keep masks whose predicted IoU is above this (0 = all)
    stability_score_thresh: float = 0.95  # keep masks at least this stable (0 = all)
    stability_score_offset: float = 1.0  # logit offset of the stability score's two thresholds
    box_nms_thresh: float = 0.7  # box IoU above which NMS drops the lower-scored mask
    mask_threshold: float = 0.0  # logit threshold of a binary mask (SAM's Sam.mask_threshold)
    device: str = "cpu"  # torch device: cpu, cuda, cuda:N
    #: the image encoder under torch.autocast: "off" (float32, the official bits),
    #: "bf16" or "fp16" (faster on a GPU; masks differ from the official ones)
    encoder_autocast: str = "off"

    def __post_init__(self) -> None:
        if self.encoder_autocast not in ENCODER_AUTOCAST:
            raise ConfigError(
                f"unknown --sam-encoder-autocast {self.encoder_autocast!r}; "
                f"choose {', '.join(ENCODER_AUTOCAST)}"
            )
        _refuse_cpu_autocast(self.encoder_autocast, self.device.split(":")[0])
        if self.model not in MODELS:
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


def _refuse_cpu_autocast(encoder_autocast: str, device_type: str) -> None:
    """Encoder autocast is a GPU option: on this project's CPUs (no bf16/fp16 units)
    bf16 autocast ran vit_b's encoder blocks 5-12x slower than float32 (docs/propose.md)."""
    if encoder_autocast != "off" and device_type == "cpu":
        raise ConfigError(
            f"--sam-encoder-autocast {encoder_autocast} is for --device cuda (on a CPU it is "
            "several times slower than float32 and not bit-identical); leave it off on a CPU"
        )


class SamSegmentator(Segmentator):
    """SAM's automatic mask generation (see the module docstring) behind ``Segmentator``."""

    name = "sam"

    def __init__(self, config: SamConfig, model: torch.nn.Module | None = None) -> None:
        """
        Arguments:
          config: the settings; ``checkpoint`` is read unless ``model`` is given.
          model: an already built ``Sam`` to use as it is (on its own device),
            e.g. a tiny randomly initialised one in tests.
        """
        self.settings = config
        if model is None:
            if config.checkpoint is None:
                raise SamCheckpointError(
                    "no SAM checkpoint given; pass --sam-checkpoint PATH to "
                    f"{CHECKPOINT_NAMES['vit_h']} (or vit_l/vit_b)"
                )
            model = load_sam(config.model, Path(config.checkpoint), config.device)
        self.model: Sam = model.eval()
        self.predictor = SamPredictor(self.model)
        #: (P, 2) float64 prompt grid in [0, 1]^2, (x, y), row-major like the official one
        self.point_grid = build_point_grid(config.points_per_side)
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
            "box_nms_thresh": c.box_nms_thresh,
            "mask_threshold": c.mask_threshold,
            "crop_n_layers": 0,
            "min_mask_region_area": 0,
            "heatmap": "sigmoid of low-res logits, long side 256",
            # only when on, so that float32 runs keep the keys they had
            **({"encoder_autocast": c.encoder_autocast} if c.encoder_autocast != "off" else {}),
        }

    def _weights_info(self) -> dict:
        if self._weights is None:
            path = self.settings.checkpoint
            if path is not None and Path(path).is_file():
                self._weights = {
                    "model": self.settings.model,
                    **checkpoint_digest(path, _SHA_DIGITS),
                }
            else:  # a model given in memory: name what it is and hash its tensors
                self._weights = {
                    "model": model_type(self.model),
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
        height, width = image.shape[:2]
        self._set_image(image)
        try:
            kept = self._generate(image)
        finally:
            self.predictor.reset_image()
        return self._proposals(kept, height, width)

    def _set_image(self, image: np.ndarray) -> None:
        """``SamPredictor.set_image``: the image encoder, under autocast if asked."""
        dtype = ENCODER_AUTOCAST[self.settings.encoder_autocast]
        if dtype is None:
            self.predictor.set_image(image, image_format="RGB")
            return
        _refuse_cpu_autocast(self.settings.encoder_autocast, self.model.device.type)  # a model given in memory
        with torch.autocast(self.model.device.type, dtype=dtype):
            self.predictor.set_image(image, image_format="RGB")
        # the decoder runs in float32, as the official one
        self.predictor.features = self.predictor.features.float()

    def _generate(self, image: np.ndarray) -> _Kept:
        """Decode every point batch and filter; returns what passed, before NMS."""
        height, width = image.shape[:2]
        geometry = _Geometry.of(self.predictor, height, width)
        image_pe = self.model.prompt_encoder.get_dense_pe()
        points = self.point_grid * np.array([[width, height]])  # (P, 2) float64 pixels
        kept = _Kept()
        step = self.settings.points_per_batch
        for start in range(0, len(points), step):
            self._process_batch(points[start : start + step], geometry, image_pe, kept)
        return kept

    def _process_batch(
        self, points: np.ndarray, geometry: _Geometry, image_pe: torch.Tensor, kept: _Kept
    ) -> None:
        """Decode B prompts (``points``: (B, 2) float64 pixels) and keep what passes."""
        c = self.settings
        decoded = self._decode(points, geometry, image_pe)
        outputs = decoded.iou_preds.shape[1]
        rows = decoded.rows.cpu()
        low_res = decoded.low_res.flatten(0, 1)  # (M*K, L, L) logits, prompt-major
        iou_preds = decoded.iou_preds[decoded.rows].flatten()  # (M*K,)
        mask_points = torch.as_tensor(points[rows.numpy()].repeat(outputs, axis=0))

        if c.pred_iou_thresh > 0.0:
            index = torch.nonzero(iou_preds > c.pred_iou_thresh).flatten()
        else:
            index = torch.arange(len(iou_preds), device=iou_preds.device)
        if len(index) == 0:
            return
        chunk = max(1, _CHUNK_VALUES // geometry.canvas_values)
        for part in torch.split(index, chunk):
            self._process_chunk(
                low_res[part], iou_preds[part], mask_points[part.cpu()], geometry, kept
            )

    def _decode(
        self, points: np.ndarray, geometry: _Geometry, image_pe: torch.Tensor
    ) -> DecodedPrompts:
        """The decoder's multimask outputs for B prompts, masks only where an IoU passes.

        The prompts are encoded exactly as ``SamPredictor.predict_torch`` does;
        :func:`~sgcli.segment.sam_decoder.decode_prompts` returns the official
        decoder's bits, computing the shared image-side work once and the
        masks only of prompts with an output above ``pred_iou_thresh``.
        """
        thresh = self.settings.pred_iou_thresh
        sparse, dense = self._prompt_embeddings(points, geometry)
        return decode_prompts(
            self.model.mask_decoder,
            self.predictor.features,
            image_pe,
            sparse,
            dense[:1],
            multimask_output=True,
            iou_thresh=thresh if thresh > 0.0 else None,
            chunk_bytes=CPU_CHUNK_BYTES,
        )

    def _prompt_embeddings(
        self, points: np.ndarray, geometry: _Geometry
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, 2, C) sparse and (B, C, h, w) dense embeddings of B single foreground points."""
        device = self.model.device
        transformed = self.predictor.transform.apply_coords(points, geometry.original_size)
        in_points = torch.as_tensor(transformed, device=device)
        in_labels = torch.ones(in_points.shape[0], dtype=torch.int, device=device)
        return self.model.prompt_encoder(
            points=(in_points[:, None, :], in_labels[:, None]), boxes=None, masks=None
        )

    def _process_chunk(
        self,
        low_res: torch.Tensor,
        iou_preds: torch.Tensor,
        points: torch.Tensor,
        geometry: _Geometry,
        kept: _Kept,
    ) -> None:
        """Stability, binary masks and boxes of C masks that passed the IoU filter.

        Arguments:
          low_res: (C, L, L) low-res logits.
          iou_preds: (C,) predicted IoU.
          points: (C, 2) float64 prompt points in pixels.
        """
        c = self.settings
        logits = geometry.upscale(low_res)  # (C, H, W), as Sam.postprocess_masks
        stability = calculate_stability_score(logits, c.mask_threshold, c.stability_score_offset)
        masks = logits > c.mask_threshold  # (C, H, W) bool
        del logits
        if c.stability_score_thresh > 0.0:
            keep = stability >= c.stability_score_thresh
            masks, low_res, iou_preds, stability = (
                masks[keep],
                low_res[keep],
                iou_preds[keep],
                stability[keep],
            )
            points = points[keep.cpu()]
        boxes = batched_mask_to_box(masks)  # (C', 4) XYXY
        # the official crop-edge filter; for the full-image crop it keeps every box
        crop = [0, 0, geometry.width, geometry.height]
        edge = is_box_near_crop_edge(boxes, crop, crop)
        if bool(edge.any()):
            keep = ~edge
            masks, low_res, boxes = masks[keep], low_res[keep], boxes[keep]
            iou_preds, stability, points = iou_preds[keep], stability[keep], points[keep.cpu()]
        if len(masks) == 0:
            return
        kept.add(
            boxes=boxes,
            iou_preds=iou_preds,
            stability=stability,
            points=points,
            packed=np.packbits(masks.flatten(1).cpu().numpy(), axis=1),
            heatmaps=geometry.heatmaps(low_res),
        )

    def _proposals(self, kept: _Kept, height: int, width: int) -> Proposals:
        """NMS over all batches, then RLE-encode only the masks NMS keeps."""
        hm_shape = heatmap_shape(height, width)
        if kept.empty:
            return Proposals(
                height,
                width,
                [],
                np.zeros(0, np.float32),
                np.zeros(0, np.float32),
                np.zeros((0, 2), np.float32),
                np.zeros((0, *hm_shape), np.uint8),
            )
        boxes, iou_preds, stability, points = kept.tensors()
        keep = batched_nms(
            boxes.float(),
            iou_preds,
            torch.zeros(len(boxes), device=boxes.device),  # one category
            iou_threshold=self.settings.box_nms_thresh,
        ).cpu()
        order = keep.numpy()
        packed = kept.packed()[order]
        masks = np.unpackbits(packed, axis=1, count=height * width).reshape(-1, height, width)
        return Proposals(
            height,
            width,
            rle_utils.encode(masks.view(bool)),
            iou_preds.cpu()[keep].numpy(),
            stability.cpu()[keep].numpy(),
            points[keep].numpy(),
            kept.heatmaps()[order],
        )


class _Kept:
    """The masks of a frame (SAM 2: of a crop) that passed the filters, batch after batch
    (before NMS); ``sgcli.segment.sam2`` keeps its masks in it too."""

    def __init__(self) -> None:
        self.parts: dict[str, list] = {
            k: [] for k in ("boxes", "iou_preds", "stability", "points", "packed", "heatmaps")
        }

    def add(self, **values) -> None:
        for key, value in values.items():
            self.parts[key].append(value)

    @property
    def empty(self) -> bool:
        return not self.parts["boxes"]

    def tensors(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(M, 4) boxes, (M,) IoU, (M,) stability, (M, 2) points (SAM: float64 frame pixels;
        SAM 2: float32 crop pixels)."""
        return tuple(
            torch.cat(self.parts[k]) for k in ("boxes", "iou_preds", "stability", "points")
        )

    def packed(self) -> np.ndarray:
        """(M, ceil(H*W/8)) uint8 bit-packed masks (SAM 2: crop-sized), rows in C order."""
        return np.concatenate(self.parts["packed"])

    def heatmaps(self) -> np.ndarray:
        """(M, h, w) uint8 quantised heatmaps on the frame's heatmap grid."""
        return np.concatenate(self.parts["heatmaps"])


@dataclass(frozen=True)
class _Geometry:
    """Where one frame lies in SAM's square input and its low-res output."""

    height: int  # the frame
    width: int
    input_h: int  # the frame resized to the model input (long side img_size), unpadded
    input_w: int
    img_size: int  # the square model input (1024 for SAM)
    low: int  # side of the low-res logits (256 for SAM)
    heatmap_hw: tuple[int, int]

    @classmethod
    def of(cls, predictor: SamPredictor, height: int, width: int) -> _Geometry:
        input_h, input_w = predictor.input_size
        feat = predictor.features.shape[-1]
        return cls(
            height,
            width,
            int(input_h),
            int(input_w),
            int(predictor.model.image_encoder.img_size),
            4 * int(feat),  # the decoder upscales the embedding 4x
            heatmap_shape(height, width),
        )

    @property
    def original_size(self) -> tuple[int, int]:
        return self.height, self.width

    @functools.cached_property
    def support(self) -> tuple[int, int]:
        """Low-res rows and columns the unpadded input needs in the first upsampling.

        Output row i of the square upsampling reads low-res rows floor(s) and
        floor(s) + 1 with s = (i + 0.5) / scale - 0.5, so rows below
        ceil(input_h / scale) + 1 suffice; the same holds for columns.
        """
        scale = self.img_size // self.low
        if scale * self.low != self.img_size:  # not SAM's 4x: upsample the whole square
            return self.low, self.low
        rows = min(self.low, math.ceil(self.input_h / scale) + 1)
        cols = min(self.low, math.ceil(self.input_w / scale) + 1)
        return rows, cols

    @property
    def canvas_values(self) -> int:
        """Values of one mask in the first upsampling (its largest intermediate)."""
        rows, cols = self.support
        scale = self.img_size / self.low
        return int(rows * scale * cols * scale) + self.height * self.width

    def upscale(self, low_res: torch.Tensor) -> torch.Tensor:
        """(C, L, L) low-res logits -> (C, H, W) logits, bit-identical to
        ``Sam.postprocess_masks`` (upsample to the square input, crop the
        padding, resize to the frame), computed over the unpadded part only.
        """
        rows, cols = self.support
        x = low_res[:, None, :rows, :cols]
        if (rows, cols) == (self.low, self.low):
            size = (self.img_size, self.img_size)
        else:
            scale = self.img_size // self.low
            size = (rows * scale, cols * scale)
        x = F.interpolate(x, size, mode="bilinear", align_corners=False)
        x = x[..., : self.input_h, : self.input_w]
        x = F.interpolate(x, self.original_size, mode="bilinear", align_corners=False)
        return x[:, 0]

    @functools.cached_property
    def _grid(self) -> torch.Tensor:
        """(1, h, w, 2) grid_sample grid: heatmap pixel centres in the low-res logits."""
        h, w = self.heatmap_hw
        # the unpadded image covers [0, input/img_size) of the low-res grid's extent
        fy = self.input_h / self.img_size
        fx = self.input_w / self.img_size
        ys = (torch.arange(h, dtype=torch.float64) + 0.5) / h * fy * 2 - 1
        xs = (torch.arange(w, dtype=torch.float64) + 0.5) / w * fx * 2 - 1
        grid = torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1)
        return grid[None].float()

    def heatmaps(self, low_res: torch.Tensor) -> np.ndarray:
        """(C, L, L) low-res logits -> (C, h, w) uint8 sigmoid probabilities."""
        grid = self._grid.to(low_res.device).expand(len(low_res), -1, -1, -1)
        x = F.grid_sample(
            low_res[:, None], grid, mode="bilinear", padding_mode="border", align_corners=False
        )
        return quantise_heatmap(torch.sigmoid(x[:, 0]).cpu().numpy())


def _check_image(frame: Frame) -> np.ndarray:
    image = np.asarray(frame.rgb)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise DataError(
            f"{frame.key}: rgb is {image.dtype} of shape {image.shape}; "
            "SAM needs an (H, W, 3) uint8 RGB image"
        )
    return np.ascontiguousarray(image)


# ---------------------------------------------------------------------- loading
def load_sam(model: str, checkpoint: Path, device: str) -> Sam:
    """Build SAM ``model`` (vit_h, vit_l, vit_b) with the weights of ``checkpoint`` on ``device``.

    The file is read with ``torch.load(weights_only=True)``; its model size is
    found from its tensor shapes before anything is built, and the state dict
    is loaded with ``strict=True``. Every failure is a one-line
    :class:`SamCheckpointError` or :class:`~sgcli.errors.ConfigError`.
    """
    if model not in MODELS:
        raise ConfigError(_unknown_model(model))
    torch_device = resolve_device(device)
    checkpoint = Path(checkpoint)
    state = read_state_dict(checkpoint)
    found = checkpoint_model(state, checkpoint)
    if found != model:
        raise SamCheckpointError(
            f"{checkpoint}: a {found} checkpoint, but --sam-model is {model}; "
            f"pass --sam-model {found}"
        )
    sam = sam_model_registry[model](checkpoint=None)
    problem = _state_dict_mismatch(sam, state)
    if problem:
        raise SamCheckpointError(
            f"{checkpoint}: does not fit SAM {model} ({problem}); "
            f"pass the checkpoint Meta released, {CHECKPOINT_NAMES[model]}"
        )
    try:
        sam.load_state_dict(state, strict=True)
    except RuntimeError as err:  # anything the check above did not foresee
        raise SamCheckpointError(
            f"{checkpoint}: does not fit SAM {model} ({_first_line(err)}); "
            f"pass the checkpoint Meta released, {CHECKPOINT_NAMES[model]}"
        ) from err
    del state
    return sam.to(torch_device).eval()




def read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of a ``.pth`` state dict (on the CPU), or a one-line SamCheckpointError."""
    path = Path(path)
    if path.is_dir():
        raise SamCheckpointError(
            f"{path}: a directory, not a SAM checkpoint; pass --sam-checkpoint PATH to "
            f"{CHECKPOINT_NAMES['vit_h']} (or vit_l/vit_b)"
        )
    if not path.is_file():
        raise SamCheckpointError(
            f"{path}: SAM checkpoint not found; pass --sam-checkpoint PATH to "
            f"{CHECKPOINT_NAMES['vit_h']} (or vit_l/vit_b)"
        )
    hint = f"pass the .pth file Meta released, e.g. {CHECKPOINT_NAMES['vit_h']}"
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch.load raises many types (unpickling, zip, EOF, ...)
        raise SamCheckpointError(
            f"{path}: not a SAM state dict (torch.load failed: {_first_line(err)}); {hint}"
        ) from err
    if not isinstance(state, dict) or not state:
        raise SamCheckpointError(
            f"{path}: not a SAM state dict (it holds {_describe(state)}); {hint}"
        )
    bad = [k for k, v in state.items() if not isinstance(k, str) or not torch.is_tensor(v)]
    if bad:
        key = bad[0]
        raise SamCheckpointError(
            f"{path}: not a SAM state dict ({len(bad)} of its {len(state)} entries are not "
            f"named tensors, e.g. {str(key)[:60]!r}: {_describe(state[key])}); {hint}"
        )
    return state


def checkpoint_model(state: dict[str, torch.Tensor], path: Path) -> str:
    """The model size (vit_h, vit_l, vit_b) of a state dict, from its encoder's width."""
    weight = state.get(WIDTH_KEY)
    hint = f"pass the .pth file Meta released, e.g. {CHECKPOINT_NAMES['vit_h']}"
    if weight is None:
        example = next(iter(state))
        raise SamCheckpointError(
            f"{path}: not a SAM state dict (no {WIDTH_KEY} among its {len(state)} tensors, "
            f"e.g. {example[:60]!r}); {hint}"
        )
    width = int(weight.shape[0]) if weight.ndim == 4 else -1
    for model, model_width in MODELS.items():
        if width == model_width:
            return model
    known = ", ".join(f"{m} ({w})" for m, w in MODELS.items())
    raise SamCheckpointError(
        f"{path}: {WIDTH_KEY} has shape {tuple(weight.shape)}, the encoder width of none of "
        f"{known}; {hint}"
    )


def _state_dict_mismatch(module: torch.nn.Module, state: dict[str, torch.Tensor]) -> str:
    """What keeps ``state`` from loading into ``module`` strictly, in words ('' = nothing)."""
    expected = module.state_dict()
    missing = [k for k in expected if k not in state]
    unexpected = [k for k in state if k not in expected]
    wrong = [
        k for k in expected if k in state and tuple(state[k].shape) != tuple(expected[k].shape)
    ]
    parts = []
    if missing:
        parts.append(f"{len(missing)} tensors missing, e.g. {missing[0]}")
    if unexpected:
        parts.append(f"{len(unexpected)} unexpected, e.g. {unexpected[0]}")
    if wrong:
        k = wrong[0]
        parts.append(
            f"{len(wrong)} of another shape, e.g. {k} {tuple(state[k].shape)} "
            f"instead of {tuple(expected[k].shape)}"
        )
    return "; ".join(parts)


def model_type(model: torch.nn.Module) -> str:
    """vit_h / vit_l / vit_b from a built model's encoder width, else ``custom-<width>``."""
    try:
        width = int(model.image_encoder.patch_embed.proj.weight.shape[0])
    except AttributeError:
        return "custom"
    for name, model_width in MODELS.items():
        if width == model_width:
            return name
    return f"custom-{width}"


def _unknown_model(model: str) -> str:
    return f"unknown --sam-model {model!r}; choose {', '.join(MODELS)}"


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    line = text[0] if text else type(err).__name__
    return line if len(line) <= 160 else line[:157] + "..."


def _describe(value: object) -> str:
    if torch.is_tensor(value):
        return f"a tensor of shape {tuple(value.shape)}"
    if isinstance(value, (list, tuple, dict)):
        return f"a {type(value).__name__} of {len(value)} items"
    return f"a {type(value).__name__}"


def segment_box(model: Sam, rgb: np.ndarray, box_xywh: tuple[float, float, float, float]) -> np.ndarray:
    """SAM's mask for a box prompt (single-mask output), as (H, W) bool.

    Args:
        model: a loaded SAM (``load_sam``).
        rgb: (H, W, 3) uint8 RGB.
        box_xywh: the box as x, y, width, height in pixels.
    """
    from segment_anything import SamPredictor

    x, y, w, h = box_xywh
    predictor = SamPredictor(model)
    predictor.set_image(rgb, image_format="RGB")
    masks, _, _ = predictor.predict(box=np.array([x, y, x + w, y + h], np.float32), multimask_output=False)
    return masks[0].astype(bool)
