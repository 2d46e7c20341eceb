"""Ragged HDF5 tables: per-frame rows of variable count, written frame by frame.

A table holds ``frames/key`` and ``frames/start`` (row offsets: the rows of
frame i are ``start[i]:start[i+1]``) plus any per-frame and per-row datasets.

Crash safety: HDF5 files are not journaled, and a process killed inside an
HDF5 write can leave a file that opens but cannot be written again (seen
here: "bad heap index"). So a run never appends to a shared HDF5 file. It
buffers frames in memory and writes them out as small, complete chunk files
``<name>.partial/chunk-NNNNNN.h5``, each written to a temporary name and
renamed, every ``flush_frames`` frames or ``flush_seconds`` seconds. A killed
run loses at most the frames of its unflushed buffer; the next run lists the
chunks, skips their frames and goes on. :meth:`RaggedWriter.finish`
concatenates the chunks in order into ``<name>`` (again through a temporary
file) and removes the partial folder. The finished file holds the same
datasets whether or not the run was interrupted: the chunk boundaries do not
show in the concatenation. Adding frames to a finished file moves it into the
partial folder as its first chunk.

All writing goes through this module and ``atomic``; the schema of each
cache (which datasets, which attrs) lives with the module that owns it.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from sgcli.errors import SgcliError, warn
from sgcli.store.atomic import atomic_h5, atomic_write_text, partial_path
from sgcli.store.config_hash import describe_difference
from sgcli.store.lock import WriterLock
from sgcli.store.sources import (
    CONTENT_COLUMN,
    DIGEST_BYTES,
    ROOT_ATTR,
    STAT_COLUMN,
    FrameSources,
    changed_message,
    check_sources,
)

TEXT = h5py.string_dtype()
BYTES = h5py.vlen_dtype(np.uint8)
ATTRS_FILE = "attrs.json"


@dataclass(frozen=True)
class Column:
    """A dataset of a ragged table.

    Attributes:
        name: path inside the file, e.g. ``masks/score``.
        dtype: numpy dtype, or ``TEXT`` / ``BYTES`` for variable-length values.
        shape: trailing shape of one row, e.g. ``(4,)`` for a box.
        per_frame: one value per frame (else one per row).
        compress: gzip the dataset, one row per chunk (heatmaps).
    """

    name: str
    dtype: object
    shape: tuple[int, ...] = ()
    per_frame: bool = False
    compress: bool = False


def _json_attrs(attrs: Mapping) -> dict:
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in attrs.items()}


def _chunk_number(path: Path) -> int:
    try:
        return int(path.stem.split("-", 1)[1])
    except (IndexError, ValueError):
        return 0


def _write_bytes(ds: h5py.Dataset, row: int, values) -> None:
    """Write variable-length byte rows one by one: h5py would read a batch of equal-length
    rows as one 2-D array and refuse it."""
    for i, v in enumerate(values):
        ds[row + i] = v


def _create(f: h5py.File, col: Column, n: int) -> h5py.Dataset:
    chunk_rows = 1 if col.compress else max(1, min(n, 4096))
    return f.create_dataset(
        col.name,
        shape=(n, *col.shape),
        dtype=col.dtype,
        chunks=(chunk_rows, *col.shape) if n else None,
        compression="gzip" if col.compress and n else None,
    )


class RaggedWriter:
    """Write frames as chunk files under ``<path>.partial/``; :meth:`finish` joins them into ``path``.

    Args:
        path: the final file name.
        columns: the table's datasets (besides ``frames/key`` and ``frames/start``).
        attrs: file attributes; ``attrs["config"]`` (JSON text) and
            ``attrs["config_hash"]`` identify the configuration.
        force: discard an existing file or partial run of another configuration,
            or one computed from frames whose files changed since.
        flush_frames, flush_seconds: write a chunk after this many buffered
            frames, or when the oldest buffered frame is this old.
        sources: the frames' input files (``sgcli.store.sources``): adds the
            per-frame fingerprint columns, and refuses (or with ``force``
            discards) frames already written whose files changed since.

    Resuming over damage: a chunk that does not open or lacks a dataset (cut
    short, overwritten) is discarded with a one-line warning and its frames
    are redone; a chunk holding a frame of an earlier chunk likewise. Chunk
    numbers only grow (the next is one past the largest), so a lost chunk
    never makes two share a name. An unreadable ``attrs.json`` is refused
    with the fix; a partial folder without chunks is removed.
    """

    def __init__(
        self,
        path: Path,
        columns: list[Column],
        attrs: Mapping,
        force: bool = False,
        flush_frames: int = 16,
        flush_seconds: float = 30.0,
        sources: FrameSources | None = None,
    ) -> None:
        self.path = Path(path)
        self.partial = partial_path(self.path)
        self.sources = sources
        self.columns = list(columns)
        if sources is not None:
            self.columns += [
                Column(STAT_COLUMN, np.uint8, (DIGEST_BYTES,), per_frame=True),
                Column(CONTENT_COLUMN, np.uint8, (DIGEST_BYTES,), per_frame=True),
            ]
        self.attrs = dict(attrs)
        if sources is not None:
            self.attrs[ROOT_ATTR] = str(sources.root)
        self.flush_frames = flush_frames
        self.flush_seconds = flush_seconds
        self._buffer: list[tuple[str, Mapping, Mapping, int]] = []
        self._buffer_since = 0.0
        self._lock = WriterLock(self.path).acquire()
        try:
            self._open(force)
        except BaseException:
            self._lock.release()
            raise

    # ---- opening and resuming -------------------------------------------------------
    def _refuse_other_config(self, stored: Mapping, source: Path, force: bool) -> bool:
        """True when ``stored`` attrs match this configuration; refuse (or False with force)."""
        if stored.get("config_hash") == self.attrs.get("config_hash") and stored.get("schema") == self.attrs.get(
            "schema"
        ):
            return True
        if force:
            return False
        if stored.get("schema") != self.attrs.get("schema"):
            raise SgcliError(
                f"{source}: not a {self.attrs.get('schema')} file (schema {stored.get('schema')!r}); "
                "delete it or pass --force to replace it"
            )
        try:
            why = describe_difference(json.loads(stored.get("config", "{}")), json.loads(self.attrs["config"]))
        except (TypeError, ValueError):
            why = ""
        raise SgcliError(
            f"{source}: written with another configuration ({why or 'config hash differs'}); "
            "pass --force to replace it, or another --cache"
        )

    def _write_partial_attrs(self) -> None:
        atomic_write_text(self.partial / ATTRS_FILE, json.dumps(_json_attrs(self.attrs)))

    def _stored_partial_attrs(self) -> dict | None:
        """The partial folder's attrs; None when it has none (a kill right after creating it)."""
        attrs_file = self.partial / ATTRS_FILE
        if not attrs_file.is_file():
            return None
        try:
            stored = json.loads(attrs_file.read_text())
            if not isinstance(stored, dict):
                raise ValueError("not a JSON object")
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise SgcliError(
                f"{attrs_file}: unreadable ({exc}); delete {self.partial} (its frames are redone) "
                "or pass --force"
            ) from None
        return stored

    def _open(self, force: bool) -> None:
        self._reopened = False
        self._done: list[str] = []
        try:
            self.partial.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SgcliError(f"{self.partial.parent}: cannot create the cache folder ({exc}); pass a writable --cache") from None
        if self.partial.exists() and not self.partial.is_dir():
            raise SgcliError(f"{self.partial}: in the way of the cache's partial folder; delete it")
        if self.partial.is_dir():
            try:
                stored = self._stored_partial_attrs()
            except SgcliError:
                if not force:
                    raise
                stored = None
            if stored is None and (force or not any(self.partial.glob("chunk-*.h5"))):
                shutil.rmtree(self.partial)  # nothing was written into it, or --force
            elif stored is None:
                raise SgcliError(
                    f"{self.partial}: chunks without their {ATTRS_FILE}; delete the folder (its frames "
                    "are redone) or pass --force"
                )
            elif not self._refuse_other_config(stored, self.partial, force):
                shutil.rmtree(self.partial)  # another configuration, with --force
        if self.path.exists():
            try:
                with h5py.File(self.path, "r") as f:
                    same = self._refuse_other_config(dict(f.attrs), self.path, force)
                    stored_root = str(f.attrs.get(ROOT_ATTR, ""))
            except OSError as exc:
                if not force:
                    raise SgcliError(
                        f"{self.path}: not a readable HDF5 file ({exc}); delete it or pass --force to rebuild it"
                    ) from None
                same = False
            if same:
                stat, content = [], []
                keys, why = self._read_chunk(self.path, stat, content)
                if why and not force:
                    raise SgcliError(f"{self.path}: {why}; delete it or pass --force to rebuild it")
                if why:
                    same = False
                elif self.sources is not None and keys:
                    same = not self._changed(keys, stat, content, stored_root, force)
            if same and not self.partial.is_dir():
                # Adding frames to a finished file: it becomes the first chunk again.
                self.partial.mkdir()
                self._write_partial_attrs()
                os.replace(self.path, self.partial / "chunk-000000.h5")
                self._reopened = True
            # else: the old file stays in place until :meth:`finish` replaces it, so a run that
            # fails before then leaves the cache as it was
        if not self.partial.is_dir():
            try:
                self.partial.mkdir()
                self._write_partial_attrs()
            except (OSError, SgcliError) as exc:
                raise SgcliError(f"{self.partial.parent}: cannot write the cache here ({exc}); pass a writable --cache") from None
        for leftover in self.partial.glob("*.tmp"):
            leftover.unlink()  # a chunk being written when the run was killed
        self._chunks: list[Path] = []
        self._next = 1 + max((_chunk_number(c) for c in self.partial.glob("chunk-*.h5")), default=0)
        stat, content = [], []
        for chunk in sorted(self.partial.glob("chunk-*.h5"), key=_chunk_number):
            keys, why = self._read_chunk(chunk, stat, content)
            if why:
                warn(f"{chunk}: {why}; discarded, its frames are redone")
                chunk.unlink()
                continue
            self._chunks.append(chunk)
            self._done.extend(keys)
        if self.sources is not None and self._done:
            if self._changed(self._done, stat, content, str(self.attrs.get(ROOT_ATTR, "")), force):
                for chunk in self._chunks:
                    chunk.unlink()
                self._chunks, self._done, self._reopened = [], [], False

    def _changed(self, keys: list[str], stat, content, stored_root: str, force: bool) -> bool:
        """True (with ``force``) when frames of ``keys`` were written from files that changed since;
        without ``force`` that is refused, naming the frames."""
        changed = self.sources.changed(keys, stat, content)
        if changed and not force:
            raise SgcliError(changed_message(self.path, changed, stored_root, self.sources.root, "pass --force to rebuild it"))
        return bool(changed)

    def _read_chunk(self, chunk: Path, stat: list, content: list) -> tuple[list[str], str]:
        """A chunk's frame keys, appending its fingerprints; or the reason it cannot be used."""
        done = set(self._done)
        try:
            with h5py.File(chunk, "r") as f:
                keys = [k.decode() if isinstance(k, bytes) else k for k in f["frames/key"][:]]
                start = f["frames/start"][:]
                if len(start) != len(keys) + 1 or (len(start) and int(start[0]) != 0):
                    return [], "its frame offsets do not match its frames"
                for col in self.columns:
                    if col.name in (STAT_COLUMN, CONTENT_COLUMN) and col.name not in f:
                        continue  # written before fingerprints: not checked
                    if col.name not in f:
                        return [], f"it lacks {col.name}"
                    want = len(keys) if col.per_frame else int(start[-1])
                    if len(f[col.name]) != want:
                        return [], f"{col.name} has {len(f[col.name])} entries, not {want}"
                if len(set(keys)) != len(keys) or done.intersection(keys):
                    return [], "it repeats frames of another chunk"
                if self.sources is not None:
                    unknown = np.zeros((len(keys), DIGEST_BYTES), np.uint8)
                    stat.extend(f[STAT_COLUMN][:] if STAT_COLUMN in f else unknown)
                    content.extend(f[CONTENT_COLUMN][:] if CONTENT_COLUMN in f else unknown)
        except (OSError, KeyError, ValueError) as exc:
            return [], f"unreadable ({exc})"
        return keys, ""

    # ---- writing --------------------------------------------------------------------
    def done_keys(self) -> list[str]:
        """Keys of the frames already written (flushed or buffered), in order."""
        return self._done + [b[0] for b in self._buffer]

    def append(self, key: str, frame_values: Mapping, row_values: Mapping, n_rows: int) -> None:
        """Add one frame: its per-frame values and its ``n_rows`` rows."""
        if self.sources is not None:
            frame_values = {**frame_values, **self.sources.values(key)}
        if not self._buffer:
            self._buffer_since = time.monotonic()
        self._buffer.append((key, dict(frame_values), dict(row_values), n_rows))
        if len(self._buffer) >= self.flush_frames or time.monotonic() - self._buffer_since >= self.flush_seconds:
            self.flush()

    def flush(self) -> None:
        """Write the buffered frames as one chunk file (atomically)."""
        if not self._buffer:
            return
        # one past the largest number ever used here: a lost chunk never makes two share a name
        chunk = self.partial / f"chunk-{self._next:06d}.h5"
        self._next += 1
        keys = [b[0] for b in self._buffer]
        counts = np.array([b[3] for b in self._buffer], np.int64)
        with atomic_h5(chunk) as f:
            f.create_dataset("frames/key", data=np.array(keys, dtype=object), dtype=TEXT)
            f.create_dataset("frames/start", data=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64))
            for col in self.columns:
                if col.per_frame:
                    values = [b[1][col.name] for b in self._buffer]
                else:
                    values = [v for b in self._buffer if b[3] for v in b[2][col.name]]
                ds = _create(f, col, len(values))
                if values:
                    if col.dtype is BYTES:
                        _write_bytes(ds, 0, [np.frombuffer(bytes(v), np.uint8) for v in values])
                    else:
                        ds[:] = np.stack([np.asarray(v) for v in values])
        self._chunks.append(chunk)
        self._done.extend(keys)
        self._buffer = []

    def finish(self, extra_attrs: Mapping | None = None) -> Path:
        """Flush, join the chunks into the final file, mark it complete, remove the partial folder."""
        self.flush()
        if self._reopened and len(self._chunks) == 1 and not extra_attrs:
            # Nothing was added to a finished file: put it back instead of copying it.
            os.replace(self._chunks[0], self.path)
            shutil.rmtree(self.partial)
            self._lock.release()
            return self.path
        keys = self.done_keys()
        if len(set(keys)) != len(keys):
            repeated = sorted({k for k in keys if keys.count(k) > 1})
            raise SgcliError(
                f"{self.partial}: frames {repeated[:3]} are in two chunks; delete the folder and rerun"
            )
        sources = [h5py.File(c, "r") for c in self._chunks]
        try:
            # chunks are copied as they are (compressed): the joined file is about their sum
            joined_bytes = sum(c.stat().st_size for c in self._chunks)
            with atomic_h5(self.path, disk_bytes=int(1.1 * joined_bytes)) as out:
                for key, value in {**self.attrs, **(extra_attrs or {})}.items():
                    out.attrs[key] = value
                out.attrs["complete"] = True
                self._concatenate(sources, out)
        finally:
            for s in sources:
                s.close()
        shutil.rmtree(self.partial)
        self._lock.release()
        return self.path

    def _concatenate(self, sources: list[h5py.File], out: h5py.File) -> None:
        keys = [k for s in sources for k in s["frames/key"][:]]
        out.create_dataset("frames/key", data=np.array(keys, dtype=object), dtype=TEXT)
        starts, offset = [np.zeros(1, np.int64)], 0
        for s in sources:
            starts.append(s["frames/start"][1:] + offset)
            offset += int(s["frames/start"][-1])
        out.create_dataset("frames/start", data=np.concatenate(starts))
        for col in self.columns:
            total = sum(len(s[col.name]) if col.name in s else len(s["frames/key"]) for s in sources)
            ds = _create(out, col, total)
            row = 0
            for s in sources:
                if col.name not in s:  # a fingerprint column of a chunk written before them: unknown (zeros)
                    row += len(s["frames/key"])
                    continue
                src = s[col.name]
                n = len(src)
                if not n:
                    continue
                if col.compress and src.chunks == ds.chunks and src.compression == ds.compression:
                    # Copy compressed chunks as they are: no gunzip/gzip round trip per heatmap.
                    zeros = (0,) * len(col.shape)
                    for i in range(n):
                        mask, data = src.id.read_direct_chunk((i, *zeros))
                        ds.id.write_direct_chunk((row + i, *zeros), data, mask)
                elif col.dtype is BYTES:
                    _write_bytes(ds, row, src[:])
                else:
                    ds[row : row + n] = src[:]
                row += n

    def close(self, flush: bool = True) -> None:
        """Stop without finishing: flush what is buffered (unless ``flush`` is False: it is
        dropped) so the next run resumes after it.

        A run that wrote nothing leaves no partial folder (a finished file it reopened goes
        back under its name)."""
        try:
            if flush:
                self.flush()
            self._buffer = []
            if self._reopened and len(self._chunks) == 1:
                os.replace(self._chunks[0], self.path)
                self._chunks = []
            if not self._chunks and self.partial.is_dir():
                shutil.rmtree(self.partial)
        finally:
            self._lock.release()


