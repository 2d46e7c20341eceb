"""The one family of user-facing failures.

Every error a user can cause (a missing root, an unreadable file, a malformed
option) raises :class:`SgcliError` with a message that names the file and the
fix. The CLI maps it to exit code 2 and prints only the message; ``--debug``
shows the traceback.
"""

from __future__ import annotations


class SgcliError(Exception):
    """A failure caused by the user's input; the message says what to do."""

    exit_code = 2


class DataError(SgcliError):
    """A dataset file is missing, unreadable or of the wrong shape or type."""


class ConfigError(SgcliError):
    """An option, split file or other configuration value is invalid."""


class SgcliWarning(UserWarning):
    """Something the library recovered from that the user should hear of (the CLI prints one line)."""


def warn(message: str) -> None:
    """Tell the user, in one line, about damage the library worked around (e.g. a discarded chunk)."""
    import warnings

    warnings.warn(message, SgcliWarning, stacklevel=2)


def check_number(
    option: str,
    value: float | int | None,
    *,
    minimum: float | None = None,
    above: float | None = None,
    maximum: float | None = None,
    below: float | None = None,
    integer: bool = False,
) -> None:
    """Refuse a number out of its option's range in one line that names the option and the range.

    The requests of the stages and the readers call this, so the library refuses what the CLI
    would (``None`` means "not given" and passes). ``minimum``/``maximum`` are inclusive bounds,
    ``above``/``below`` exclusive ones; NaN and infinity are always refused.
    """
    import math

    if value is None:
        return
    parts = []
    if minimum is not None:
        parts.append(f">= {minimum:g}")
    if above is not None:
        parts.append(f"> {above:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    if below is not None:
        parts.append(f"< {below:g}")
    wanted = ("an integer " if integer else "a number ") + " and ".join(parts)
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{option} {value!r}: must be {wanted}") from None
    ok = (
        math.isfinite(number)
        and (not integer or number == int(number))
        and (minimum is None or number >= minimum)
        and (above is None or number > above)
        and (maximum is None or number <= maximum)
        and (below is None or number < below)
    )
    if not ok:
        raise ConfigError(f"{option} {value}: must be {wanted}; pass a value in that range")
