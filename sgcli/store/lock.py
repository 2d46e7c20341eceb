"""A per-file writer lock: two processes never write one cache file."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from sgcli.errors import SgcliError


class WriterLock:
    """An exclusive ``flock`` on ``<path>.lock``, released on close or process death."""

    def __init__(self, path: Path) -> None:
        self.path = Path(str(path) + ".lock")
        self._fd: int | None = None

    def acquire(self) -> WriterLock:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise SgcliError(
                f"{self.path.parent}: cannot write the cache here ({exc}); pass a writable --cache"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 64).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise SgcliError(
                f"{self.path.with_suffix('')}: being written by {holder}; wait for it to finish "
                "(or give this run another --cache or --shard)"
            ) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()}".encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> WriterLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