def _check_schema(path: Path, handle: h5py.File, schema: str | None, required: tuple[str, ...]) -> None:
    found = handle.attrs.get("schema")
    if isinstance(found, bytes):
        found = found.decode(errors="replace")
    if schema is not None and found != schema:
        raise SgcliError(
            f"{path}: not a {schema} file (schema {found!r}); delete it or rerun the stage that writes it "
            "with --force"
        )
    missing = [name for name in required if name not in handle]
    if missing:
        raise SgcliError(
            f"{path}: a {found or 'cache'} file without {', '.join(missing[:3])}; delete it or rerun the "
            "stage that writes it with --force"
        )


def shard_path(path: Path, shard: int, n_shards: int) -> Path:
    """``name.h5`` -> ``name.shard-K-of-N.h5`` (K from 0)."""
    path = Path(path)
    return path.with_name(f"{path.stem}.shard-{shard}-of-{n_shards}{path.suffix}")


def parse_shard(text: str) -> tuple[int, int]:
    """``"K/N"`` -> (K, N) with 0 <= K < N."""
    from sgcli.errors import ConfigError

    try:
        k, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ConfigError(f"--shard {text!r}: expected K/N with 0 <= K < N, e.g. 0/4") from None
    if n < 1 or not 0 <= k < n:
        raise ConfigError(f"--shard {text!r}: expected K/N with 0 <= K < N, e.g. 0/4")
    return k, n


