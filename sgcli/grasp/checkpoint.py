"""``heads.pt``: the three heads' weights with the preset and bins they were trained with.

Schema ``sgcli.heads/1``: a ``torch.save`` dict of plain types and tensors (so it loads
with ``weights_only=True``): ``schema``, ``version``, ``preset``, ``bins``, ``dataset``,
``heatmap``, ``state`` (head -> state dict), ``optimizer``, ``epochs``, ``losses``, and
``trained_on`` (:func:`trained_on`: the dataset root and a fingerprint of the first training
frames; absent from checkpoints written before it, which are never warned about).
Inference (``sgcli.grasp.predict``) needs only this module, not training.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from sgcli import __version__
from sgcli.errors import SgcliError
from sgcli.grasp.bins import Bins
from sgcli.grasp.heads import HeadsPreset, build_head
from sgcli.grasp.targets import DEPTH_FILLS
from sgcli.store.atomic import write_failure
from sgcli.store.sources import FrameSources, sources_digest

SCHEMA = "sgcli.heads/1"
#: training frames whose contents the checkpoint fingerprints (the first ones, sorted by key):
#: enough to tell a copy of the training data from other data, cheap to hash again
FINGERPRINTED_FRAMES = 32


def trained_on(sources: FrameSources, keys) -> dict:
    """What the heads were trained on, as the checkpoint records it: the dataset root and the
    content fingerprint (``sgcli.store.sources``) of the first training frames."""
    frames = sorted(set(keys))[:FINGERPRINTED_FRAMES]
    return {"root": str(sources.root), "frames": frames, "sources": sources_digest(frames, sources.content)}


#: what two training runs must share for the second to resume the first's checkpoint
#: (``trained_on``'s entries; the root may differ: a moved copy holds the same data)
RESUME_IDENTITY = ("dataset", "sources", "data", "episodes")


def resume_difference(recorded: dict, now: dict) -> str | None:
    """What differs between the data a checkpoint was trained on and a new run's, or None.

    Compares :data:`RESUME_IDENTITY` where both record it (checkpoints written before an entry
    existed are compared on the entries they have).
    """
    differ = []
    for name in RESUME_IDENTITY:
        if name not in recorded or name not in now or recorded[name] == now[name]:
            continue
        before, after = recorded[name], now[name]
        if isinstance(before, dict) and isinstance(after, dict):
            inner = [f"{k} {before.get(k)!r} -> {after.get(k)!r}" for k in sorted(set(before) | set(after))
                     if before.get(k) != after.get(k) and k != "sources"]  # fmt: skip
            if before.get("sources") != after.get("sources"):
                inner.append("their candidates changed")
            differ.append(f"episodes: {', '.join(inner)}" if name == "episodes" else f"{name}: {', '.join(inner)}")
        elif name in ("sources", "data"):
            differ.append("the training frames' files differ")
        else:
            differ.append(f"{name} {before!r} -> {after!r}")
    return "; ".join(dict.fromkeys(differ)) or None


def _check_preset(preset: HeadsPreset) -> None:
    """Raise ValueError unless the preset's fields have the types and ranges a head needs."""
    for head in ("quality", "angle", "width"):
        widths = preset.widths(head)
        if not widths or not all(isinstance(w, int) and w > 0 for w in widths):
            raise ValueError(f"preset {head} widths {widths!r} are not positive integers")
    if not isinstance(preset.long_side, int) or preset.long_side < 8:
        raise ValueError(f"preset long_side {preset.long_side!r} is not an integer >= 8")
    if not isinstance(preset.batch_size, int) or preset.batch_size < 1:
        raise ValueError(f"preset batch_size {preset.batch_size!r} is not an integer >= 1")
    if not isinstance(preset.lr, int | float) or not preset.lr > 0:
        raise ValueError(f"preset lr {preset.lr!r} is not a positive number")


