"""What a command learns from the SLURM job it runs in."""

from __future__ import annotations

import os
import signal
from collections.abc import Iterator, Mapping
from contextlib import contextmanager

from sgcli.errors import ConfigError

#: the exit status of a process ended by SIGTERM (128 + 15), what SLURM reports for it
TERMINATED_EXIT = 143


def shard_from_env(environ: Mapping[str, str] | None = None) -> tuple[int, int] | None:
    """``(K, N)`` of a job array task, or None outside a job array.

    The array must be ``0-(N-1)`` (``--array=0-15``, any ``%`` throttle): task
    ``K`` is ``SLURM_ARRAY_TASK_ID`` and ``N`` is ``SLURM_ARRAY_TASK_COUNT``.
    Any other array (``--array=1-16``, ``--array=7`` to rerun one task) is
    refused: its count is not the number of shards, and guessing would write
    a shard of another partition of the frames.
    """
    env = os.environ if environ is None else environ
    task = env.get("SLURM_ARRAY_TASK_ID")
    if task is None:
        return None
    try:
        k = int(task)
        n = int(env["SLURM_ARRAY_TASK_COUNT"])
        low = int(env.get("SLURM_ARRAY_TASK_MIN", "0"))
        high = int(env.get("SLURM_ARRAY_TASK_MAX", str(n - 1)))
    except (KeyError, ValueError):
        raise ConfigError(
            f"SLURM_ARRAY_TASK_ID={task} without a readable SLURM_ARRAY_TASK_COUNT: pass --shard K/N"
        ) from None
    if low != 0 or high != n - 1 or not 0 <= k < n:
        raise ConfigError(
            f"SLURM job array {low}-{high} of {n} tasks is not 0-{n - 1}, so its task id {k} "
            f"is not a shard of {n}: pass --shard {k}/N with N the number of shards"
        )
    return k, n


class Terminated(SystemExit):
    """SIGTERM arrived (``scancel``, preemption, the end of ``--time``)."""


@contextmanager
def stop_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM into an exception for the body, so that writers flush what they hold.

    SLURM sends SIGTERM to a cancelled, preempted or timed-out job and SIGKILL
    ``KillWait`` seconds later; without a handler Python dies at once and the
    unflushed frames are lost. The exit status stays 143, as for the signal.
    """

    def _raise(signum, frame):
        raise Terminated(TERMINATED_EXIT)

    try:
        previous = signal.signal(signal.SIGTERM, _raise)
    except ValueError:  # not the main thread: leave the default
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
