"""The segmentator registry: name -> builder (one line per backend).

A builder takes the dataset and keyword options (every option it reads is in
its signature; ``sgcli._registry`` states the rules), and imports its backend
lazily so that ``sgcli --help`` does not import torch. Every builder takes
``device``, so that one call fits every backend; the CPU-only ones ignore it.
:func:`build_segmentator` is the registry's front door: the CLI passes all of
its segmentator options, each backend gets its own, and a name no backend
takes is a :class:`~sgcli.errors.ConfigError`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sgcli._registry import checked_builders, select_options
from sgcli.errors import ConfigError
from sgcli.segment.base import Segmentator
from sgcli.structures.frame import FrameFiles


def build_sam(
    dataset: FrameFiles | None,
    *,
    sam_checkpoint: Path | None = None,
    model: str | None = None,
    points_per_side: int | None = None,
    points_per_batch: int | None = None,
    pred_iou_thresh: float | None = None,
    stability_score_thresh: float | None = None,
    stability_score_offset: float | None = None,
    box_nms_thresh: float | None = None,
    mask_threshold: float | None = None,
    encoder_autocast: str | None = None,
    device: str | None = None,
) -> Segmentator:
    """SAM's automatic mask generation; an option left None keeps ``SamConfig``'s default."""
    from sgcli.segment.sam import SamConfig, SamSegmentator

    settings = {
        "model": model,
        "points_per_side": points_per_side,
        "points_per_batch": points_per_batch,
        "pred_iou_thresh": pred_iou_thresh,
        "stability_score_thresh": stability_score_thresh,
        "stability_score_offset": stability_score_offset,
        "box_nms_thresh": box_nms_thresh,
        "mask_threshold": mask_threshold,
        "encoder_autocast": encoder_autocast,
        "device": device,
    }
    given = {k: v for k, v in settings.items() if v is not None}
    return SamSegmentator(SamConfig(checkpoint=sam_checkpoint, **given))


def build_sam2(
    dataset: FrameFiles | None,
    *,
    sam_checkpoint: Path | None = None,
    sam2_model: str | None = None,
    points_per_side: int | None = None,
    points_per_batch: int | None = None,
    pred_iou_thresh: float | None = None,
    stability_score_thresh: float | None = None,
    stability_score_offset: float | None = None,
    mask_threshold: float | None = None,
    box_nms_thresh: float | None = None,
    crop_n_layers: int | None = None,
    crop_nms_thresh: float | None = None,
    crop_overlap_ratio: float | None = None,
    crop_n_points_downscale_factor: int | None = None,
    min_mask_region_area: int | None = None,
    use_m2m: bool | None = None,
    multimask_output: bool | None = None,
    device: str | None = None,
) -> Segmentator:
    """SAM 2's automatic mask generation (the ``sam2`` extra); an option left None keeps
    ``Sam2Config``'s default (``SAM2AutomaticMaskGenerator``'s); ``sam2_model`` None reads the
    model from the checkpoint."""
    from sgcli.segment.sam2 import Sam2Config, Sam2Segmentator

    settings = {
        "model": sam2_model,
        "points_per_side": points_per_side,
        "points_per_batch": points_per_batch,
        "pred_iou_thresh": pred_iou_thresh,
        "stability_score_thresh": stability_score_thresh,
        "stability_score_offset": stability_score_offset,
        "mask_threshold": mask_threshold,
        "box_nms_thresh": box_nms_thresh,
        "crop_n_layers": crop_n_layers,
        "crop_nms_thresh": crop_nms_thresh,
        "crop_overlap_ratio": crop_overlap_ratio,
        "crop_n_points_downscale_factor": crop_n_points_downscale_factor,
        "min_mask_region_area": min_mask_region_area,
        "use_m2m": use_m2m,
        "multimask_output": multimask_output,
        "device": device,
    }
    given = {k: v for k, v in settings.items() if v is not None}
    return Sam2Segmentator(Sam2Config(checkpoint=sam_checkpoint, **given))


def build_mobile_sam(
    dataset: FrameFiles | None,
    *,
    sam_checkpoint: Path | None = None,
    points_per_side: int | None = None,
    points_per_batch: int | None = None,
    pred_iou_thresh: float | None = None,
    stability_score_thresh: float | None = None,
    stability_score_offset: float | None = None,
    box_nms_thresh: float | None = None,
    mask_threshold: float | None = None,
    device: str | None = None,
) -> Segmentator:
    """MobileSAM's automatic mask generation (the ``mobile-sam`` extra); an option left None
    keeps ``MobileSamConfig``'s default."""
    from sgcli.segment.mobile_sam import MobileSamConfig, MobileSamSegmentator

    settings = {
        "points_per_side": points_per_side,
        "points_per_batch": points_per_batch,
        "pred_iou_thresh": pred_iou_thresh,
        "stability_score_thresh": stability_score_thresh,
        "stability_score_offset": stability_score_offset,
        "box_nms_thresh": box_nms_thresh,
        "mask_threshold": mask_threshold,
        "device": device,
    }
    given = {k: v for k, v in settings.items() if v is not None}
    return MobileSamSegmentator(MobileSamConfig(checkpoint=sam_checkpoint, **given))


def build_classic(dataset: FrameFiles | None, *, device: str | None = None) -> Segmentator:
    """The embedded RGB-D segmentator (no weights); it runs on the CPU whatever ``device`` says."""
    from sgcli.segment.classic import ClassicConfig, ClassicSegmentator

    return ClassicSegmentator(ClassicConfig())


def build_coco_json(
    dataset: FrameFiles | None,
    *,
    predictions: Path | None = None,
    images_json: Path | None = None,
    device: str | None = None,
) -> Segmentator:
    """Masks of a COCO results file, matched to ``dataset``'s frames; ``device`` is ignored."""
    from sgcli.segment.coco_json import CocoJsonSegmentator

    if predictions is None:
        raise ConfigError("--segmentator coco-json needs --predictions FILE (COCO results JSON)")
    return CocoJsonSegmentator(predictions, dataset, images_json)


#: SAM's model sizes (``sgcli.segment.sam.MODELS`` holds their widths; named here without
#: importing torch, for ``--sam-model``'s choices)
SAM_MODELS = ("vit_h", "vit_l", "vit_b")
#: SAM's encoder autocast settings (``sgcli.segment.sam.ENCODER_AUTOCAST`` maps them to
#: dtypes), for ``--sam-encoder-autocast``'s choices
SAM_ENCODER_AUTOCAST = ("off", "bf16", "fp16")

#: the SAM-family backends: they share ``--sam-checkpoint`` and the point-grid options
SAM_FAMILY = ("sam", "sam2", "mobile-sam")

SEGMENTATORS: dict[str, Callable[..., Segmentator]] = checked_builders(
    "segmentator",
    {
        "sam": build_sam,
        "classic": build_classic,
        "coco-json": build_coco_json,
        "sam2": build_sam2,
        "mobile-sam": build_mobile_sam,
    },
)


def build_segmentator(name: str, dataset: FrameFiles | None, **options) -> Segmentator:
    """The segmentator registered as ``name``, built with the options it takes.

    Options another backend takes are dropped (the CLI passes all of its
    segmentator options); a name that no backend takes is a ConfigError.
    """
    if name not in SEGMENTATORS:
        raise ConfigError(f"unknown segmentator {name!r}; choose one of {', '.join(SEGMENTATORS)}")
    return SEGMENTATORS[name](dataset, **select_options("segmentator", name, SEGMENTATORS, options))