@dataclass
class HeadsCheckpoint:
    """What ``heads.pt`` holds."""

    preset: HeadsPreset
    bins: Bins
    dataset: str
    heatmap: str
    state: dict[str, dict] = field(default_factory=dict)  # head -> state dict
    optimizer: dict[str, dict] = field(default_factory=dict)
    epochs: dict[str, int] = field(default_factory=dict)
    losses: dict[str, list[float]] = field(default_factory=dict)  # mean loss per epoch
    #: per head, the held-out figures of every epoch (``sgcli.grasp.validation``)
    validation: dict[str, list[dict]] = field(default_factory=dict)
    best_epoch: dict[str, int] = field(default_factory=dict)  # 1-based; ``state`` holds it
    last_state: dict[str, dict] = field(default_factory=dict)  # the last epoch's weights (resume)
    #: head -> why its output does not vary over the frame (a collapsed head), if it does not
    collapsed: dict[str, str] = field(default_factory=dict)
    loss_region: str = "all"  # where the angle and width losses count (``sgcli.grasp.train``)
    #: how grasps became target maps (``sgcli.grasp.targets.TargetRules.to_json``), and the
    #: augmentation; checkpoints written before these options read as the rules of then
    targets: dict = field(default_factory=lambda: {"patch": "sgcli", "maps": "target", "selection": "top"})
    augmentation: str = "flip"
    #: how missing depth entered the heads (``sgcli.grasp.targets.DEPTH_FILLS``); checkpoints
    #: written before the option filled it with the median
    depth_fill: str = "median"
    #: :func:`trained_on` of the training data ({} in checkpoints written before it); set when
    #: the checkpoint is created and never rewritten: a resume must be on the same data
    trained_on: dict = field(default_factory=dict)
    #: one entry per ``train-heads`` run that trained it (appended, never rewritten): the
    #: dataset, root and episodes file of the run and the epochs it trained each head to
    history: list[dict] = field(default_factory=list)

    def n_classes(self, head: str) -> int:
        return {"quality": 2, "angle": self.bins.n_angle, "width": self.bins.n_width_classes}[head]

    def model(self, head: str) -> nn.Module:
        net = build_head(head, self.preset, self.n_classes(head))
        if head in self.state:
            net.load_state_dict(self.state[head])
        return net

    def save(self, path: Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        try:
            torch.save(
                {
                    "schema": SCHEMA,
                    "version": __version__,
                    "preset": self.preset.to_json(),
                    "bins": self.bins.to_json(),
                    "dataset": self.dataset,
                    "heatmap": self.heatmap,
                    "state": self.state,
                    "optimizer": self.optimizer,
                    "epochs": self.epochs,
                    "losses": self.losses,
                    "validation": self.validation,
                    "best_epoch": self.best_epoch,
                    "last_state": self.last_state,
                    "collapsed": self.collapsed,
                    "loss_region": self.loss_region,
                    "targets": self.targets,
                    "augmentation": self.augmentation,
                    "depth_fill": self.depth_fill,
                    "trained_on": self.trained_on,
                    "history": self.history,
                },
                tmp,
            )
            os.replace(tmp, path)
        except (OSError, RuntimeError) as exc:  # a full disk: torch says "file write failed"
            tmp.unlink(missing_ok=True)
            raise write_failure(path, exc, "--out") from None

    @classmethod
    def load(cls, path: Path) -> HeadsCheckpoint:
        path = Path(path)
        if not path.is_file():
            raise SgcliError(f"{path}: heads checkpoint not found; train one with `sgcli train-heads` or pass --heads")
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises many types for foreign files
            why = " ".join(str(exc).split())
            why = why if len(why) <= 160 else why[:157].rsplit(" ", 1)[0] + " ..."
            raise SgcliError(
                f"{path}: not a readable heads checkpoint ({why}); train one with `sgcli train-heads` "
                "or pass another --heads"
            ) from None
        if not isinstance(data, dict) or data.get("schema") != SCHEMA:
            raise SgcliError(f"{path}: not an sgcli heads checkpoint (no {SCHEMA} schema); train one with `sgcli train-heads`")
        fix = "train it again with `sgcli train-heads` (delete this file first) or pass another --heads"
        missing = [k for k in ("preset", "bins", "dataset", "heatmap", "state") if k not in data]
        if missing:
            raise SgcliError(f"{path}: heads checkpoint without {', '.join(missing)}; {fix}")
        try:
            # Checkpoints written before an option existed hold the rule they were trained with.
            preset = HeadsPreset(
                **{"upsample": "transposed", **{k: tuple(v) if isinstance(v, list) else v for k, v in data["preset"].items()}}
            )
            _check_preset(preset)
            bins = Bins(**{"width_classes": "sgcli", **data["bins"]})
            checkpoint = cls(
                preset,
                bins,
                data["dataset"],
                data["heatmap"],
                data["state"],
                data.get("optimizer", {}),
                data.get("epochs", {}),
                data.get("losses", {}),
                data.get("validation", {}),
                data.get("best_epoch", {}),
                data.get("last_state", {}),
                data.get("collapsed", {}),
                data.get("loss_region", "all"),
                data.get("targets", {"patch": "sgcli", "maps": "target", "selection": "top"}),
                data.get("augmentation", "flip"),
                data.get("depth_fill", "median"),
                dict(data.get("trained_on", {})),
                [dict(h) for h in data.get("history", [])],
            )
            if checkpoint.depth_fill not in DEPTH_FILLS:
                raise ValueError(f"depth_fill {checkpoint.depth_fill!r} is none of {', '.join(DEPTH_FILLS)}")
            for head in checkpoint.state:
                checkpoint.model(head)  # the weights fit the preset's architecture
        except (TypeError, ValueError, KeyError, AttributeError, RuntimeError) as exc:
            why = " ".join(str(exc).split())
            why = why if len(why) <= 160 else why[:157].rsplit(" ", 1)[0] + " ..."
            raise SgcliError(f"{path}: heads checkpoint with unusable contents ({why}); {fix}") from None
        return checkpoint

    def other_data(self, path: Path, dataset_name: str, sources: FrameSources) -> str | None:
        """One line when the heads were trained on other data than ``sources``' dataset, else None.

        Same root: the same data. Another root holding the training frames with the same
        contents (a copy or a move): the same data. Otherwise (heads of a synthetic set used on
        real frames, of another copy of the dataset) the line says so; using them is legitimate
        (docs/grasp.md), so this is a warning, not an error. Checkpoints without ``trained_on``
        (written before it) say nothing.
        """
        recorded = self.trained_on
        if not recorded or str(recorded.get("root")) == str(sources.root):
            return None
        frames = [str(k) for k in recorded.get("frames", [])]

        def content(key: str) -> bytes | None:
            try:
                return sources.content(key)
            except (SgcliError, OSError, KeyError, ValueError):  # a frame this dataset does not have
                return None

        if frames and sources_digest(frames, content) == recorded.get("sources"):
            return None
        return (
            f"{path}: heads trained on {self.dataset} at {recorded.get('root')}, used on {dataset_name} at "
            f"{sources.root} (other frames): fine for heads meant to transfer; for heads of this data "
            f"run `sgcli train-heads {dataset_name} --root {sources.root}`"
        )

    def warning(self) -> str | None:
        """One line when a head collapsed (its output does not depend on the input), else None."""
        if not self.collapsed:
            return None
        heads = "; ".join(f"{h}: {why}" for h, why in sorted(self.collapsed.items()))
        return f"heads checkpoint with collapsed head(s) ({heads}): its grasps ignore the scene; retrain it"
