"""Listing and verifying cache files (``sgcli cache ls`` / ``sgcli cache verify``)."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import h5py
import numpy as np

from sgcli.errors import SgcliError
from sgcli.store.sources import (
    CONTENT_COLUMN,
    ROOT_ATTR,
    STAT_COLUMN,
    FrameSources,
    changed_message,
)
from sgcli.structures import rle as rle_utils


@dataclass
class CacheEntry:
    """One cache file as ``sgcli cache ls`` shows it."""

    path: str
    schema: str
    dataset: str
    producer: str  # segmentator / embedder that wrote it
    config_hash: str
    frames: int
    rows: int
    complete: bool
    bytes: int
    config: dict

    def to_json(self) -> dict:
        return asdict(self)


def _entry(path: Path) -> CacheEntry | None:
    try:
        with h5py.File(path, "r") as f:
            attrs = f.attrs
            start = f["frames/start"] if "frames/start" in f else None
            frames = len(start) - 1 if start is not None else len(f["frames/key"]) if "frames/key" in f else 0
            rows = int(start[-1]) if start is not None and len(start) else 0
            return CacheEntry(
                path=str(path),
                schema=str(attrs.get("schema", "")),
                dataset=str(attrs.get("dataset", "")),
                producer=str(attrs.get("segmentator", attrs.get("embedder", ""))),
                config_hash=str(attrs.get("config_hash", "")),
                frames=frames,
                rows=rows,
                complete=bool(attrs.get("complete", not path.name.endswith(".partial"))),
                bytes=path.stat().st_size,
                config=json.loads(attrs.get("config", "{}")),
            )
    except OSError:
        return None  # open by a writer, or not HDF5


def list_caches(cache_dir: Path) -> list[CacheEntry]:
    """Every sgcli HDF5 file under ``cache_dir`` (finished and partial)."""
    cache_dir = Path(cache_dir)
    if not cache_dir.is_dir():
        raise SgcliError(f"{cache_dir}: no such cache folder; pass --cache or set SGCLI_CACHE")
    paths = sorted(p for p in cache_dir.rglob("*") if p.suffix == ".h5" or p.name.endswith(".h5.partial"))
    entries = [_entry(p) for p in paths]
    return [e for e in entries if e is not None]


def candidate_attrs(path: Path) -> dict:
    """A cache file's attrs ({} when it does not open: :func:`verify_candidates` says why)."""
    try:
        with h5py.File(path, "r") as f:
            return dict(f.attrs)
    except OSError:
        return {}


def verify_candidates(path: Path, sources: FrameSources | None = None) -> list[str]:
    """Problems found in a candidates file (empty = it is sound).

    Checks the schema, that the ragged offsets are consistent, that every
    frame appears once, that every RLE decodes to its frame's size with the
    stored area and box, the heatmap shape, and with ``sources`` (the dataset
    the file records, ``sgcli.store.sources``) that no frame's files changed
    since it was segmented.
    """
    problems: list[str] = []
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise SgcliError(f"{path}: not a readable HDF5 file ({exc}); delete it and rerun the stage") from None
    with f:
        if not str(f.attrs.get("schema", "")).startswith("sgcli.candidates/"):
            return [f"schema is {f.attrs.get('schema')!r}, not a candidates file"]
        missing = [n for n in ("frames/key", "frames/start", "frames/height", "frames/width", "frames/n_raw",
                               "frames/plane_rle", "masks/rle", "masks/bbox", "masks/area", "masks/score",
                               "masks/stability", "masks/point", "heatmaps") if n not in f]  # fmt: skip
        if missing or "heatmap_shape" not in f.attrs:
            return [f"lacks {', '.join(missing) or 'the heatmap_shape attr'}: delete it and rerun `sgcli propose`"]
        if not f.attrs.get("complete", False):
            problems.append("not complete: the run that writes it has not finished")
        start = f["frames/start"][:]
        n_frames, n_rows = len(start) - 1, int(start[-1])
        if start[0] != 0 or np.any(np.diff(start) < 0):
            problems.append("frames/start is not a non-decreasing offset table from 0")
        for name in ("frames/key", "frames/height", "frames/width", "frames/n_raw", "frames/plane_rle"):
            if len(f[name]) != n_frames:
                problems.append(f"{name} has {len(f[name])} entries for {n_frames} frames")
        for name in (STAT_COLUMN, CONTENT_COLUMN):
            if name in f and len(f[name]) != n_frames:
                problems.append(f"{name} has {len(f[name])} entries for {n_frames} frames")
        for name in ("masks/rle", "masks/bbox", "masks/area", "masks/score", "masks/stability", "masks/point", "heatmaps"):
            if len(f[name]) != n_rows:
                problems.append(f"{name} has {len(f[name])} rows for {n_rows} candidates")
        if problems:
            return problems
        names = [k.decode() if isinstance(k, bytes) else k for k in f["frames/key"][:]]
        repeated = sorted({k for k in names if names.count(k) > 1}) if len(set(names)) != len(names) else []
        if repeated:
            problems.append(
                f"{len(repeated)} frame(s) appear more than once ({', '.join(repeated[:3])}): frames were "
                "lost when the cache was joined; rerun `sgcli propose` with --force"
            )
        if sources is not None and STAT_COLUMN in f and CONTENT_COLUMN in f and not repeated:
            changed = sources.changed(names, f[STAT_COLUMN][:], f[CONTENT_COLUMN][:])
            if changed:
                problems.append(
                    changed_message(path, changed, str(f.attrs.get(ROOT_ATTR, "")), sources.root,
                                    "rerun `sgcli propose` with --force")  # fmt: skip
                )
        elif STAT_COLUMN not in f:
            pass  # written before fingerprints: nothing to compare
        expected_shape = tuple(int(v) for v in f.attrs["heatmap_shape"])
        if f["heatmaps"].shape[1:] != expected_shape:
            problems.append(f"heatmaps of shape {f['heatmaps'].shape[1:]}, attrs say {expected_shape}")
        heights, widths, keys = f["frames/height"][:], f["frames/width"][:], f["frames/key"][:]
        counts, areas, boxes = f["masks/rle"][:], f["masks/area"][:], f["masks/bbox"][:]
        for i in range(n_frames):
            size = [int(heights[i]), int(widths[i])]
            rows = range(int(start[i]), int(start[i + 1]))
            rles = [{"size": size, "counts": bytes(counts[r])} for r in rows]
            if not rles:
                continue
            try:
                got_area = rle_utils.area(rles)
                got_box = rle_utils.bbox(rles)
            except Exception:  # pycocotools raises bare exceptions on corrupt counts
                problems.append(f"frame {keys[i]!r}: an RLE does not decode")
                continue
            if not np.array_equal(got_area, areas[rows.start : rows.stop]):
                problems.append(f"frame {keys[i]!r}: stored areas differ from the masks")
            if not np.allclose(got_box, boxes[rows.start : rows.stop]):
                problems.append(f"frame {keys[i]!r}: stored boxes differ from the masks")
    return problems
