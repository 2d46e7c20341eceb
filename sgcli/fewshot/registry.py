"""The embedder registry: name -> builder (one line per backend).

A builder takes keyword options only (every option it reads is in its
signature; ``sgcli._registry`` states the rules) and imports its backend
lazily, so that ``sgcli --help`` does not import torch. Every builder takes
``device``; the CPU-only ones ignore it. :func:`build_embedder` is the
registry's front door: the CLI passes all of its embedder options, each backend
gets its own, and a name no backend takes is a :class:`~sgcli.errors.ConfigError`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from sgcli._registry import checked_builders, select_options
from sgcli.errors import ConfigError, check_number
from sgcli.fewshot.base import Embedder


def _vit_config(checkpoint: Path | None, scorer: str, **settings):
    """A ``VitConfig``; settings left None keep its defaults."""
    from sgcli.fewshot.vit import VitConfig

    if checkpoint is None:
        raise ConfigError(
            f"--embedder {scorer} needs --checkpoint PATH (see docs/score.md for where to get it)"
        )
    return VitConfig(
        checkpoint=Path(checkpoint), **{k: v for k, v in settings.items() if v is not None}
    )


def build_pmf(
    *,
    checkpoint: Path | None = None,
    arch: str | None = None,
    input_size: int | None = None,
    device: str | None = None,
    batch_size: int | None = None,
) -> Embedder:
    """PMF's fine-tuned ViT from its ``best.pth``; an option left None keeps ``VitConfig``'s default."""
    from sgcli.fewshot.vit import PmfEmbedder

    return PmfEmbedder(
        _vit_config(
            checkpoint,
            "pmf",
            arch=arch,
            input_size=input_size,
            device=device,
            batch_size=batch_size,
        )
    )


def build_dino(
    *,
    checkpoint: Path | None = None,
    arch: str | None = None,
    input_size: int | None = None,
    device: str | None = None,
    batch_size: int | None = None,
) -> Embedder:
    """A DINO ViT backbone; an option left None keeps ``VitConfig``'s default."""
    from sgcli.fewshot.vit import DinoEmbedder

    return DinoEmbedder(
        _vit_config(
            checkpoint,
            "dino",
            arch=arch,
            input_size=input_size,
            device=device,
            batch_size=batch_size,
        )
    )


def build_handcrafted(*, device: str | None = None) -> Embedder:
    """The embedded colour/shape/texture features (no weights); it runs on the CPU whatever ``device`` says."""
    from sgcli.fewshot.handcrafted import HandcraftedConfig, HandcraftedEmbedder

    return HandcraftedEmbedder(HandcraftedConfig())


EMBEDDERS: dict[str, Callable[..., Embedder]] = checked_builders(
    "embedder",
    {
        "pmf": build_pmf,
        "dino": build_dino,
        "handcrafted": build_handcrafted,
    },
)


def build_embedder(name: str, **options) -> Embedder:
    """The embedder registered as ``name``, built with the options it takes.

    Options another backend takes are dropped (the CLI passes all of its
    embedder options); a name that no backend takes is a ConfigError.
    """
    if name not in EMBEDDERS:
        raise ConfigError(f"unknown embedder {name!r}; choose one of {', '.join(EMBEDDERS)}")
    # The CLI passes --batch-size to every embedder; one that does not batch (handcrafted)
    # drops it, but a value out of range is refused whichever backend runs, as VitConfig does.
    check_number("--batch-size", options.get("batch_size"), minimum=1, integer=True)
    return EMBEDDERS[name](**select_options("embedder", name, EMBEDDERS, options))
