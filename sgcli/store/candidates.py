"""``candidates.h5``: the candidate masks of every frame, as one ragged table.

Schema ``sgcli.candidates/1``:

- attrs: ``schema``, ``dataset``, ``camera``, ``segmentator``, ``config`` (JSON
  of every setting that changes the output), ``config_hash``, ``version``,
  ``complete``, ``heatmap_shape`` ([h, w], long side 256);
- per frame: ``frames/key``, ``frames/height``, ``frames/width``,
  ``frames/start`` (rows of frame i are start[i]:start[i+1]),
  ``frames/n_raw`` (proposals before the filter), ``frames/plane_rle`` (the
  hole-filled support-plane region as COCO compressed RLE counts; empty when
  the filter is off);
- per candidate row: ``masks/rle`` (COCO compressed RLE counts, vlen bytes;
  the size is the frame's), ``masks/bbox`` (x, y, w, h float32 pixels),
  ``masks/area`` (pixels), ``masks/score``, ``masks/stability``,
  ``masks/point`` (x, y prompt point, NaN where none); ``heatmaps`` (n, h, w)
  uint8 quantised probabilities (255 = 1.0), one row per chunk, gzip;
- what it was computed from (``sgcli.store.sources``): attr ``source_root``,
  ``frames/source_stat`` and ``frames/source_content`` (16 bytes per frame;
  absent in files written before them).

Heatmaps of frames whose size gives another heatmap shape than the first
frame's are resized to the file's ``heatmap_shape`` (datasets have one frame
size, so this only matters for mixed inputs).
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from sgcli import __version__
from sgcli.errors import SgcliError
from sgcli.store.config_hash import canonical_json, config_hash
from sgcli.store.ragged import BYTES, Column, RaggedTable, RaggedWriter, table_files
from sgcli.store.sources import FrameSources
from sgcli.structures.proposals import Proposals

SCHEMA = "sgcli.candidates/1"


def candidate_columns(heatmap_shape: tuple[int, int]) -> list[Column]:
    return [
        Column("frames/height", np.int32, per_frame=True),
        Column("frames/width", np.int32, per_frame=True),
        Column("frames/n_raw", np.int32, per_frame=True),
        Column("frames/plane_rle", BYTES, per_frame=True),
        Column("masks/rle", BYTES),
        Column("masks/bbox", np.float32, (4,)),
        Column("masks/area", np.int64),
        Column("masks/score", np.float32),
        Column("masks/stability", np.float32),
        Column("masks/point", np.float32, (2,)),
        Column("heatmaps", np.uint8, tuple(heatmap_shape), compress=True),
    ]


class CandidateWriter:
    """Writes filtered proposals frame by frame (resumable, see ``sgcli.store.ragged``)."""

    def __init__(
        self,
        path: Path,
        dataset: str,
        camera: str | None,
        segmentator: str,
        config: dict,
        heatmap_shape: tuple[int, int],
        force: bool = False,
        sources: FrameSources | None = None,
    ) -> None:
        self.heatmap_shape = tuple(int(v) for v in heatmap_shape)
        attrs = {
            "schema": SCHEMA,
            "dataset": dataset,
            "camera": camera or "",
            "segmentator": segmentator,
            "config": canonical_json(config),
            "config_hash": config_hash(config),
            "version": __version__,
            "heatmap_shape": np.asarray(self.heatmap_shape, np.int32),
        }
        self.table = RaggedWriter(path, candidate_columns(self.heatmap_shape), attrs, force, sources=sources)

    def done_keys(self) -> list[str]:
        return self.table.done_keys()

    def append(self, key: str, proposals: Proposals, n_raw: int, plane_rle: dict | None) -> None:
        n = len(proposals)
        heatmaps = proposals.heatmaps
        if heatmaps is None:
            heatmaps = np.zeros((n, *self.heatmap_shape), np.uint8)
        elif heatmaps.shape[1:] != self.heatmap_shape:
            h, w = self.heatmap_shape
            heatmaps = (
                np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR) for m in heatmaps])
                if n
                else heatmaps.reshape(0, h, w)
            )
        self.table.append(
            key,
            {
                "frames/height": proposals.height,
                "frames/width": proposals.width,
                "frames/n_raw": n_raw,
                "frames/plane_rle": np.frombuffer(
                    plane_rle["counts"] if plane_rle else b"", np.uint8
                ),
            },
            {
                "masks/rle": [r["counts"] for r in proposals.rles],
                "masks/bbox": proposals.boxes,
                "masks/area": proposals.areas,
                "masks/score": proposals.scores,
                "masks/stability": proposals.stability,
                "masks/point": proposals.points,
                "heatmaps": heatmaps,
            },
            n,
        )

    def finish(self) -> Path:
        return self.table.finish()

    def close(self, flush: bool = True) -> None:
        self.table.close(flush)


class CandidateStore:
    """Reads a candidates file, or its set of shards, as one table."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        required = tuple(c.name for c in candidate_columns((1, 1)))
        self.table = RaggedTable(table_files(self.path, "sgcli propose"), SCHEMA, required)
        self.attrs = self.table.attrs
        self.config = json.loads(self.attrs.get("config", "{}"))
        self.keys = self.table.keys

    @property
    def complete(self) -> bool:
        return self.table.complete

    @property
    def n_candidates(self) -> int:
        return self.table.n_rows

    def rows_of(self, key: str) -> slice:
        return self.table.rows_of(key)

    def frame_size(self, key: str) -> tuple[int, int]:
        return int(self.table.read("frames/height", frame=key)), int(
            self.table.read("frames/width", frame=key)
        )

    def rles(self, key: str) -> list[dict]:
        """COCO RLEs of a frame's candidates."""
        size = list(self.frame_size(key))
        counts = self.table.read("masks/rle", self.rows_of(key))
        return [{"size": size, "counts": bytes(c)} for c in counts]

    def plane_rle(self, key: str) -> dict | None:
        counts = bytes(self.table.read("frames/plane_rle", frame=key))
        return {"size": list(self.frame_size(key)), "counts": counts} if counts else None

    def read(self, name: str, key: str | None = None) -> np.ndarray:
        """A per-row dataset (``masks/score``, ``heatmaps`` ...) of one frame, or of all frames."""
        return self.table.read(name, None if key is None else self.rows_of(key))

    def close(self) -> None:
        self.table.close()

    def __enter__(self) -> CandidateStore:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_candidates(
    path: Path, sources: FrameSources | None = None, keys: list[str] | None = None
) -> CandidateStore:
    """A complete candidates file (or shard set), for the stages after ``propose``.

    Args:
        sources: the dataset's frames: refuse when a frame of ``keys`` (the
            frames the caller uses that the file holds; None: all) was
            segmented from files that changed since.
    """
    try:
        store = CandidateStore(path)
    except SgcliError as exc:
        raise SgcliError(f"{exc}; `sgcli propose` writes it") from None
    if not store.complete:
        store.close()
        raise SgcliError(f"{path}: incomplete candidates file; rerun `sgcli propose` to finish it")
    if sources is not None:
        used = store.keys if keys is None else [k for k in keys if k in store.table.position]
        try:
            store.table.check_sources(used, sources, "rerun `sgcli propose` with --force")
        except BaseException:
            store.close()
            raise
    return store
