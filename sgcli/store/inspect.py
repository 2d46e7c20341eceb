"""Listing and verifying cache files (``sgcli cache ls`` / ``sgcli cache verify``).

:func:`verify_cache` checks any HDF5 cache file by its ``schema`` attr (candidates, candidate and
support embeddings, episodes, the instance index) and a results JSON of ``evaluate``, and says
which stage rewrites the file: the advice fits the file (a heads checkpoint is checked by the
CLI through ``sgcli.grasp.checkpoint``, which this package may not import).
"""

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
            if start is None and "query" in f:  # an episodes file: one row per episode
                rows = len(f["query"])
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


@dataclass
class CacheCheck:
    """What :func:`verify_cache` found in one file."""

    kind: str  # "candidates", "candidate embeddings", ...
    problems: list[str]
    advice: str  # what to do when there are problems: the stage that rewrites this file
    summary: str  # what the file holds, for the "ok" line

    @property
    def ok(self) -> bool:
        return not self.problems


#: schema prefix -> (kind, the advice when the file has problems)
KINDS = {
    "sgcli.candidates/": ("candidates", "delete it and rerun `sgcli propose` (it writes the file again)"),
    "sgcli.embeddings/": ("candidate embeddings", "delete it and rerun `sgcli score` (it embeds the candidates again)"),
    "sgcli.supports/": ("support embeddings", "delete it and rerun `sgcli score` (it embeds the instances again)"),
    "sgcli.episodes/": ("episodes", "delete it and rerun `sgcli score` with this split, shots and seed"),
    "sgcli.index/": ("instance index", "delete it: the next command that reads the labels (e.g. `sgcli data info`) rebuilds it"),
}
RESULTS_ADVICE = "rerun `sgcli evaluate` (it writes the results again)"


