"""``episodes-<split>[-f<fold>]-<k>shot-s<seed>.h5``: sampled episodes with the classifier's choice.

Schema ``sgcli.episodes/1``. attrs: ``schema``, ``dataset``, ``camera``,
``split``, ``fold`` (-1 = none), ``shots``, ``seed``, ``support_mode``,
``min_area``, ``segmentator``, ``embedder``, ``threshold`` (NaN = single-best
mode), ``candidates_hash``, ``embeddings_hash``, ``config`` (JSON),
``version``, ``sources`` (digest of the candidates' content fingerprints of
every frame the episodes name, ``sgcli.store.sources``; checked by the
stages that read the episodes with the candidates). Datasets, one row per episode:

| name | shape | meaning |
|---|---|---|
| ``query`` | (n,) str | query frame key |
| ``class_id`` | (n,) int32 | target class |
| ``support_keys`` | (n, k) str | ``frame_key#instance_id`` of each support |
| ``n_candidates`` | (n,) int32 | candidates the query has |
| ``chosen_row`` | (n,) int64 | chosen candidate, row of the candidates file (-1 = none) |
| ``similarity`` | (n,) float32 | its cosine similarity to the prototype |
| ``top_rows`` | (n, 5) int64 | the five best candidate rows, -1 padded |
| ``top_similarity`` | (n, 5) float32 | their similarities, NaN padded |
| ``above/start`` | (n+1,) int64 | multi-instance: rows of episode i are ``above/rows[start[i]:start[i+1]]`` |
| ``above/rows`` | (m,) int64 | candidate rows with similarity >= threshold, best first |
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from pathlib import Path

import h5py
import numpy as np

from sgcli import __version__
from sgcli.errors import SgcliError
from sgcli.store.atomic import atomic_h5
from sgcli.store.config_hash import canonical_json
from sgcli.store.ragged import ELSEWHERE, TEXT, RaggedTable
from sgcli.store.sources import sources_digest
from sgcli.structures.episodes import Episode, EpisodeResults
from sgcli.structures.supports import SupportRef

SCHEMA = "sgcli.episodes/1"


def episodes_name(split: str, fold: int | None, shots: int, seed: int, support_mode: str | None = None) -> str:
    fold_part = "" if fold is None else f"-f{fold}"
    mode_part = "" if support_mode in (None, "other-image") else f"-{support_mode}"
    return f"episodes-{split}{fold_part}-{shots}shot-s{seed}{mode_part}.h5"


def episodes_file_bytes(n: int, shots: int, top_k: int) -> int:
    """About how many bytes an episodes file of ``n`` episodes takes: 64 a name, 16 a ranked row."""
    return n * (64 * (shots + 2) + 16 * top_k)


def check_episodes_fit(path: Path, n: int, shots: int, top_k: int) -> None:
    """Refuse at once a request for more episodes than the disk holds (``-n 99999999999999``
    would otherwise draw episodes for hours before the file is refused)."""
    import shutil

    needed = episodes_file_bytes(n, shots, top_k)
    folder = Path(path).parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    free = shutil.disk_usage(folder).free
    if needed > free:
        raise SgcliError(
            f"-n {n}: the episodes file {Path(path).name} would need about {needed / 2**30:,.1f} GiB, "
            f"{free / 2**30:,.1f} GiB free on the disk of {folder}; ask for fewer episodes"
        )


def write_episode_chunks(
    path: Path, n: int, shots: int, top_k: int, chunks: Iterable[EpisodeResults], attrs: Callable[[], dict]
) -> Path:
    """Write ``n`` episodes that come as consecutive chunks (each an ``EpisodeResults`` of its own
    episodes, ``above_start`` from 0), holding one chunk at a time; ``attrs()`` is asked once the
    last chunk is written (what it records, like ``sources``, may depend on every episode).

    The datasets hold what one ``EpisodeResults`` of all the episodes would give; only
    ``above/rows``, whose length is known at the end, is stored in resizable HDF5 chunks.
    """
    # on disk (a long run's episodes do not fit in memory)
    with atomic_h5(path, disk_bytes=episodes_file_bytes(n, shots, top_k)) as f:
        query = f.create_dataset("query", (n,), dtype=TEXT)
        class_id = f.create_dataset("class_id", (n,), np.int32)
        support_keys = f.create_dataset("support_keys", (n, shots), dtype=TEXT)
        columns = {
            "n_candidates": f.create_dataset("n_candidates", (n,), np.int32),
            "chosen_row": f.create_dataset("chosen_row", (n,), np.int64),
            "similarity": f.create_dataset("similarity", (n,), np.float32),
            "top_rows": f.create_dataset("top_rows", (n, top_k), np.int64),
            "top_similarity": f.create_dataset("top_similarity", (n, top_k), np.float32),
        }
        above_start = f.create_dataset("above/start", (n + 1,), np.int64)
        above_rows = f.create_dataset("above/rows", (0,), np.int64, maxshape=(None,), chunks=(1 << 16,))
        done = above = 0
        for chunk in chunks:
            rows = slice(done, done + len(chunk.episodes))
            query[rows] = np.array([e.query for e in chunk.episodes], dtype=object)
            class_id[rows] = np.array([e.class_id for e in chunk.episodes], np.int32)
            support_keys[rows] = np.array(
                [[str(s) for s in e.supports] for e in chunk.episodes], dtype=object
            ).reshape(len(chunk.episodes), shots)
            for name, dataset in columns.items():
                dataset[rows] = getattr(chunk, name)
            above_start[done : rows.stop + 1] = above + np.asarray(chunk.above_start, np.int64)
            new_rows = np.asarray(chunk.above_rows, np.int64)
            if len(new_rows):
                above_rows.resize((above + len(new_rows),))
                above_rows[above:] = new_rows
            done, above = rows.stop, above + len(new_rows)
        if done != n:
            raise ValueError(f"{path}: {done} episodes written, {n} announced")
        for key, value in attrs().items():
            f.attrs[key] = value
        f.attrs["schema"] = SCHEMA
        f.attrs["version"] = __version__
    return path


def read_episodes(path: Path) -> EpisodeResults:
    path = Path(path)
    if not path.is_file():
        raise SgcliError(
            f"{path}: no episodes file; `sgcli score` writes it: run it first for this split, shots and seed, "
            f"or, {ELSEWHERE}"
        )
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("schema") != SCHEMA:
                raise SgcliError(f"{path}: not an sgcli episodes file (schema {f.attrs.get('schema')!r})")
            attrs = dict(f.attrs)
            queries = [q.decode() if isinstance(q, bytes) else q for q in f["query"][:]]
            classes = f["class_id"][:]
            supports = [[s.decode() if isinstance(s, bytes) else s for s in row] for row in f["support_keys"][:]]
            arrays = {n: f[n][:] for n in ("n_candidates", "chosen_row", "similarity", "top_rows", "top_similarity")}
            above_start, above_rows = f["above/start"][:], f["above/rows"][:]
    except OSError as exc:
        raise SgcliError(f"{path}: not a readable HDF5 file ({exc}); rerun `sgcli score`") from None
    episodes = [
        Episode(q, int(c), tuple(SupportRef.parse(s) for s in row))
        for q, c, row in zip(queries, classes, supports)
    ]
    return EpisodeResults(episodes, above_start=above_start, above_rows=above_rows, attrs=attrs, **arrays)


def episodes_frames(episodes) -> set[str]:
    """Every frame an episode list names: queries and support frames."""
    return {e.query for e in episodes} | {s.key for e in episodes for s in e.supports}


def episodes_sources(episodes, candidates: RaggedTable) -> str:
    """What episodes were scored from: the candidates' content fingerprints of their frames
    (``sgcli.store.sources``; '' where the candidates file records none). Stored as ``sources``."""
    return frames_sources(episodes_frames(episodes), candidates)


def frames_sources(frames: set[str], candidates: RaggedTable) -> str:
    """:func:`episodes_sources` from the frames the episodes name (gathered chunk by chunk)."""
    return sources_digest(frames, candidates.content_of)


def check_episodes_sources(path: Path, results: EpisodeResults, candidates: RaggedTable) -> None:
    """Refuse episodes scored from other candidates of their frames than the file now holds."""
    stored = str(results.attrs.get("sources", ""))
    if not stored:
        return  # scored before episodes recorded their sources
    if episodes_sources(results.episodes, candidates) != stored:
        raise SgcliError(
            f"{path}: scored from other candidates than {candidates.files[0]} now holds (its frames "
            "were segmented again since); rerun `sgcli score` with --force"
        )


def check_episodes_request(path: Path, results: EpisodeResults, key, split_definition: dict | None) -> None:
    """Refuse an episodes file that does not hold what the request reads from it.

    Its name says which episodes it should hold, but a file can be copied over another or its
    split redefined since ``score`` wrote it: the file's own ``split``, ``fold``, ``shots`` and
    ``seed`` must be the request's (``key``, an ``EpisodesKey``), and the split's definition
    recorded when it was scored (``Dataset.split_definition``) must be the current one
    (``split_definition``; files written before it was recorded are not checked).
    """
    attrs = results.attrs
    fold = int(attrs.get("fold", -1))
    stored = {
        "split": str(attrs.get("split", "")),
        "fold": None if fold < 0 else fold,
        "shots": int(attrs.get("shots", -1)),
        "seed": int(attrs.get("seed", -1)),
    }
    wanted = {"split": key.split, "fold": key.fold, "shots": key.shots, "seed": key.seed}
    differ = [f"{name} {stored[name]!r} (asked: {wanted[name]!r})" for name in wanted if stored[name] != wanted[name]]
    if differ:
        raise SgcliError(
            f"{path}: holds the episodes of {', '.join(differ)}: a copied or renamed file; delete it "
            f"and rerun `sgcli score --split {key.split}` for these episodes"
        )
    recorded = str(attrs.get("split_definition", ""))
    if not recorded or split_definition is None:
        return
    before = json.loads(recorded)
    if before != split_definition:
        changed = [
            f"{name} {before.get(name)!r} -> {split_definition.get(name)!r}"
            for name in ("scenes", "classes", "frames", "frames_sha256")
            if before.get(name) != split_definition.get(name)
        ]
        raise SgcliError(
            f"{path}: scored when split {key.split!r} was defined otherwise ({'; '.join(changed[:2])}): the "
            f"split file changed since; rerun `sgcli score --split {key.split}`"
        )


def config_json(config: dict) -> str:
    return canonical_json(config)


def attrs_config(results: EpisodeResults) -> dict:
    return json.loads(results.attrs.get("config", "{}"))
