"""Counts of a dataset per split, for ``sgcli data info``."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from sgcli.datasets.base import Dataset
from sgcli.datasets.index import build_index
from sgcli.structures.progress import Progress


@dataclass
class SplitSummary:
    """What one split (one fold of a folded split) holds."""

    split: str
    fold: int | None
    scenes: int
    frames: int
    classes: list[int]
    instances: int
    grasps: int

    def to_json(self) -> dict:
        return asdict(self)


def summarise(
    dataset: Dataset,
    splits: list[str] | None,
    cache_dir: Path | None,
    progress: Progress | None = None,
) -> list[SplitSummary]:
    """One row per split and fold: scenes, frames, classes, instances and grasps.

    Instances and grasps count only the split's classes where it restricts
    them (a fold of 10i, a synthetic novel split).
    """
    names = list(dataset.split_names) if splits is None else splits
    jobs = []
    for name in names:
        n_folds = dataset.folded_splits.get(name)
        for fold in [None] if n_folds is None else range(n_folds):
            dataset.check_split(name, fold)
            jobs.append((name, fold))
    all_refs = {}
    for name, fold in jobs:
        for ref in dataset.frame_refs(name, fold):
            all_refs[ref.key] = ref
    index = build_index(dataset, list(all_refs.values()), cache_dir, progress)
    position = {key: row for row, key in enumerate(index.keys)}
    rows = []
    for name, fold in jobs:
        refs = dataset.frame_refs(name, fold)
        spec = dataset.split_spec(name, fold)
        in_split = np.zeros(len(index.keys), dtype=bool)
        in_split[[position[r.key] for r in refs]] = True
        keep = in_split[index.frame_row]
        if spec.classes is not None:
            keep &= np.isin(index.class_id, spec.classes)
        rows.append(
            SplitSummary(
                split=name,
                fold=fold,
                scenes=len({r.scene for r in refs}),
                frames=len(refs),
                classes=sorted({int(c) for c in index.class_id[keep]}),
                instances=int(keep.sum()),
                grasps=int(index.n_grasps[keep].sum()),
            )
        )
    return rows
