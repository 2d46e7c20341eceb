"""The embedder registry: name -> builder (one line per backend).

Builders take the CLI's keyword options (each reads its own) and import their
backend lazily, so that ``sgcli --help`` does not import torch.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sgcli.errors import ConfigError
from sgcli.fewshot.base import Embedder


def _vit_config(checkpoint: Path | None, scorer: str, **options):
    from sgcli.fewshot.vit import VitConfig

    if checkpoint is None:
        raise ConfigError(f"--scorer {scorer} needs --checkpoint PATH (see docs/score.md for where to get it)")
    fields = VitConfig.__dataclass_fields__
    return VitConfig(checkpoint=Path(checkpoint), **{k: v for k, v in options.items() if k in fields and v is not None})


def build_pmf(*, checkpoint: Path | None = None, **options) -> Embedder:
    from sgcli.fewshot.vit import PmfEmbedder

    return PmfEmbedder(_vit_config(checkpoint, "pmf", **options))


def build_dino(*, checkpoint: Path | None = None, **options) -> Embedder:
    from sgcli.fewshot.vit import DinoEmbedder

    return DinoEmbedder(_vit_config(checkpoint, "dino", **options))


def build_handcrafted(**options) -> Embedder:
    from sgcli.fewshot.handcrafted import HandcraftedConfig, HandcraftedEmbedder

    return HandcraftedEmbedder(HandcraftedConfig())


EMBEDDERS: dict[str, Callable[..., Embedder]] = {
    "pmf": build_pmf,
    "dino": build_dino,
    "handcrafted": build_handcrafted,
}


def build_embedder(name: str, **options) -> Embedder:
    if name not in EMBEDDERS:
        raise ConfigError(f"unknown scorer {name!r}; choose one of {', '.join(EMBEDDERS)}")
    return EMBEDDERS[name](**options)
