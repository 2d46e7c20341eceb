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