def shard_slice(n_items: int, shard: int, n_shards: int) -> slice:
    """Contiguous block ``shard`` of ``n_shards``: the shards in order cover the items in order."""
    bounds = np.linspace(0, n_items, n_shards + 1).round().astype(int)
    return slice(int(bounds[shard]), int(bounds[shard + 1]))


#: the hint of a missing cache file: where it was looked for is the path the message names
ELSEWHERE = "if your caches are elsewhere, pass --cache DIR or set SGCLI_CACHE"


def table_files(path: Path, written_by: str = "the stage that writes it") -> list[Path]:
    """The file of a table: ``path`` itself, else its complete set of shards in order.

    Args:
        written_by: the command that writes the table, for the message when there is none.

    Raises:
        SgcliError: no file, a partial run, or a shard set with missing members.
    """
    path = Path(path)
    if path.exists():
        return [path]
    shards = sorted(path.parent.glob(f"{path.stem}.shard-*-of-*{path.suffix}"))
    if not shards:
        # imported here: the shard sets build on this module
        from sgcli.store.shards import shard_counts, shard_set

        unfinished = shard_counts(path)  # shard runs going on or killed, none finished yet
        if unfinished:
            gaps = shard_set(path, unfinished[-1]).describe_gaps()
            raise SgcliError(f"{path}: {gaps} not finished; finish them (sgcli propose --shard K/{unfinished[-1]}) first")
        if partial_path(path).exists():
            raise SgcliError(f"{path}: the run that writes it has not finished; rerun it to resume")
        raise SgcliError(f"{path}: not found (nor shards of it); `{written_by}` writes it: run it first with the same --root and --cache, or, {ELSEWHERE}")
    counts = {p.name.rsplit("-of-", 1)[1].split(".")[0] for p in shards}
    if len(counts) != 1:
        raise SgcliError(
            f"{path.parent}: shards of different counts ({sorted(counts)}); remove the stale ones"
        )
    n = int(counts.pop())
    expected = [shard_path(path, k, n) for k in range(n)]
    if not all(p.exists() for p in expected):
        from sgcli.store.shards import shard_set

        raise SgcliError(
            f"{path}: {shard_set(path, n).describe_gaps()} not finished; "
            f"finish them (sgcli propose --shard K/{n}) first"
        )
    return expected


