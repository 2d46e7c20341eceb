"""What a cache was computed from: a fingerprint of each frame's input files.

Every ragged cache that is computed from dataset frames (the candidates, both
embedding tables, the instance index) keeps, per frame, two 16-byte digests
of the frame's input files (``Dataset.frame_files``: images, labels, meta,
grasps):

- ``frames/source_stat``: SHA-256 of (path relative to the root, size,
  modification time and inode change time in ns) of each file: a few
  ``stat`` calls per frame, cheap enough to check on every read. The change
  time is there because the modification time can be set back (``touch -r``,
  ``cp -p``, ``rsync -t``, tar keep it): a file replaced with the same size
  and modification time still has a new change time, which nothing but the
  kernel sets;
- ``frames/source_content``: SHA-256 of (relative path, SHA-256 of the
  bytes) of each file, computed when the frame is written (the stage reads
  those files then anyway; the operating system still holds them).

and the attr ``source_root`` (the dataset root it was computed from).

A reader compares the stat digest of each frame it uses with the files now on
disk; only where it differs (a regenerated root, another root with the same
frame keys, a copy that changed the modification times) does it hash the
contents (a copy, a move, a ``chmod`` also change the change time: they
cost a content hash, not a refusal), and a frame whose contents differ too is *changed*: the cache is
refused in one line that names the changed frames and the fix (``--force`` to
rebuild, or the stage to rerun). A copy or move of the dataset (same bytes,
another root or other mtimes) is accepted; the cost is one content hash of its
frames per run until the cache is rebuilt.

Caches written before these columns existed have no fingerprints and are not
checked (``sgcli cache verify`` says so).

Derived files record what they were computed from in turn: the episodes file
the digest of the candidates' content fingerprints of every frame it names
(:func:`sources_digest`), checked by ``evaluate`` and ``train-heads``
against the candidates file they read.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sgcli.errors import SgcliError

#: bytes kept of each SHA-256 digest
DIGEST_BYTES = 16
STAT_COLUMN = "frames/source_stat"
CONTENT_COLUMN = "frames/source_content"
ROOT_ATTR = "source_root"
_BLOCK = 1 << 22


def _relative(root: Path, path: Path) -> str:
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return path.as_posix()


def _file_sha256(path: Path) -> bytes:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(_BLOCK), b""):
            digest.update(block)
    return digest.digest()


@dataclass
class FrameSources:
    """The input files of a dataset's frames, fingerprinted on demand.

    Args:
        root: the dataset root (paths are hashed relative to it, so a moved
            copy of the dataset fingerprints the same).
        files_of: frame key -> the files the frame is read from (a missing
            optional file is simply not listed).
    """

    root: Path
    files_of: Callable[[str], Sequence[Path]]
    _content: dict[str, bytes] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        self.root = Path(self.root).resolve()

    def _files(self, key: str) -> list[Path]:
        return sorted((Path(p) for p in self.files_of(key)), key=lambda p: _relative(self.root, p.resolve()))

    def stat(self, key: str) -> bytes:
        """The stat digest of a frame's files (missing files hash as missing)."""
        digest = hashlib.sha256(key.encode())
        for path in self._files(key):
            try:
                st = path.stat()
                digest.update(
                    f"{_relative(self.root, path.resolve())}:{st.st_size}:{st.st_mtime_ns}:{st.st_ctime_ns};".encode()
                )
            except OSError:
                digest.update(f"{_relative(self.root, path.resolve())}:missing;".encode())
        return digest.digest()[:DIGEST_BYTES]

    def content(self, key: str) -> bytes:
        """The content digest of a frame's files (remembered for the run)."""
        if key not in self._content:
            digest = hashlib.sha256(key.encode())
            for path in self._files(key):
                digest.update(_relative(self.root, path.resolve()).encode())
                try:
                    digest.update(_file_sha256(path))
                except OSError:
                    digest.update(b"missing")
            self._content[key] = digest.digest()[:DIGEST_BYTES]
        return self._content[key]

    def values(self, key: str) -> dict[str, np.ndarray]:
        """The per-frame columns of a frame, for a ragged writer."""
        return {
            STAT_COLUMN: np.frombuffer(self.stat(key), np.uint8),
            CONTENT_COLUMN: np.frombuffer(self.content(key), np.uint8),
        }

    def changed(self, keys: Sequence[str], stat: np.ndarray, content: np.ndarray) -> list[str]:
        """The frames of ``keys`` whose files differ from the stored digests (rows aligned with keys)."""
        out = []
        for key, s, c in zip(keys, stat, content):
            s, c = bytes(np.asarray(s, np.uint8)), bytes(np.asarray(c, np.uint8))
            if not any(c) or s == self.stat(key):  # all zeros: written before fingerprints
                continue
            if c != self.content(key):
                out.append(key)
        return out


def changed_message(path: Path, changed: Sequence[str], stored_root: str, root: Path, fix: str) -> str:
    """One line: the file, how many frames changed (the first few named), the roots if they differ, the fix."""
    shown = ", ".join(changed[:3]) + (f" and {len(changed) - 3} more" if len(changed) > 3 else "")
    where = ""
    if stored_root and str(Path(stored_root)) != str(Path(root).resolve()):
        where = f" (it was computed from {stored_root}, the root is now {Path(root).resolve()})"
    return (
        f"{path}: computed from other data: the files of {len(changed)} frame(s) changed since it was "
        f"written ({shown}){where}; {fix}"
    )


def sources_digest(keys: Iterable[str], content_of: Callable[[str], bytes | None]) -> str:
    """Hex digest over the sorted frame keys and their content fingerprints ('' if any is unknown)."""
    digest = hashlib.sha256()
    for key in sorted(set(keys)):
        value = content_of(key)
        if value is None:
            return ""
        digest.update(key.encode() + b"\0" + value)
    return digest.hexdigest()[:32]


def check_sources(path: Path, keys: Sequence[str], stat, content, stored_root: str, sources: FrameSources, fix: str) -> None:
    """Raise the one-line refusal when a frame of ``keys`` changed (``stat``/``content`` rows aligned)."""
    changed = sources.changed(keys, stat, content)
    if changed:
        raise SgcliError(changed_message(path, changed, stored_root, sources.root, fix))
