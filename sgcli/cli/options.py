"""The options every command shares, declared once: one name and one help text per idea.

Environment variables are resolved here: ``--cache`` falls back to ``SGCLI_CACHE`` and
``--supports-dir`` to ``SGCLI_SUPPORTS`` through Typer's ``envvar`` (so ``--help`` shows
them); ``--root`` falls back to the dataset's own variable (``GRASPNET_ROOT`` or
``OCID_ROOT``, by the DATASET argument) in :func:`sgcli.datasets.registry.resolve_root`,
since one option cannot name two variables by dataset. ``--quiet`` and ``--debug`` are
accepted before the command and after it.

Every option with a fixed set of values is a ``Literal`` of the names its owner defines
(the registries for datasets, segmentators and embedders; the module of each idea for the
rest), so ``--help`` lists them as ``<a|b|c>``, shell completion offers them, Typer refuses
another value with exit code 2, and a backend added to a registry appears without a change
here. The values stay plain strings.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer

from sgcli.cli._console import state
from sgcli.datasets.graspnet import CAMERAS
from sgcli.datasets.ocid import GRASP_ASSIGNMENTS
from sgcli.datasets.registry import DATASETS
from sgcli.fewshot.ranking import HUBNESS
from sgcli.fewshot.registry import EMBEDDERS
from sgcli.segment.registry import SAM_ENCODER_AUTOCAST, SAM_MODELS, SEGMENTATORS
from sgcli.structures.episodes import SUPPORT_MODES


def choice(names):
    """A ``Literal`` of ``names`` (a registry or a tuple): Typer shows, completes and checks them."""
    return Literal[tuple(names)]


Dataset = choice(DATASETS)
Segmentator = choice(SEGMENTATORS)
Embedder = choice(EMBEDDERS)
Camera = choice(CAMERAS)
SupportMode = choice(SUPPORT_MODES)
GraspAssignment = choice(GRASP_ASSIGNMENTS)
SamModel = choice(SAM_MODELS)
SamEncoderAutocast = choice(SAM_ENCODER_AUTOCAST)

DatasetArg = Annotated[Dataset, typer.Argument(help="The dataset's reader.", show_default=False)]
RootOpt = Annotated[
    Path | None,
    typer.Option(
        help="Dataset root (else GRASPNET_ROOT or OCID_ROOT, by DATASET).", show_default=False
    ),
]
CameraOpt = Annotated[Camera, typer.Option(help="GraspNet camera.")]
SplitFileOpt = Annotated[
    Path | None, typer.Option(help="JSON split file (default: <root>/splits.json if present).", show_default=False)
]
GraspAssignmentOpt = Annotated[
    GraspAssignment | None,
    typer.Option(
        help="OCID: a grasp's instance: bbox (each whose box holds its centre, GSMR-CNN's; the "
        "default) or mask (the one whose mask holds its centre pixel).",
        show_default=False,
    ),
]
CacheOpt = Annotated[Path, typer.Option(envvar="SGCLI_CACHE", help="Cache folder.")]
DEFAULT_CACHE = Path("cache")
SupportsDirOpt = Annotated[
    Path, typer.Option("--supports-dir", envvar="SGCLI_SUPPORTS", help="Where named support sets live.")
]
DEFAULT_SUPPORTS = Path("supports")
DeviceOpt = Annotated[str, typer.Option(help="cpu or cuda.")]
SplitOpt = Annotated[str, typer.Option(help="Split (graspnet: train, seen, similar, novel, 10i; ocid: object, image, ...).", show_default=False)]
FoldOpt = Annotated[int | None, typer.Option(help="Fold of a folded split (10i: 0..3).", show_default=False)]
ShotsOpt = Annotated[int, typer.Option(help="Supports per episode (k).")]
SeedOpt = Annotated[int, typer.Option(help="Seed of the episodes (and of what depends on them).")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print JSON for machines.")]
SegmentatorOpt = Annotated[Segmentator, typer.Option(help="Segmentator: whose candidates.")]
EmbedderOpt = Annotated[
    Embedder,
    typer.Option("--embedder", "--scorer", help="Embedder of the few-shot classifier (--scorer: its old name)."),
]
SupportModeOpt = Annotated[
    SupportMode | None,
    typer.Option(help="Support mode (default: the split's).", show_default=False),
]
HubnessOpt = Annotated[
    choice(HUBNESS),
    typer.Option(help="Hubness reduction of the ranking: none (the paper's cosine), centre or csls (docs/score.md)."),
]
SamModelOpt = Annotated[SamModel, typer.Option(help="SAM's model size (its checkpoint's).")]
FinetuneStepsOpt = Annotated[
    int, typer.Option(help="The episodes `score --finetune-steps N` wrote (0: the cached-embedding ones).")
]


def _set_quiet(value: bool) -> None:
    if value:
        state.quiet = True


def _set_debug(value: bool) -> None:
    if value:
        state.debug = True


QuietOpt = Annotated[
    bool, typer.Option("--quiet", "-q", help="No progress bars.", callback=_set_quiet, is_eager=True)
]
DebugOpt = Annotated[
    bool, typer.Option("--debug", help="Show tracebacks of failures.", callback=_set_debug, is_eager=True)
]


def refuse_foreign_options(ctx: typer.Context, backend: str, owners: dict[str, str]) -> None:
    """Refuse options typed on the command line that belong to another backend than ``backend``.

    Args:
        owners: parameter name -> the backend it belongs to (``points_per_side`` -> ``sam``).

    Raises:
        ConfigError: naming the options and the backend they need.
    """
    from sgcli.errors import ConfigError

    def typed_here(name: str) -> bool:  # by the enum's name: Typer may bring its own click
        source = ctx.get_parameter_source(name)
        return source is not None and source.name == "COMMANDLINE"

    typed = [name for name, owner in owners.items() if owner != backend and typed_here(name)]
    if typed:
        flags = ", ".join("--" + name.replace("_", "-") for name in typed)
        needs = " / ".join(sorted({owners[n] for n in typed}))
        raise ConfigError(f"{flags}: an option of {needs}, not of {backend}; drop it or choose {needs}")
