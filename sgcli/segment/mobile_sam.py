"""``mobile-sam``: MobileSAM, SAM with a 5M-parameter TinyViT image encoder, for a robot's CPU.

MobileSAM (Zhang et al. 2023, ``ChaoningZhang/MobileSAM``; on PyPI as
``mobilesam-mirror``, which packages that repository's ``mobile_sam``
unchanged) distils SAM's ViT-H image encoder into a TinyViT (embedding
widths 64/128/160/320, depths 2/2/6/2, 1024-pixel input, the same 64x64x256
image embedding) and keeps SAM's prompt encoder and mask decoder as they are.
Its ``mobile_sam`` package is segment-anything's code with the TinyViT added:
its ``SamAutomaticMaskGenerator``, ``SamPredictor``, ``PromptEncoder``,
``MaskDecoder`` and ``TwoWayTransformer`` differ from segment-anything's only in
comments (and the generator passes the NMS categories as ``zeros_like`` of the
boxes instead of ``zeros``, the same values). So the backend is the ``sam``
backend (:mod:`sgcli.segment.sam`) on MobileSAM's model: the output is exactly
what ``mobile_sam.SamAutomaticMaskGenerator(model, points_per_side,
points_per_batch, pred_iou_thresh, stability_score_thresh,
stability_score_offset, box_nms_thresh, crop_n_layers=0,
min_mask_region_area=0, output_mode="binary_mask")`` returns, with sgcli's
decoder (:mod:`sgcli.segment.sam_decoder`) and post-processing, and the same
heatmaps (the sigmoid of the 256x256 low-res logits).

The model is built as ``mobile_sam.build_sam_vit_t`` builds it, from
``mobile_sam``'s ``TinyViT`` and segment-anything's ``Sam``, ``PromptEncoder``,
``MaskDecoder`` and ``TwoWayTransformer`` (the same code as MobileSAM's
copies, and the classes sgcli's decoder takes): the state dict is the one
``build_sam_vit_t`` gives, key for key. Weights are never downloaded:
:func:`load_mobile_sam` reads ``mobile_sam.pt`` as MobileSAM releases it (a
plain state dict, ``weights/mobile_sam.pt`` in its repository) and says what
is wrong with any other file.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import torch
from segment_anything.modeling import MaskDecoder, PromptEncoder, Sam, TwoWayTransformer

from sgcli.device import resolve_device
from sgcli.errors import ConfigError
from sgcli.segment.sam import WIDTH_KEY as SAM_WIDTH_KEY
from sgcli.segment.sam import SamSegmentator, _describe, _first_line, _state_dict_mismatch

with warnings.catch_warnings():  # its TinyViT imports timm's old module paths and re-registers
    warnings.simplefilter("ignore")  # timm's tiny_vit names: warnings about nothing sgcli uses
    from mobile_sam.modeling.tiny_vit_sam import TinyViT

#: the model's name (``mobile_sam``'s registry name for it)
MODEL = "vit_t"
#: the checkpoint file MobileSAM released
CHECKPOINT_NAME = "mobile_sam.pt"
#: the tensor that says a state dict is MobileSAM's: TinyViT's first convolution, (32, 3, 3, 3)
STEM_KEY = "image_encoder.patch_embed.seq.0.c.weight"
_HINT = f"pass the file MobileSAM released, {CHECKPOINT_NAME}"


class MobileSamCheckpointError(ConfigError):
    """The file given as MobileSAM checkpoint is missing, unreadable or of another model."""


@dataclass(frozen=True)
class MobileSamConfig:
    """Settings of the MobileSAM backend (its ``SamAutomaticMaskGenerator``'s names and defaults)."""

    checkpoint: Path | None  # mobile_sam.pt as MobileSAM releases it; None with a given model
    points_per_side: int = 32  # the prompt grid is points_per_side x points_per_side points
    points_per_batch: int = 64  # prompts decoded at once (memory only, not the output)
    pred_iou_thresh: float = 0.88  # keep masks whose predicted IoU is above this (0 = all)
    stability_score_thresh: float = 0.95  # keep masks at least this stable (0 = all)
    stability_score_offset: float = 1.0  # logit offset of the stability score's two thresholds
    box_nms_thresh: float = 0.7  # box IoU above which NMS drops the lower-scored mask
    mask_threshold: float = 0.0  # logit threshold of a binary mask (the model's mask_threshold)
    device: str = "cpu"  # torch device: cpu, cuda, cuda:N
    #: what the ``sam`` backend's code reads: one model size, the encoder in float32
    model: ClassVar[str] = MODEL
    encoder_autocast: ClassVar[str] = "off"

    def __post_init__(self) -> None:
        if self.points_per_side < 1 or self.points_per_batch < 1:
            raise ConfigError(
                f"--points-per-side ({self.points_per_side}) and --points-per-batch "
                f"({self.points_per_batch}) must be at least 1"
            )
        if self.stability_score_offset < 0:
            raise ConfigError(
                f"--stability-score-offset is {self.stability_score_offset}; give a value >= 0"
            )


class MobileSamSegmentator(SamSegmentator):
    """MobileSAM's automatic mask generation (the ``sam`` backend on its model)."""

    name = "mobile-sam"

    def __init__(self, config: MobileSamConfig, model: Sam | None = None) -> None:
        """
        Arguments:
          config: the settings; ``checkpoint`` is read unless ``model`` is given.
          model: an already built MobileSAM (:func:`build_mobile_sam`, or
            ``mobile_sam.build_sam_vit_t``) to use as it is, on its own device.
        """
        if model is None:
            if config.checkpoint is None:
                raise MobileSamCheckpointError(
                    f"no MobileSAM checkpoint given; pass --sam-checkpoint PATH to {CHECKPOINT_NAME}"
                )
            model = load_mobile_sam(Path(config.checkpoint), config.device)
        super().__init__(config, model=model)

    def _weights_info(self) -> dict:
        info = super()._weights_info()
        return {**info, "model": MODEL}  # the sam backend names a TinyViT "custom"


def build_mobile_sam() -> Sam:
    """MobileSAM's model (randomly initialised) as ``mobile_sam.build_sam_vit_t`` builds it."""
    prompt_embed_dim, image_size, patch = 256, 1024, 16
    grid = image_size // patch
    return Sam(
        image_encoder=TinyViT(
            img_size=image_size,
            in_chans=3,
            num_classes=1000,
            embed_dims=[64, 128, 160, 320],
            depths=[2, 2, 6, 2],
            num_heads=[2, 4, 5, 10],
            window_sizes=[7, 7, 14, 7],
            mlp_ratio=4.0,
            drop_rate=0.0,
            drop_path_rate=0.0,
            use_checkpoint=False,
            mbconv_expand_ratio=4.0,
            local_conv_size=3,
            layer_lr_decay=0.8,
        ),
        prompt_encoder=PromptEncoder(
            embed_dim=prompt_embed_dim,
            image_embedding_size=(grid, grid),
            input_image_size=(image_size, image_size),
            mask_in_chans=16,
        ),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(
                depth=2, embedding_dim=prompt_embed_dim, mlp_dim=2048, num_heads=8
            ),
            transformer_dim=prompt_embed_dim,
            iou_head_depth=3,
            iou_head_hidden_dim=256,
        ),
        pixel_mean=[123.675, 116.28, 103.53],
        pixel_std=[58.395, 57.12, 57.375],
    ).eval()


