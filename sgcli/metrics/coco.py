"""COCO AP, AP50 and AR1 with pycocotools (OCID's Table III, METHOD.md section 3).

Each episode is its own COCO image: its ground truth is every instance of the
episode's class in the query frame, and it has one detection, the chosen
mask, scored by the classifier's similarity. A pair the episodes skipped
(``add_missed``) is an image with ground truth and no detection. Both files are written as JSON
next to the results (``coco_gt.json``, ``coco_results.json``) so that anyone
can rerun COCOeval on them; :func:`coco_metrics` is exactly that run.

A run's memory grows little with its COCO images (issue 16 item 5): pycocotools
loading a whole run holds about 16 KB per image (its indexes, every image x
category IoU entry and per-image result), so :class:`CocoCollector` evaluates
its images a chunk at a time with pycocotools' own ``COCOeval.evaluate`` and
keeps of each per-image result only the four arrays ``accumulate`` reads, packed
in one array (exact AP must keep every detection's score and matches: an
evaluate run grows about 1.6 KB per image up to 30k images, 3.3 KB from 30k to
100k, docs/experiments/propose.md); one
``accumulate`` and ``summarize`` over them all gives the numbers a one-shot
COCOeval of the written files gives (``evaluateImg`` looks at one image and
one category, so the chunks change nothing; tested equal). The images,
annotations and detections wait in temporary files until ``write``.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import tempfile
from pathlib import Path

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval, Params

from sgcli.errors import SgcliError
from sgcli.store.atomic import atomic_text_lines
from sgcli.structures import rle as rle_utils

#: COCO images evaluated at a time (their pycocotools objects are held only while evaluated)
CHUNK_IMAGES = 1000
_NO_DETECTION = {"AP": 0.0, "AP50": 0.0, "AR1": 0.0}
#: COCOeval's area ranges (all, small, medium, large): the per-image results of an image
_N_AREAS = len(Params(iouType="segm").areaRng)


def _pack(entry: dict) -> np.ndarray:
    """The arrays ``accumulate`` reads of one per-image result, in one float64 array (measured:
    1.7 KB per COCO image in all, 4.1 KB with the four-key dicts): D, G, dtScores (D),
    dtMatches (T x D), dtIgnore (T x D), gtIgnore (G)."""
    scores = np.asarray(entry["dtScores"], np.float64)
    gt_ignore = np.asarray(entry["gtIgnore"], np.float64)
    return np.concatenate([
        [len(scores), len(gt_ignore)], scores, np.ravel(entry["dtMatches"]), np.ravel(entry["dtIgnore"]), gt_ignore,
    ])  # fmt: skip


def _unpack(packed: np.ndarray, n_thresholds: int) -> dict:
    """:func:`_pack`'s array as the dict ``accumulate`` indexes (the same values and dtypes it reads)."""
    d, g = int(packed[0]), int(packed[1])
    t = n_thresholds
    scores, rest = packed[2 : 2 + d], packed[2 + d :]
    return {
        "dtScores": scores,
        "dtMatches": rest[: t * d].reshape(t, d),
        "dtIgnore": rest[t * d : 2 * t * d].reshape(t, d).astype(bool),
        "gtIgnore": rest[2 * t * d : 2 * t * d + g],
    }


class _SparseEvalImgs:
    """COCOeval's ``evalImgs`` list (category x area range x image, None where an image has
    neither ground truth nor detection of the category) holding only its non-None entries."""

    def __init__(self, length: int, entries: dict[int, np.ndarray], n_thresholds: int) -> None:
        self.length, self.entries, self.n_thresholds = length, entries, n_thresholds

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> dict | None:
        packed = self.entries.get(index)
        return None if packed is None else _unpack(packed, self.n_thresholds)


