"""COCO AP, AP50 and AR1 with pycocotools (OCID's Table III, METHOD.md section 3).

Each episode is its own COCO image: its ground truth is every instance of the
episode's class in the query frame, and it has one detection, the chosen
mask, scored by the classifier's similarity. A pair the episodes skipped
(``add_missed``) is an image with ground truth and no detection. Both files are written as JSON
next to the results (``coco_gt.json``, ``coco_results.json``) so that anyone
can rerun COCOeval on them; :func:`coco_metrics` is exactly that run.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from sgcli.store.atomic import atomic_write_text
from sgcli.structures import rle as rle_utils


class CocoCollector:
    """Collects ground truth and detections episode by episode."""

    def __init__(self, class_names: dict[int, str] | None = None) -> None:
        self.images: list[dict] = []
        self.annotations: list[dict] = []
        self.results: list[dict] = []
        self.class_names = class_names or {}
        self.classes: set[int] = set()

    def add(self, query: str, class_id: int, gt_masks: list[np.ndarray], pred_rle: dict | None, score: float) -> None:
        image_id = len(self.images) + 1
        h, w = gt_masks[0].shape if gt_masks else pred_rle["size"]
        self.images.append({"id": image_id, "file_name": query, "height": int(h), "width": int(w)})
        self.classes.add(int(class_id))
        for mask in gt_masks:
            rle = rle_utils.encode(mask)[0]
            self.annotations.append(
                {
                    "id": len(self.annotations) + 1,
                    "image_id": image_id,
                    "category_id": int(class_id),
                    "segmentation": rle_utils.to_json(rle),
                    "area": int(rle_utils.area([rle])[0]),
                    "bbox": [float(v) for v in rle_utils.bbox([rle])[0]],
                    "iscrowd": 0,
                }
            )
        if pred_rle is not None:
            self.results.append(
                {
                    "image_id": image_id,
                    "category_id": int(class_id),
                    "segmentation": rle_utils.to_json(pred_rle),
                    "score": float(score),
                }
            )

    def add_missed(self, query: str, class_id: int, gt_masks: list[np.ndarray]) -> None:
        """A pair the episodes skipped (GSMR-CNN's grasp-less instance): its own image with its
        ground truth and no detection, so that AP and AR count it as a miss."""
        if gt_masks:
            self.add(query, class_id, gt_masks, None, 0.0)

    def ground_truth(self) -> dict:
        categories = [{"id": c, "name": self.class_names.get(c, str(c))} for c in sorted(self.classes)]
        return {"images": self.images, "annotations": self.annotations, "categories": categories}

    def write(self, folder: Path) -> tuple[Path, Path]:
        folder = Path(folder)
        gt, dt = folder / "coco_gt.json", folder / "coco_results.json"
        atomic_write_text(gt, json.dumps(self.ground_truth()))
        atomic_write_text(dt, json.dumps(self.results))
        return gt, dt


def coco_metrics(gt_path: Path, results_path: Path) -> dict[str, float]:
    """AP, AP50 and AR1 (segm) of a results file against a ground-truth file, by pycocotools."""
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its tables
        gt = COCO(str(gt_path))
        results = json.loads(Path(results_path).read_text())
        if not results:
            return {"AP": 0.0, "AP50": 0.0, "AR1": 0.0}
        dt = gt.loadRes(results)
        evaluator = COCOeval(gt, dt, iouType="segm")
        evaluator.evaluate()
        evaluator.accumulate()
        evaluator.summarize()
    stats = evaluator.stats
    return {"AP": float(stats[0]), "AP50": float(stats[1]), "AR1": float(stats[6])}
