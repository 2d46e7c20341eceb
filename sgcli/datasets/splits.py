"""Split files: JSON that names the scenes, classes and frames of each split.

Format (every key optional but ``splits``)::

    {
      "dataset": "graspnet",
      "splits": {
        "train":   {"scenes": [0, 1, ...], "classes": [0, 2, ...]},
        "novel":   {"scenes": [160, ...]},
        "10i":     {"scenes": [0, ..., 129], "folds": [[0, 2, ...], [...], [...], [...]]},
        "object":  {"frames": ["ARID20/table/top/seq08/result_....png"], "classes": [8, 2]}
      }
    }

``scenes`` are integers for GraspNet (scene ids) and sequence paths for OCID;
``classes`` restricts the classes episodes are drawn for; ``folds`` makes a
split take ``--fold i``, whose classes are ``folds[i]``. A split file replaces
the reader's built-in definition of every split it names and adds new ones.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from sgcli.datasets.base import SplitSpec
from sgcli.errors import ConfigError


@dataclass(frozen=True)
class SplitDef:
    """One split as written in a split file or built into a reader."""

    scenes: tuple | None = None
    classes: tuple[int, ...] | None = None
    frames: tuple[str, ...] | None = None
    folds: tuple[tuple[int, ...], ...] | None = None

    def spec(self, name: str, fold: int | None) -> SplitSpec:
        """The split's frames and classes, for a fold where it has folds."""
        if self.folds is None:
            if fold is not None:
                raise ConfigError(f"split {name!r} has no folds; drop --fold")
            return SplitSpec(self.scenes, self.classes, self.frames)
        if fold is None or not 0 <= fold < len(self.folds):
            raise ConfigError(f"split {name!r} needs --fold 0..{len(self.folds) - 1}")
        return SplitSpec(self.scenes, self.folds[fold], self.frames)


def _int_list(value, path: Path, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not all(
        isinstance(v, int) and not isinstance(v, bool) for v in value
    ):
        raise ConfigError(f"{path}: {where} must be a list of integers; fix the split file")
    return tuple(value)


def load_split_file(path: Path, scene_type: type = int) -> dict[str, SplitDef]:
    """Read a split file.

    Args:
        path: the JSON file.
        scene_type: ``int`` (GraspNet scene ids) or ``str`` (OCID sequence paths).

    Raises:
        ConfigError: unreadable JSON or a field of the wrong type.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: split file not found; check --split-file") from None
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{path}: not a readable JSON split file ({exc}); fix the file") from None
    if not isinstance(data, dict) or not isinstance(data.get("splits"), dict):
        raise ConfigError(
            f'{path}: a split file is a JSON object with a "splits" object; see docs/datasets.md'
        )
    splits: dict[str, SplitDef] = {}
    for name, entry in data["splits"].items():
        where = f"splits.{name}"
        if not isinstance(entry, dict):
            raise ConfigError(f"{path}: {where} must be an object; fix the split file")
        unknown = set(entry) - {"scenes", "classes", "frames", "folds"}
        if unknown:
            raise ConfigError(
                f"{path}: {where} has unknown keys {sorted(unknown)}; fix the split file"
            )
        scenes = entry.get("scenes")
        if scenes is not None:
            if scene_type is int:
                scenes = _int_list(scenes, path, f"{where}.scenes")
            elif not isinstance(scenes, list) or not all(isinstance(s, str) for s in scenes):
                raise ConfigError(
                    f"{path}: {where}.scenes must be a list of strings; fix the split file"
                )
            else:
                scenes = tuple(scenes)
        classes = entry.get("classes")
        if classes is not None:
            classes = _int_list(classes, path, f"{where}.classes")
        frames = entry.get("frames")
        if frames is not None:
            if not isinstance(frames, list) or not all(isinstance(f, str) for f in frames):
                raise ConfigError(
                    f"{path}: {where}.frames must be a list of strings; fix the split file"
                )
            frames = tuple(frames)
        folds = entry.get("folds")
        if folds is not None:
            if not isinstance(folds, list) or not folds:
                raise ConfigError(f"{path}: {where}.folds must be a non-empty list of class lists")
            folds = tuple(_int_list(f, path, f"{where}.folds[{i}]") for i, f in enumerate(folds))
        splits[name] = SplitDef(scenes, classes, frames, folds)
    return splits


def write_split_file(path: Path, dataset: str, splits: dict[str, SplitDef]) -> None:
    """Write splits in the format :func:`load_split_file` reads."""
    out = {}
    for name, split in splits.items():
        entry = {}
        for field in ("scenes", "classes", "frames"):
            value = getattr(split, field)
            if value is not None:
                entry[field] = list(value)
        if split.folds is not None:
            entry["folds"] = [list(f) for f in split.folds]
        out[name] = entry
    Path(path).write_text(json.dumps({"dataset": dataset, "splits": out}, indent=2) + "\n")


def check_split_ids(
    splits: dict[str, SplitDef],
    path: Path,
    known_scenes: set | None,
    known_classes: set[int] | None,
) -> None:
    """Refuse a split file that names scenes or classes the dataset does not have."""
    for name, split in splits.items():
        if known_scenes is not None and split.scenes is not None:
            missing = sorted(set(split.scenes) - known_scenes)
            if missing:
                raise ConfigError(
                    f"{path}: split {name!r} names unknown scenes {missing[:5]}; "
                    "fix the split file or the dataset root"
                )
        if known_classes is not None:
            named = set(split.classes or ())
            for fold in split.folds or ():
                named |= set(fold)
            missing = sorted(named - known_classes)
            if missing:
                raise ConfigError(
                    f"{path}: split {name!r} names unknown class ids {missing[:5]}; fix the split file"
                )
