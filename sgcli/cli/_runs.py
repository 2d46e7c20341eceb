"""``--split``, ``--fold`` and ``--shots`` lists: the runs one ``score`` or ``evaluate`` call does."""

from __future__ import annotations

from typing import TYPE_CHECKING

from sgcli.errors import ConfigError

if TYPE_CHECKING:
    from sgcli.datasets.base import Dataset


def parse_ints(text: str, what: str) -> list[int]:
    """``"1,5"`` -> [1, 5]; anything else (no value, one twice) is a ConfigError naming ``--<what>``."""
    try:
        values = [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or len(set(values)) != len(values):
        raise ConfigError(f"--{what} {text!r}: expected integers separated by commas, each once, e.g. 1,5")
    return values


def split_folds(dataset: Dataset, splits: str, fold: str | None) -> list[tuple[str, list[int | None]]]:
    """Each split ``--split`` names (``similar`` or ``10i,similar,novel``) with the folds ``--fold`` names for it.

    With one split, ``--fold`` on a split without folds is an error, as it always was. With
    several, ``--fold`` applies to those that have folds (``--split 10i,similar,novel --fold
    all``: 10i's four folds, then similar and novel) and must fit at least one of them.
    """
    folded_splits = dataset.folded_splits
    names = [s.strip() for s in splits.split(",") if s.strip()]
    if not names or len(set(names)) != len(names):
        raise ConfigError(f"--split {splits!r}: expected split names separated by commas, each once, e.g. similar,novel")
    if fold is not None and len(names) > 1 and not any(n in folded_splits for n in names):
        raise ConfigError(f"none of the splits {','.join(names)} has folds; drop --fold")
    runs = []
    for name in names:
        applies = len(names) == 1 or name in folded_splits
        runs.append((name, fold_list(folded_splits, name, fold if applies else None)))
    for name, folds in runs:  # every split and fold checked before the first run starts
        for f in folds:
            dataset.split_spec(name, f)
    return runs


def fold_list(folded_splits: dict[str, int], split: str, fold: str | None) -> list[int | None]:
    """The folds ``--fold`` names for ``split``: None (an unfolded split), ``0,1`` or ``all``."""
    if fold == "all":
        n_folds = folded_splits.get(split)
        if n_folds is None:
            raise ConfigError(f"split {split!r} has no folds; drop --fold")
        return list(range(n_folds))
    if fold is None:
        return [None]
    return parse_ints(fold, "fold")