def load_mobile_sam(checkpoint: Path, device: str) -> Sam:
    """MobileSAM with the weights of ``checkpoint`` (``mobile_sam.pt``) on ``device``.

    The file is read with ``torch.load(weights_only=True)``, recognised from
    its tensors before anything is built (a SAM or SAM 2 checkpoint is named as
    such), and loaded with ``strict=True``. Every failure is a one-line
    :class:`MobileSamCheckpointError` or :class:`~sgcli.errors.ConfigError`.
    """
    torch_device = resolve_device(device)
    checkpoint = Path(checkpoint)
    state = read_state_dict(checkpoint)
    model = build_mobile_sam()
    problem = _state_dict_mismatch(model, state)
    if problem:
        raise MobileSamCheckpointError(f"{checkpoint}: does not fit MobileSAM ({problem}); {_HINT}")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as err:  # anything the check above did not foresee
        raise MobileSamCheckpointError(
            f"{checkpoint}: does not fit MobileSAM ({_first_line(err)}); {_HINT}"
        ) from err
    del state
    return model.to(torch_device).eval()


def read_state_dict(path: Path) -> dict[str, torch.Tensor]:
    """The tensors of MobileSAM's state dict (on the CPU), or a one-line MobileSamCheckpointError."""
    path = Path(path)
    if path.is_dir():
        raise MobileSamCheckpointError(
            f"{path}: a directory, not a MobileSAM checkpoint; pass --sam-checkpoint PATH to {CHECKPOINT_NAME}"
        )
    if not path.is_file():
        raise MobileSamCheckpointError(
            f"{path}: MobileSAM checkpoint not found; pass --sam-checkpoint PATH to {CHECKPOINT_NAME}"
        )
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch.load raises many types (unpickling, zip, EOF, ...)
        raise MobileSamCheckpointError(
            f"{path}: not a MobileSAM state dict (torch.load failed: {_first_line(err)}); {_HINT}"
        ) from err
    if isinstance(state, dict) and isinstance(state.get("model"), dict):
        raise MobileSamCheckpointError(
            f"{path}: a SAM 2 checkpoint ({{'model': state dict}}), not MobileSAM's; use it with "
            f"--segmentator sam2, or {_HINT}"
        )
    if not isinstance(state, dict) or not state:
        raise MobileSamCheckpointError(f"{path}: not a MobileSAM state dict (it holds {_describe(state)}); {_HINT}")
    bad = [k for k, v in state.items() if not isinstance(k, str) or not torch.is_tensor(v)]
    if bad:
        key = bad[0]
        raise MobileSamCheckpointError(
            f"{path}: not a MobileSAM state dict ({len(bad)} of its {len(state)} entries are not "
            f"named tensors, e.g. {str(key)[:60]!r}: {_describe(state[key])}); {_HINT}"
        )
    if SAM_WIDTH_KEY in state:
        raise MobileSamCheckpointError(
            f"{path}: a SAM (ViT) state dict, not MobileSAM's; use it with --segmentator sam, or {_HINT}"
        )
    if STEM_KEY not in state:
        example = next(iter(state))
        raise MobileSamCheckpointError(
            f"{path}: not a MobileSAM state dict (no {STEM_KEY} among its {len(state)} tensors, "
            f"e.g. {example[:60]!r}); {_HINT}"
        )
    return state
