"""The segmentator registry: name -> builder (one line per backend).

Builders take keyword options (the CLI passes all of its segmentator options;
each builder reads its own) and the dataset, and import their backend lazily
so that ``sgcli --help`` does not import torch.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sgcli.datasets.base import Dataset
from sgcli.errors import ConfigError
from sgcli.segment.base import Segmentator


def build_sam(dataset: Dataset, *, sam_checkpoint: Path | None = None, **options) -> Segmentator:
    from sgcli.segment.sam import SamConfig, SamSegmentator

    fields = SamConfig.__dataclass_fields__
    return SamSegmentator(
        SamConfig(checkpoint=sam_checkpoint, **{k: v for k, v in options.items() if k in fields and v is not None})
    )


def build_classic(dataset: Dataset, **options) -> Segmentator:
    from sgcli.segment.classic import ClassicConfig, ClassicSegmentator

    return ClassicSegmentator(ClassicConfig())


def build_coco_json(
    dataset: Dataset, *, predictions: Path | None = None, images_json: Path | None = None, **options
) -> Segmentator:
    from sgcli.segment.coco_json import CocoJsonSegmentator

    if predictions is None:
        raise ConfigError("--segmentator coco-json needs --predictions FILE (COCO results JSON)")
    return CocoJsonSegmentator(predictions, dataset, images_json)


SEGMENTATORS: dict[str, Callable[..., Segmentator]] = {
    "sam": build_sam,
    "classic": build_classic,
    "coco-json": build_coco_json,
}


def build_segmentator(name: str, dataset: Dataset, **options) -> Segmentator:
    if name not in SEGMENTATORS:
        raise ConfigError(f"unknown segmentator {name!r}; choose one of {', '.join(SEGMENTATORS)}")
    return SEGMENTATORS[name](dataset, **options)