class CocoCollector:
    """Collects ground truth and detections episode by episode, and evaluates them in chunks."""

    def __init__(self, class_names: dict[int, str] | None = None, chunk_images: int = CHUNK_IMAGES) -> None:
        self.class_names = class_names or {}
        self.classes: set[int] = set()
        self.chunk_images = chunk_images
        self.n_images = self.n_annotations = self.n_results = 0
        # the chunk not yet evaluated
        self._images: list[dict] = []
        self._annotations: list[dict] = []
        self._results: list[dict] = []
        # per category, per (image id - 1) x area ranges + area range index: accumulate's arrays
        self._evaluated: dict[int, dict[int, np.ndarray]] = {}
        # the JSON of every image, annotation and detection, one per line, until ``write``; line
        # buffered, so that a full disk meets the write of its line
        self._parts = {
            k: tempfile.TemporaryFile("w+", buffering=1) for k in ("images", "annotations", "results")
        }

    def add(self, query: str, class_id: int, gt_masks: list[np.ndarray], pred_rle: dict | None, score: float) -> None:
        self.n_images += 1
        image_id = self.n_images
        h, w = gt_masks[0].shape if gt_masks else pred_rle["size"]
        self._keep("images", self._images, {"id": image_id, "file_name": query, "height": int(h), "width": int(w)})
        self.classes.add(int(class_id))
        for mask in gt_masks:
            rle = rle_utils.encode(mask)[0]
            self.n_annotations += 1
            self._keep(
                "annotations",
                self._annotations,
                {
                    "id": self.n_annotations,
                    "image_id": image_id,
                    "category_id": int(class_id),
                    "segmentation": rle_utils.to_json(rle),
                    "area": int(rle_utils.area([rle])[0]),
                    "bbox": [float(v) for v in rle_utils.bbox([rle])[0]],
                    "iscrowd": 0,
                },
            )
        if pred_rle is not None:
            self.n_results += 1
            self._keep(
                "results",
                self._results,
                {
                    "image_id": image_id,
                    "category_id": int(class_id),
                    "segmentation": rle_utils.to_json(pred_rle),
                    "score": float(score),
                },
            )
        if len(self._images) >= self.chunk_images:
            self._evaluate_chunk()

    def add_missed(self, query: str, class_id: int, gt_masks: list[np.ndarray]) -> None:
        """A pair the episodes skipped (GSMR-CNN's grasp-less instance): its own image with its
        ground truth and no detection, so that AP and AR count it as a miss."""
        if gt_masks:
            self.add(query, class_id, gt_masks, None, 0.0)

    @contextlib.contextmanager
    def _parts_io(self):
        """Where the temporary files are written or flushed: their disk's failure in one line."""
        try:
            yield
        except OSError as exc:  # unlinked files: nothing is left behind
            self.close()  # now: a failed line left in a buffer would fail again when collected
            raise SgcliError(
                f"{tempfile.gettempdir()}: cannot hold the COCO files' parts ({exc.strerror or exc}); "
                "free disk space there or point TMPDIR at another disk, and rerun"
            ) from None

    def _keep(self, part: str, chunk: list, item: dict) -> None:
        with self._parts_io():
            self._parts[part].write(json.dumps(item) + "\n")
        chunk.append(item)

    def _lines(self, part: str):
        """The JSON lines of one temporary file, from its start (then back to its end)."""
        handle = self._parts[part]
        with self._parts_io():
            handle.flush()
        handle.seek(0)
        yield from (line.rstrip("\n") for line in handle)
        handle.seek(0, io.SEEK_END)

    def _categories(self, classes) -> list[dict]:
        return [{"id": c, "name": self.class_names.get(c, str(c))} for c in sorted(classes)]

    def _evaluate_chunk(self) -> None:
        """pycocotools' per-image evaluation of the pending images; keeps what accumulate reads."""
        if not self._images:
            return
        # pycocotools adds to and rewrites the dicts it is given: these are dropped after (their
        # JSON is already in the temporary files)
        images = self._images
        categories = {a["category_id"] for a in self._annotations} | {r["category_id"] for r in self._results}
        gt_data = {"images": images, "annotations": self._annotations, "categories": self._categories(categories)}
        with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress
            gt = COCO()
            gt.dataset = gt_data
            gt.createIndex()
            if self._results:
                dt = gt.loadRes(self._results)
            else:  # loadRes refuses an empty list; no detection is an empty result set
                dt = COCO()
                dt.dataset = {"images": images, "categories": gt_data["categories"], "annotations": []}
                dt.createIndex()
            evaluator = COCOeval(gt, dt, iouType="segm")
            evaluator.evaluate()
        area_index = {tuple(r): i for i, r in enumerate(evaluator.params.areaRng)}
        for entry in evaluator.evalImgs:
            if entry is not None:
                key = (entry["image_id"] - 1) * _N_AREAS + area_index[tuple(entry["aRng"])]
                self._evaluated.setdefault(entry["category_id"], {})[key] = _pack(entry)
        self._images, self._annotations, self._results = [], [], []

    def metrics(self) -> dict[str, float]:
        """AP, AP50 and AR1 (segm) of everything added, as :func:`coco_metrics` gives on the written files."""
        self._evaluate_chunk()
        if not self.n_results:
            return dict(_NO_DETECTION)
        evaluator = COCOeval(iouType="segm")
        p = evaluator.params
        # what COCOeval takes from the ground-truth file: its images and categories, sorted
        p.imgIds = list(range(1, self.n_images + 1))
        p.catIds = sorted(self.classes)
        n_images = len(p.imgIds)
        entries = {}
        for k, category in enumerate(p.catIds):
            for key, packed in self._evaluated.get(category, {}).items():
                image, area = divmod(key, _N_AREAS)
                entries[(k * _N_AREAS + area) * n_images + image] = packed
        evaluator.evalImgs = _SparseEvalImgs(len(p.catIds) * _N_AREAS * n_images, entries, len(p.iouThrs))
        evaluator._paramsEval = copy.deepcopy(p)
        with contextlib.redirect_stdout(io.StringIO()):
            evaluator.accumulate()
            evaluator.summarize()
        stats = evaluator.stats
        return {"AP": float(stats[0]), "AP50": float(stats[1]), "AR1": float(stats[6])}

    def close(self) -> None:
        """Remove the temporary files (after ``write``, or after a failure)."""
        for handle in self._parts.values():
            try:
                handle.close()
            except OSError:  # what a full disk left in its buffer: discarded with the file
                pass

    def ground_truth(self) -> dict:
        """The ground-truth file's content (read back from the temporary files)."""
        return {
            "images": [json.loads(line) for line in self._lines("images")],
            "annotations": [json.loads(line) for line in self._lines("annotations")],
            "categories": self._categories(self.classes),
        }

    def _write_list(self, out, part: str) -> None:
        for i, line in enumerate(self._lines(part)):
            out.write((", " if i else "") + line)

    def write(self, folder: Path) -> tuple[Path, Path]:
        """``coco_gt.json`` and ``coco_results.json`` in ``folder``, as ``json.dumps`` writes them."""
        folder = Path(folder)
        gt, dt = folder / "coco_gt.json", folder / "coco_results.json"
        with atomic_text_lines(gt) as out:
            out.write('{"images": [')
            self._write_list(out, "images")
            out.write('], "annotations": [')
            self._write_list(out, "annotations")
            out.write(f'], "categories": {json.dumps(self._categories(self.classes))}}}')
        with atomic_text_lines(dt) as out:
            out.write("[")
            self._write_list(out, "results")
            out.write("]")
        return gt, dt


def coco_metrics(gt_path: Path, results_path: Path) -> dict[str, float]:
    """AP, AP50 and AR1 (segm) of a results file against a ground-truth file, by pycocotools."""
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its tables
        gt = COCO(str(gt_path))
        results = json.loads(Path(results_path).read_text())
        if not results:
            return dict(_NO_DETECTION)
        dt = gt.loadRes(results)
        evaluator = COCOeval(gt, dt, iouType="segm")
        evaluator.evaluate()
        evaluator.accumulate()
        evaluator.summarize()
    stats = evaluator.stats
    return {"AP": float(stats[0]), "AP50": float(stats[1]), "AR1": float(stats[6])}
