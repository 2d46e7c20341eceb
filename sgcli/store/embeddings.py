"""Embedding caches: one feature per candidate row and one per ground-truth instance.

Two ragged tables (``sgcli.store.ragged``) written side by side by ``score``:

- ``embeddings-<embedder>.h5`` in the ``<segmentator>+<embedder>`` folder:
  ``frames/key``, ``frames/start`` and ``embedding`` (n, D) float16, unit L2
  norm; the rows of a frame are its candidates in the candidates file's order
  (row j of the frame = candidate row ``candidates.rows_of(key).start + j``).
- ``supports-<embedder>.h5``: per frame, ``instance_id``, ``embedding`` (unit,
  float16) and ``norm`` (float32, the raw feature's L2 norm) of every labelled
  instance, from its ground-truth mask (what a support contributes);
  independent of the segmentator. The norm is kept because PMF's prototype
  averages raw features (``sgcli.fewshot.ranking.prototype``).

Both record, per frame, the fingerprints of the frame's input files
(``sgcli.store.sources``), so embeddings of frames that changed since are
refused rather than mixed.

Embeddings depend only on the frame, never on the episode: every episode
set, shot count and seed reuses them (a matrix product per episode).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sgcli import __version__
from sgcli.store.config_hash import canonical_json, config_hash
from sgcli.store.ragged import Column, RaggedTable, RaggedWriter, table_files
from sgcli.store.sources import FrameSources

CANDIDATE_SCHEMA = "sgcli.embeddings/1"
SUPPORT_SCHEMA = "sgcli.supports/2"  # /2: the raw norm of each feature


def _attrs(schema: str, dataset: str, embedder: str, config: dict) -> dict:
    return {
        "schema": schema,
        "dataset": dataset,
        "embedder": embedder,
        "config": canonical_json(config),
        "config_hash": config_hash(config),
        "version": __version__,
    }


class EmbeddingWriter:
    """Writes candidate and support embeddings of each frame (resumable, both together)."""

    def __init__(
        self,
        candidate_path: Path,
        support_path: Path,
        dataset: str,
        embedder: str,
        dim: int,
        candidate_config: dict,
        support_config: dict,
        force: bool = False,
        sources: FrameSources | None = None,
        support_sources: FrameSources | None = None,
    ) -> None:
        self.candidates = RaggedWriter(
            candidate_path,
            [Column("embedding", np.float16, (dim,))],
            _attrs(CANDIDATE_SCHEMA, dataset, embedder, candidate_config),
            force,
            sources=sources,
        )
        try:
            self.supports = RaggedWriter(
                support_path,
                [
                    Column("instance_id", np.int32),
                    Column("embedding", np.float16, (dim,)),
                    Column("norm", np.float32),
                ],
                _attrs(SUPPORT_SCHEMA, dataset, embedder, support_config),
                force,
                sources=support_sources,
            )
        except BaseException:
            self.candidates.close()
            raise

    def done(self) -> tuple[set[str], set[str]]:
        """Frames whose candidate embeddings, and whose support embeddings, are written."""
        return set(self.candidates.done_keys()), set(self.supports.done_keys())

    def append_candidates(self, key: str, features: np.ndarray) -> None:
        """(n, D) features of a frame's candidates, in the candidates file's row order."""
        self.candidates.append(key, {}, {"embedding": np.asarray(features, np.float16)}, len(features))

    def append_supports(self, key: str, instance_ids, raw_features: np.ndarray) -> None:
        """(m, D) raw features of a frame's labelled instances (stored as unit feature + norm)."""
        raw = np.asarray(raw_features, np.float32).reshape(len(instance_ids), -1)
        norms = np.linalg.norm(raw, axis=1)
        self.supports.append(
            key,
            {},
            {
                "instance_id": np.asarray(instance_ids, np.int32),
                "embedding": (raw / np.maximum(norms, 1e-12)[:, None]).astype(np.float16),
                "norm": norms.astype(np.float32),
            },
            len(instance_ids),
        )

    def finish(self) -> tuple[Path, Path]:
        return self.candidates.finish(), self.supports.finish()

    def close(self, flush: bool = True) -> None:
        try:
            self.candidates.close(flush)
        finally:
            self.supports.close(flush)


class EmbeddingStore:
    """Candidate and support embeddings read into memory for ranking."""

    def __init__(
        self,
        candidate_path: Path,
        support_path: Path,
        sources: FrameSources | None = None,
        support_sources: FrameSources | None = None,
    ) -> None:
        """Read both tables; with the sources, refuse frames computed from files that changed since."""
        fix = "rerun `sgcli score` with --force"
        with RaggedTable(table_files(candidate_path, "sgcli score"), CANDIDATE_SCHEMA, ("embedding",)) as table:
            if sources is not None:
                table.check_sources(table.keys, sources, fix)
            self.candidate_attrs = table.attrs
            self.candidate_keys = table.keys
            self.candidate_start = table.start
            self.candidate_embedding = table.read("embedding").astype(np.float32)
        with RaggedTable(table_files(support_path, "sgcli score"), SUPPORT_SCHEMA, ("instance_id", "embedding", "norm")) as table:
            if support_sources is not None:
                table.check_sources(table.keys, support_sources, fix)
            self.support_attrs = table.attrs
            ids = table.read("instance_id")
            embedding = table.read("embedding").astype(np.float32) * table.read("norm")[:, None]
            start = table.start
            self.support_row = {
                f"{key}#{int(ids[r])}": r for i, key in enumerate(table.keys) for r in range(start[i], start[i + 1])
            }
            self.support_embedding = embedding
        self._candidate_frame = {k: i for i, k in enumerate(self.candidate_keys)}
        self.config = json.loads(self.candidate_attrs.get("config", "{}"))

    def candidates_of(self, key: str) -> np.ndarray:
        """(n, D) float32 features of a frame's candidates."""
        i = self._candidate_frame[key]
        return self.candidate_embedding[self.candidate_start[i] : self.candidate_start[i + 1]]

    def support(self, key: str, instance_id: int) -> np.ndarray:
        """(D,) float32 raw feature of one ground-truth instance (unit feature x raw norm)."""
        return self.support_embedding[self.support_row[f"{key}#{instance_id}"]]
