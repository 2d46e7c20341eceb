"""``--fold`` and ``--shots`` lists: the runs one ``score`` or ``evaluate`` call does."""

from __future__ import annotations

from sgcli.errors import ConfigError


def parse_ints(text: str, what: str) -> list[int]:
    """``"1,5"`` -> [1, 5]; anything else is a ConfigError naming ``--<what>``."""
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"--{what} {text!r}: expected integers separated by commas, e.g. 1,5") from None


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
