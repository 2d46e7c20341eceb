"""The instance index: class, area and grasp count of every labelled instance.

The episode sampler and ``sgcli data info`` need, for every frame of a split,
which classes it shows and how large they are. That means reading every label
image once (48,640 for GraspNet-1B's Kinect frames), so the result is cached
in ``<cache>/index/<dataset>[-<camera>][+<labels>].h5`` and extended with the
frames a later call adds. The reader's :meth:`~sgcli.datasets.base.Dataset.labels_config`
(OCID's grasp assignment) changes the grasp counts, so it names the file
(``CacheLayout.index``, left out at the reader's default) and is kept in the
attrs: a file written under other labels settings, or before they were
recorded, is rebuilt rather than mixed. Frames are kept sorted by key, so the file does not depend on
the order in which frames were indexed.

Layout: attrs ``schema``, ``dataset``, ``root``, ``labels`` (JSON of
``labels_config``); ``frames/key``,
``frames/scene`` (vlen str), ``frames/height``, ``frames/width`` (pixels),
``frames/start`` (row offsets, n_frames + 1: the instances of frame i are rows
start[i]:start[i+1]); ``instances/{instance_id, class_id, area, n_grasps}``;
``frames/source_stat`` and ``frames/source_content`` (``sgcli.store.sources``: the
stat and content fingerprints of each frame's label files; a frame whose files
changed since is read again).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from sgcli.datasets.base import LABEL_FILES, Dataset, FrameLabels, FrameRef, InstanceInfo
from sgcli.errors import SgcliError
from sgcli.store.atomic import atomic_h5
from sgcli.store.layout import CacheLayout
from sgcli.store.sources import CONTENT_COLUMN, DIGEST_BYTES, STAT_COLUMN, FrameSources
from sgcli.structures.progress import Progress

SCHEMA = "sgcli.index/1"
_COLUMNS = ("instance_id", "class_id", "area", "n_grasps")


@dataclass(frozen=True)
class IndexedFrame:
    """A frame of the index: its scene and labelled instances."""

    scene: str
    labels: FrameLabels


@dataclass
class InstanceIndex:
    """Instances of a set of frames, as flat arrays.

    Attributes:
        keys: (F,) frame keys, sorted.
        scenes: (F,) scene of each frame.
        pixels: (F,) int, height * width of each frame.
        frame_row: (R,) int, index into ``keys`` of each instance row.
        instance_id, class_id, area, n_grasps: (R,) int arrays; area in pixels.
    """

    keys: list[str]
    scenes: list[str]
    pixels: np.ndarray
    frame_row: np.ndarray
    instance_id: np.ndarray
    class_id: np.ndarray
    area: np.ndarray
    n_grasps: np.ndarray

    @classmethod
    def from_frames(cls, frames: dict[str, IndexedFrame]) -> InstanceIndex:
        keys = sorted(frames)
        rows = [(f, info) for f, key in enumerate(keys) for info in frames[key].labels.instances]
        return cls(
            keys=keys,
            scenes=[frames[k].scene for k in keys],
            pixels=np.array(
                [frames[k].labels.height * frames[k].labels.width for k in keys], np.int64
            ),
            frame_row=np.array([f for f, _ in rows], dtype=np.int64),
            instance_id=np.array([i.instance_id for _, i in rows], dtype=np.int32),
            class_id=np.array([i.class_id for _, i in rows], dtype=np.int32),
            area=np.array([i.area for _, i in rows], dtype=np.int64),
            n_grasps=np.array([i.n_grasps for _, i in rows], dtype=np.int64),
        )

    def instances_of(self) -> list[list[InstanceInfo]]:
        """The instances of each frame, aligned with ``keys``."""
        out: list[list[InstanceInfo]] = [[] for _ in self.keys]
        for f, i, c, a, g in zip(
            self.frame_row, self.instance_id, self.class_id, self.area, self.n_grasps
        ):
            out[f].append(InstanceInfo(int(i), int(c), int(a), int(g)))
        return out


def _labels_attr(dataset: Dataset) -> str:
    return json.dumps(dataset.labels_config(), sort_keys=True)


_DATASETS = ("frames/key", "frames/scene", "frames/height", "frames/width", "frames/start") + tuple(
    f"instances/{name}" for name in _COLUMNS
)


def _read(path: Path, root: str, labels: str = "{}", sources: FrameSources | None = None) -> dict[str, IndexedFrame]:
    """Frames of a cached index; none if it is missing or was built under other labels
    settings (an index without the ``labels`` attr counts as ``{}``) or, written before
    fingerprints, for another root; and not those whose label files changed since (their
    stat fingerprint differs: they are read again).

    Raises:
        SgcliError: the file is not a readable index (it names the file: delete it, it is rebuilt).
    """
    if not path.is_file():
        return {}
    fix = "delete it (the index is rebuilt from the labels)"
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("schema") != SCHEMA:
                raise SgcliError(f"{path}: not an sgcli index file (schema {f.attrs.get('schema')!r}); {fix}")
            # With fingerprints the frames' files decide (a moved or copied root keeps its index);
            # an index written before them is only trusted for the root it was built from.
            if f.attrs.get("labels", "{}") != labels or (STAT_COLUMN not in f and f.attrs.get("root") != root):
                return {}
            missing = [name for name in _DATASETS if name not in f]
            if missing:
                raise SgcliError(f"{path}: an index file without {', '.join(missing[:3])}; {fix}")
            keys = [k.decode() for k in f["frames/key"][:]]
            scenes = [s.decode() for s in f["frames/scene"][:]]
            heights, widths, start = f["frames/height"][:], f["frames/width"][:], f["frames/start"][:]
            cols = [f[f"instances/{name}"][:].tolist() for name in _COLUMNS]
            stat = f[STAT_COLUMN][:] if STAT_COLUMN in f else None
            content = f[CONTENT_COLUMN][:] if CONTENT_COLUMN in f else None
    except OSError as exc:
        raise SgcliError(f"{path}: not a readable HDF5 file ({exc}); {fix}") from None
    if len(start) != len(keys) + 1 or len({len(c) for c in cols}) > 1 or (len(start) and start[-1] != len(cols[0])):
        raise SgcliError(f"{path}: its frame offsets do not match its instances; {fix}")
    rows = [InstanceInfo(*values) for values in zip(*cols)]
    fresh = range(len(keys))
    if stat is not None and sources is not None:
        # the stat digest first; where it differs (a copy, or a file replaced with its
        # modification time kept) the contents decide, in indexes that record them
        fresh = [
            i for i, key in enumerate(keys)
            if bytes(stat[i]) == sources.stat(key) or (content is not None and bytes(content[i]) == sources.content(key))
        ]  # fmt: skip
    return {
        keys[i]: IndexedFrame(
            scenes[i],
            FrameLabels(int(heights[i]), int(widths[i]), tuple(rows[start[i] : start[i + 1]])),
        )
        for i in fresh
    }


def _write(path: Path, dataset: Dataset, frames: dict[str, IndexedFrame]) -> None:
    index = InstanceIndex.from_frames(frames)
    counts = np.bincount(index.frame_row, minlength=len(index.keys))
    start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    text = h5py.string_dtype()
    with atomic_h5(path) as f:
        f.attrs["schema"] = SCHEMA
        f.attrs["dataset"] = dataset.name
        f.attrs["root"] = str(dataset.root.resolve())
        f.attrs["labels"] = _labels_attr(dataset)
        f.create_dataset("frames/key", data=np.array(index.keys, dtype=object), dtype=text)
        f.create_dataset("frames/scene", data=np.array(index.scenes, dtype=object), dtype=text)
        f.create_dataset(
            "frames/height", data=[frames[k].labels.height for k in index.keys], dtype=np.int32
        )
        f.create_dataset(
            "frames/width", data=[frames[k].labels.width for k in index.keys], dtype=np.int32
        )
        f.create_dataset("frames/start", data=start)
        stat = [np.frombuffer(dataset.sources(LABEL_FILES).stat(k), np.uint8) for k in index.keys]
        f.create_dataset(STAT_COLUMN, data=np.asarray(stat, np.uint8).reshape(len(index.keys), DIGEST_BYTES))
        content = [np.frombuffer(dataset.sources(LABEL_FILES).content(k), np.uint8) for k in index.keys]
        f.create_dataset(CONTENT_COLUMN, data=np.asarray(content, np.uint8).reshape(len(index.keys), DIGEST_BYTES))
        for name in _COLUMNS:
            f.create_dataset(f"instances/{name}", data=getattr(index, name))


def build_index(
    dataset: Dataset,
    refs: Sequence[FrameRef],
    cache_dir: Path | None,
    progress: Progress | None = None,
    workers: int = 4,
) -> InstanceIndex:
    """The instance index of ``refs``, reading only frames not cached yet.

    Label images are decoded in a thread pool (OpenCV releases the GIL). With
    ``cache_dir`` None nothing is cached.
    """
    path = CacheLayout.of(cache_dir, dataset).index() if cache_dir is not None else None
    frames = (
        _read(path, str(dataset.root.resolve()), _labels_attr(dataset), dataset.sources(LABEL_FILES))
        if path is not None
        else {}
    )
    missing = [r for r in refs if r.key not in frames]
    if missing:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            labels = pool.map(lambda r: dataset.read_instances(r.key), missing)
            for done, (ref, frame_labels) in enumerate(zip(missing, labels), start=1):
                frames[ref.key] = IndexedFrame(ref.scene, frame_labels)
                if progress is not None:
                    progress(done, len(missing))
        if path is not None:
            _write(path, dataset, frames)
    return InstanceIndex.from_frames({r.key: frames[r.key] for r in refs})