class RaggedTable:
    """One or more ragged files (an unsharded file, or the shards of one) read as one table.

    Frame ``i`` of the table is frame ``i - offset`` of the shard holding it;
    row numbers are global (shard row + the rows of the shards before it).

    Args:
        files: the file, or the shards in order.
        schema: the ``schema`` attr the files must carry (None: any).
        required: datasets the files must hold besides ``frames/key`` and ``frames/start``.

    Raises:
        SgcliError: a file that does not open, is not of ``schema``, lacks a
            dataset, repeats a frame, or is a shard of another configuration;
            the message names the file and says to delete it or rebuild it
            with ``--force``.
    """

    def __init__(self, files: list[Path], schema: str | None = None, required: tuple[str, ...] = ()) -> None:
        self.files = list(files)
        self.handles = []
        try:
            for p in self.files:
                try:
                    self.handles.append(h5py.File(p, "r"))
                except OSError as exc:
                    raise SgcliError(
                        f"{p}: not a readable HDF5 file ({exc}); delete it or rerun the stage that writes "
                        "it with --force"
                    ) from None
                _check_schema(p, self.handles[-1], schema, ("frames/key", "frames/start", *required))
            self._index()
        except BaseException:
            self.close()
            raise

    def _index(self) -> None:
        first = self.handles[0]
        self.attrs = dict(first.attrs)
        for p, h in zip(self.files[1:], self.handles[1:]):
            if h.attrs.get("config_hash") != first.attrs.get("config_hash"):
                raise SgcliError(
                    f"{p}: a shard of another configuration than {self.files[0].name}; rerun it"
                )
        keys, starts, frame_offsets, row_offsets = [], [np.zeros(1, np.int64)], [0], [0]
        for p, h in zip(self.files, self.handles):
            k = [v.decode() if isinstance(v, bytes) else v for v in h["frames/key"][:]]
            s = h["frames/start"][:]
            if len(s) != len(k) + 1:
                raise SgcliError(
                    f"{p}: {len(k)} frames but {len(s)} frame offsets; delete it or rerun the stage "
                    "that writes it with --force"
                )
            keys.extend(k)
            starts.append(s[1:] + row_offsets[-1])
            frame_offsets.append(frame_offsets[-1] + len(k))
            row_offsets.append(row_offsets[-1] + int(s[-1]))
        self.keys: list[str] = keys
        self.start = np.concatenate(starts)
        self._frame_offsets = np.asarray(frame_offsets)
        self._row_offsets = np.asarray(row_offsets)
        self.position = {k: i for i, k in enumerate(keys)}
        if len(self.position) != len(keys):
            repeated = sorted({k for i, k in enumerate(keys) if self.position[k] != i})
            raise SgcliError(
                f"{self.files[0]}: frames {repeated[:3]} appear more than once; delete it or rerun the "
                "stage that writes it with --force"
            )

    def frame_values(self, name: str, keys: list[str]) -> np.ndarray | None:
        """A per-frame dataset's values of ``keys`` (in that order); None if a file lacks it."""
        if not all(name in h for h in self.handles):
            return None
        values = np.concatenate([h[name][:] for h in self.handles])
        return values[[self.position[k] for k in keys]] if keys else values[:0]

    def check_sources(self, keys: list[str], sources: FrameSources, fix: str) -> None:
        """Refuse when a frame of ``keys`` was computed from files that changed since (``sgcli.store.sources``)."""
        stat, content = self.frame_values(STAT_COLUMN, keys), self.frame_values(CONTENT_COLUMN, keys)
        if stat is None or content is None:
            return  # written before fingerprints
        check_sources(self.files[0], keys, stat, content, str(self.attrs.get(ROOT_ATTR, "")), sources, fix)

    def content_of(self, key: str) -> bytes | None:
        """The stored content fingerprint of a frame (None: not recorded or not in the table)."""
        if key not in self.position or not all(CONTENT_COLUMN in h for h in self.handles):
            return None
        value = bytes(self.read(CONTENT_COLUMN, frame=key))
        return value if any(value) else None

    @property
    def complete(self) -> bool:
        return all(bool(h.attrs.get("complete", False)) for h in self.handles)

    @property
    def n_rows(self) -> int:
        return int(self.start[-1])

    def rows_of(self, key: str) -> slice:
        """Global row range of a frame."""
        i = self.position[key]
        return slice(int(self.start[i]), int(self.start[i + 1]))

    def read(self, name: str, rows: slice | None = None, frame: str | None = None) -> np.ndarray:
        """Values of dataset ``name``: rows ``rows`` (global), all rows, or one frame's per-frame value."""
        if frame is not None:
            i = self.position[frame]
            s = int(np.searchsorted(self._frame_offsets, i, side="right") - 1)
            return self.handles[s][name][i - self._frame_offsets[s]]
        if rows is None:
            return (
                np.concatenate([h[name][:] for h in self.handles]) if self.handles else np.zeros(0)
            )
        s = int(np.searchsorted(self._row_offsets, rows.start, side="right") - 1)
        s = min(s, len(self.handles) - 1)
        local = slice(rows.start - self._row_offsets[s], rows.stop - self._row_offsets[s])
        return self.handles[s][name][local]

    def close(self) -> None:
        for h in self.handles:
            h.close()

    def __enter__(self) -> RaggedTable:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
