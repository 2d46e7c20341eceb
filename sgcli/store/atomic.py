"""Atomic writes: a file appears under its name only when complete.

Every cache file (HDF5) and every output of ``evaluate`` (JSON, JSONL,
Markdown) is written to ``<name>.tmp`` and renamed when the writer finishes
without error, so a reader never sees a half-written file under the final
name. A failed write removes its temporary file. (``<name>.partial`` is the
folder of a resumable run, see ``sgcli.store.ragged``.)
"""

from __future__ import annotations

import errno
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import h5py

from sgcli.errors import SgcliError


def partial_path(path: Path) -> Path:
    """The folder a resumable run of ``path`` keeps its chunks in."""
    path = Path(path)
    return path.with_name(path.name + ".partial")


def temporary_path(path: Path) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".tmp")


@contextmanager
def atomic_h5(path: Path, disk_bytes: int | None = None) -> Iterator[h5py.File]:
    """Write the HDF5 file ``path`` through ``<path>.tmp`` and a rename.

    HDF5 meets a full disk badly: a failed write poisons the open file, its close raises again
    and freeing its objects can crash the interpreter. So by default the file is built in
    memory (HDF5's core driver, no backing store) and its image written with plain file I/O,
    where a full disk is one ``OSError``. A file too large for memory (a joined cache, the
    episodes of a long run) passes ``disk_bytes``, a generous estimate of its size: HDF5
    writes it on disk after a check that this much space is free.

    Raises:
        SgcliError: the folder cannot be created or written, or the disk is (or fills) full.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        if disk_bytes is None:
            handle = h5py.File(tmp, "w", driver="core", backing_store=False)
        else:
            _check_free_space(path, disk_bytes)
            handle = h5py.File(tmp, "w")
    except OSError as exc:
        raise SgcliError(
            f"{path.parent}: cannot write the cache here ({exc}); pass a writable --cache"
        ) from None
    try:
        yield handle
        if disk_bytes is None:
            handle.flush()
            image = handle.id.get_file_image()
            handle.close()
            with open(tmp, "wb") as stream:
                stream.write(image)
        else:
            handle.close()
        os.replace(tmp, path)
    except (OSError, RuntimeError) as exc:  # a full disk, a lost mount: one line, not HDF5's chained errors
        _close_quietly(handle)
        tmp.unlink(missing_ok=True)
        raise write_failure(path, exc, "--cache") from None
    except BaseException:
        _close_quietly(handle)
        tmp.unlink(missing_ok=True)
        raise


def _write_failure(exc: BaseException, path: Path | None = None, option: str = "--cache") -> tuple[str, str]:
    """Why a write failed and what to do, for the one line. A full disk is named as such also
    where the library's error does not say so (torch's "file write failed"): when the disk
    holding ``path`` has less than a MiB left."""
    full = isinstance(exc, OSError) and exc.errno == errno.ENOSPC or "errno = 28" in str(exc)
    if not full and path is not None:
        try:
            full = shutil.disk_usage(Path(path).parent).free < 2**20
        except OSError:
            pass
    if full:
        return "no space left on the device", f"free disk space and rerun, or pass another {option}"
    if isinstance(exc, OSError) and exc.errno == errno.ENAMETOOLONG:
        return "its name is too long for the file system", f"pass a shorter {option}"
    return " ".join(str(exc).split())[:160], f"check the folder and its disk, or pass another {option}"


def write_failure(path: Path, exc: BaseException, option: str) -> SgcliError:
    """The one-line error of a failed write of ``path`` (``option`` names where it came from)."""
    reason, fix = _write_failure(exc, path, option)
    return SgcliError(f"{path}: cannot write it ({reason}); {fix}")


def atomic_write_bytes(path: Path, data: bytes, option: str) -> Path:
    """Write ``data`` to ``path`` through ``<path>.tmp`` and a rename; nothing is left on failure.

    Raises:
        SgcliError: the folder cannot be created or written, or the disk is full.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise write_failure(path, exc, option) from None
    return path


def _check_free_space(path: Path, needed: int) -> None:
    """Refuse, before HDF5 writes anything, a file that would not fit on its disk."""
    needed = int(needed) + 2**20  # HDF5's own metadata and a margin
    free = shutil.disk_usage(path.parent).free
    if free < needed:
        raise SgcliError(
            f"{path}: needs about {needed / 2**20:.1f} MiB, {free / 2**20:.1f} MiB free on its disk; "
            "free disk space and rerun, or pass another --cache"
        )


def _close_quietly(handle: h5py.File) -> None:
    try:
        handle.close()
    except Exception:  # closing a file whose writes failed can fail again; the error above says why
        pass


def check_writable(path: Path, option: str) -> None:
    """Refuse, before any work, a ``path`` that cannot be created: its nearest existing ancestor
    is a regular file, or a folder this process may not write (nothing is created here)."""
    path = Path(path)
    for part in path.parts:
        limit = 255  # NAME_MAX of Linux, macOS and Windows file systems
        if len(part.encode()) > limit:
            raise SgcliError(
                f"{path}: a name of {len(part.encode())} bytes ({part[:24]}...), over the {limit} a file "
                f"system takes; pass a shorter {option}"
            )
    try:
        is_dir = path.is_dir()
    except OSError as exc:  # a path the system refuses to look up (too long in all, a loop)
        raise write_failure(path, exc, option) from None
    if is_dir:
        if not os.access(path, os.W_OK):
            raise SgcliError(f"{path}: cannot write here, the folder is not writable; pass a writable {option}")
        return
    parent = path.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise SgcliError(f"{path}: cannot write it, {parent} is a file, not a folder; pass another {option}")
    if not os.access(parent, os.W_OK):
        raise SgcliError(f"{path}: cannot write it, {parent} is not writable; pass a writable {option}")


@contextmanager
def atomic_text_lines(path: Path) -> Iterator:
    """Open ``<path>.tmp`` for text written piece by piece (a file too large to build as one
    string); rename it to ``path`` on success, remove it on any failure.

    Raises:
        SgcliError: the folder cannot be created or written.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(tmp, "w")
    except OSError as exc:
        raise write_failure(path, exc, "output folder") from None
    try:
        with handle:
            yield handle
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise write_failure(path, exc, "output folder") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` through ``<path>.tmp`` and a rename (:func:`atomic_text_lines`).

    Raises:
        SgcliError: the folder cannot be created or written.
    """
    with atomic_text_lines(path) as handle:
        handle.write(text)
    return Path(path)
