"""Sets of shard files (``<name>.shard-K-of-N.h5``): which members are finished, running or absent.

A shard is *complete* when its file exists (a run writes it only when all
its frames are done), *partial* when only its ``.partial`` folder does (a run
that is going on or was killed: the frames of its chunk files are kept and
the next run resumes after them), and *missing* otherwise. ``sgcli cache ls``
shows every set; the stages after ``propose`` refuse an incomplete set with
the members it lacks (:func:`sgcli.store.ragged.table_files`).
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass
from pathlib import Path

import h5py

from sgcli.store.atomic import partial_path
from sgcli.store.ragged import shard_path

_SHARD = re.compile(r"^(?P<stem>.+)\.shard-(?P<k>\d+)-of-(?P<n>\d+)(?P<suffix>\.h5)(?P<partial>\.partial)?$")


@dataclass(frozen=True)
class Shard:
    index: int
    state: str  # complete | partial | missing
    frames: int  # frames written (a partial shard's chunks)
    path: str


@dataclass(frozen=True)
class ShardSet:
    """The shards of one table, as the file ``path`` would hold them unsharded."""

    path: str
    count: int
    shards: tuple[Shard, ...]

    @property
    def complete(self) -> bool:
        return all(s.state == "complete" for s in self.shards)

    def in_state(self, state: str) -> list[int]:
        return [s.index for s in self.shards if s.state == state]

    def describe_gaps(self) -> str:
        """``shards 2 (partial, 12 frames), 3 (missing) of 4``."""
        gaps = [
            f"{s.index} ({s.state}{f', {s.frames} frames' if s.state == 'partial' else ''})"
            for s in self.shards
            if s.state != "complete"
        ]
        return f"shard{'s' if len(gaps) > 1 else ''} {', '.join(gaps)} of {self.count}"

    def to_json(self) -> dict:
        return {"path": self.path, "count": self.count, "complete": self.complete, "shards": [asdict(s) for s in self.shards]}


def _keys(path: Path) -> list[str]:
    """The frame keys of a finished file or a chunk; [] for one being moved or renamed
    (the next look counts it)."""
    try:
        with h5py.File(path, "r") as f:
            return [v.decode() if isinstance(v, bytes) else v for v in f["frames/key"][:]]
    except (OSError, KeyError):
        return []


def _files_of(member: Path) -> list[Path]:
    """A shard's finished file, else the chunk files of its partial run."""
    return [member] if member.exists() else sorted(partial_path(member).glob("chunk-*.h5"))


def shard_set(path: Path, count: int) -> ShardSet:
    """The state of each of the ``count`` shards of ``path``."""
    shards = []
    for k in range(count):
        member = shard_path(Path(path), k, count)
        partial = partial_path(member)
        frames = sum(len(_keys(p)) for p in _files_of(member))
        if member.exists():
            shards.append(Shard(k, "complete", frames, str(member)))
        elif partial.is_dir():
            shards.append(Shard(k, "partial", frames, str(partial)))
        else:
            shards.append(Shard(k, "missing", 0, str(member)))
    return ShardSet(str(path), count, tuple(shards))


def shard_counts(path: Path) -> list[int]:
    """The shard counts N of every ``path.shard-K-of-N`` file or partial folder, ascending."""
    path = Path(path)
    counts = set()
    for member in path.parent.glob(f"{path.stem}.shard-*-of-*{path.suffix}*"):
        m = _SHARD.match(member.name)
        if m and m["stem"] == path.stem:
            counts.add(int(m["n"]))
    return sorted(counts)


def find_shard_sets(cache_dir: Path) -> list[ShardSet]:
    """Every set of shards under ``cache_dir`` (one per table and shard count)."""
    found = set()
    for member in Path(cache_dir).rglob("*.shard-*-of-*.h5*"):
        m = _SHARD.match(member.name)
        if m:
            found.add((member.parent / f"{m['stem']}{m['suffix']}", int(m["n"])))
    return [shard_set(path, n) for path, n in sorted(found)]


def keys_in_other_shards(path: Path, shard: int, count: int) -> set[str]:
    """The frame keys the other shards of ``path``'s set hold (finished files and partial chunks).

    A sharded ``propose`` of a split that overlaps one proposed before (GraspNet's
    train inside 10i) skips these, as an unsharded run skips the frames its file
    has. Sibling tasks of one array write only their own block's frames, so what
    they add meanwhile never concerns this shard.
    """
    keys: set[str] = set()
    for k in range(count):
        if k == shard:
            continue
        # a file moved while read (its writer reopened it) is missed: at worst a frame is segmented twice
        for source in _files_of(shard_path(Path(path), k, count)):
            keys.update(_keys(source))
    return keys