def verify_cache(path: Path, sources: FrameSources | None = None) -> CacheCheck:
    """Check a cache file of any kind (an HDF5 cache by its schema, or a results JSON).

    ``sources``: the frames a candidates file records (``sgcli.store.sources``), to check that
    none changed since it was written.

    Raises:
        SgcliError: not a file sgcli writes (the message says what it takes).
    """
    path = Path(path)
    if path.suffix == ".json":
        return _verify_results(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise SgcliError(
            f"{path}: not a readable HDF5 file ({exc}); `sgcli cache verify` takes a cache .h5 file or a results .json"
        ) from None
    with f:
        schema = str(f.attrs.get("schema", ""))
    found = next((kinds for prefix, kinds in KINDS.items() if schema.startswith(prefix)), None)
    if found is None:
        raise SgcliError(f"{path}: schema {schema!r} is not one of sgcli's caches ({', '.join(k for k, _ in KINDS.values())})")
    kind, advice = found
    if kind == "candidates":
        problems = verify_candidates(path, sources)
    elif kind == "episodes":
        problems = _verify_episodes(path)
    else:
        problems = _verify_ragged(path, finite=("embedding",) if "embeddings" in kind else ())
    return CacheCheck(kind, problems, advice, _summary(path))


def _summary(path: Path) -> str:
    entry = _entry(path)
    if entry is None:
        return ""
    state = "complete" if entry.complete else "not complete"
    if entry.schema.startswith("sgcli.episodes/"):
        return f"{entry.rows} episodes, {state}"
    return f"{entry.frames} frames, {entry.rows} rows, {state}"


def _verify_ragged(path: Path, finite: tuple[str, ...] = ()) -> list[str]:
    """A ragged table (``sgcli.store.ragged``): the offsets, a length per frame or per row for
    every dataset, and finite values in the ``finite`` datasets."""
    problems: list[str] = []
    with h5py.File(path, "r") as f:
        if not f.attrs.get("complete", True):
            problems.append("not complete: the run that writes it has not finished")
        if "frames/start" not in f or "frames/key" not in f:
            return problems + ["no frames/start and frames/key offset table"]
        start = f["frames/start"][:]
        n_frames = len(f["frames/key"])
        if len(start) != n_frames + 1:
            return problems + [f"frames/start has {len(start)} offsets for {n_frames} frames (expected {n_frames + 1})"]
        n_rows = int(start[-1]) if len(start) else 0
        if len(start) and (start[0] != 0 or np.any(np.diff(start) < 0)):
            problems.append("frames/start is not a non-decreasing offset table from 0")
        names: list[str] = []
        f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        for name in names:
            if name == "frames/start":
                continue
            expected, what = (n_frames, "frames") if name.startswith("frames/") else (n_rows, "rows")
            if len(f[name]) != expected:
                problems.append(f"{name} has {len(f[name])} entries for {expected} {what}")
        for name in finite:
            if name in f and len(f[name]) and not np.isfinite(f[name][:].astype(np.float32)).all():
                problems.append(f"{name} holds NaN or infinite values")
    return problems


def _verify_episodes(path: Path) -> list[str]:
    """One row per episode in every dataset, consistent multi-instance offsets, and chosen rows
    among the top rows."""
    problems: list[str] = []
    with h5py.File(path, "r") as f:
        if "query" not in f:
            return ["no query dataset"]
        n = len(f["query"])
        for name in ("class_id", "support_keys", "n_candidates", "chosen_row", "similarity", "top_rows", "top_similarity"):
            if name not in f:
                problems.append(f"no {name} dataset")
            elif len(f[name]) != n:
                problems.append(f"{name} has {len(f[name])} rows for {n} episodes")
        if "above/start" in f and "above/rows" in f:
            start = f["above/start"][:]
            if len(start) != n + 1 or (len(start) and (start[0] != 0 or np.any(np.diff(start) < 0))):
                problems.append("above/start is not an offset table of n + 1 entries from 0")
            elif int(start[-1]) != len(f["above/rows"]):
                problems.append(f"above/rows has {len(f['above/rows'])} rows, above/start says {int(start[-1])}")
        else:
            problems.append("no above/start and above/rows datasets")
        if problems:
            return problems
        chosen, top = f["chosen_row"][:], f["top_rows"][:]
        bad = [i for i in range(n) if chosen[i] >= 0 and top.shape[1] and chosen[i] != top[i, 0]]
        if bad:
            problems.append(f"{len(bad)} episode(s) whose chosen row is not their best row (first: {bad[0]})")
    return problems


def _verify_results(path: Path) -> CacheCheck:
    problems: list[str] = []
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        return CacheCheck("results", [f"not readable JSON ({exc})"], RESULTS_ADVICE, "")
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list) or "config" not in data:
        raise SgcliError(f"{path}: not a results file of `sgcli evaluate` (no config and runs)")
    for i, run in enumerate(data["runs"]):
        if not isinstance(run, dict):
            problems.append(f"run {i}: not an object")
            continue
        problems.extend(f"run {i}: {p}" for p in _run_problems(run, data["config"]))
        rows_file = run.get("episodes_file")
        if rows_file and not Path(rows_file).is_file():
            problems.append(f"run {i}: its per-episode file {rows_file} is missing")
        elif rows_file:
            lines = Path(rows_file).read_text().splitlines()
            if len(lines) != run.get("episodes"):
                problems.append(f"run {i}: {len(lines)} per-episode rows for {run.get('episodes')} episodes")
            unreadable = sum(not _json_object(line) for line in lines)
            if unreadable:
                problems.append(f"run {i}: {unreadable} per-episode row(s) of {rows_file} are not JSON objects")
    return CacheCheck("results", problems, RESULTS_ADVICE, f"{len(data['runs'])} runs")


#: the figures of a run of ``evaluate`` (shares in [0, 1], or null where not measured)
RUN_FIGURES = (
    "miou", "fb_iou", "ap", "ap50", "ar1", "a_sem", "a_sem_gr", "a_sem_rule", "a_sem_gr_rule", "a_sem_oracle",
    "a_sem_gr_oracle", "a_sem_rule_oracle", "a_sem_gr_rule_oracle", "a_sem_patch", "a_sem_patch_rule", "a_sem_patch_oracle", "present_precision", "present_recall",
)  # fmt: skip


def _run_problems(run: dict, config) -> list[str]:
    """What is wrong with one run of a results file: figures that are not shares, an episode
    count that is not a count, a split or shots that are not the configuration's."""
    problems = []
    for name in RUN_FIGURES:
        value = run.get(name)
        if value is not None and not (
            isinstance(value, int | float) and not isinstance(value, bool) and 0.0 <= value <= 1.0
        ):
            problems.append(f"{name} {value!r} is not a share in [0, 1]")
    episodes = run.get("episodes")
    if not (isinstance(episodes, int) and not isinstance(episodes, bool) and episodes >= 0):
        problems.append(f"episodes {episodes!r} is not a count")
    if isinstance(config, dict):
        if "split" in config and run.get("split") != config["split"]:
            problems.append(f"split {run.get('split')!r}, the configuration's is {config['split']!r}")
        if isinstance(config.get("shots"), list) and run.get("shots") not in config["shots"]:
            problems.append(f"shots {run.get('shots')!r}, not among the configuration's {config['shots']}")
    return problems


def _json_object(line: str) -> bool:
    try:
        return isinstance(json.loads(line), dict)
    except ValueError:
        return False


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
