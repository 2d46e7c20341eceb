"""``coco-json``: masks computed elsewhere, imported from a COCO results file.

This is how CutLER's detectron2 predictions come in (CutLER cannot be
installed from a package registry), and any other segmentator's. Accepted:

- a COCO results list ``[{"image_id", "segmentation": RLE, "score"}, ...]``
  (what detectron2's COCOEvaluator writes as ``coco_instances_results.json``),
  whose ``image_id`` is a frame key, or an integer resolved through the
  ``images`` of a COCO ground-truth file given with ``--images-json``;
- an entry may name its image with ``file_name`` instead;
- a COCO-style object ``{"images": [...], "annotations": [...]}`` holding both.

A file name matches a frame when it ends with the frame's rgb path relative to
the dataset root (``scenes/scene_0100/kinect/rgb/0000.png``, or the OCID
``<seq>/rgb/<name>.png``) or equals the frame key. The masks carry no logits:
their heatmaps are soft masks (``soft_heatmap``).
"""

from __future__ import annotations

import hashlib
import json
from collections import defaultdict
from pathlib import Path

import numpy as np

from sgcli.errors import DataError
from sgcli.segment.base import Segmentator
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame, FrameFiles
from sgcli.structures.proposals import Proposals, heatmap_shape, soft_heatmap


def _load_json(path: Path, what: str):
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise DataError(f"{path}: {what} not found; check the path") from None
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not readable JSON ({exc}); export the {what} again") from None


class CocoJsonSegmentator(Segmentator):
    """Serves the masks of a COCO results file, frame by frame."""

    name = "coco-json"

    def __init__(
        self, predictions: Path, dataset: FrameFiles, images_json: Path | None = None
    ) -> None:
        self.predictions = Path(predictions)
        data = _load_json(self.predictions, "predictions file")
        images: list = []
        if isinstance(data, dict) and isinstance(data.get("annotations"), list):
            images = data.get("images", []) or []
            entries = data["annotations"]
        elif isinstance(data, list):
            entries = data
        else:
            raise DataError(
                f"{self.predictions}: not COCO results (a JSON list of "
                "{image_id, segmentation, score}); export the predictions in COCO results format"
            )
        if images_json is not None:
            gt = _load_json(images_json, "images file")
            if not isinstance(gt, dict) or not isinstance(gt.get("images"), list):
                raise DataError(f"{images_json}: no 'images' list; pass the COCO ground-truth file")
            images = images + gt["images"]
        id_to_name = {
            img.get("id"): img.get("file_name") for img in images if isinstance(img, dict)
        }
        by_name = self._frame_names(dataset)
        self._masks: dict[str, list[tuple[dict, float]]] = defaultdict(list)
        unmatched = 0
        for i, entry in enumerate(entries):
            if not isinstance(entry, dict) or "segmentation" not in entry or "score" not in entry:
                raise DataError(
                    f"{self.predictions}: entry {i} has no segmentation or score; "
                    "export the predictions in COCO results format"
                )
            seg = entry["segmentation"]
            if not isinstance(seg, dict) or "counts" not in seg or "size" not in seg:
                raise DataError(
                    f"{self.predictions}: entry {i} is not an RLE mask (polygons are not supported); "
                    "export masks as RLE"
                )
            name = entry.get("file_name")
            if name is None:
                image_id = entry.get("image_id")
                name = id_to_name.get(image_id, image_id)
            key = self._match(str(name), by_name) if name is not None else None
            if key is None:
                unmatched += 1
                continue
            self._masks[key].append((rle_utils.from_json(seg), float(entry["score"])))
        if not self._masks:
            raise DataError(
                f"{self.predictions}: names no frame of the dataset at {dataset.root}; image ids must "
                "be frame keys or resolve (via file_name / --images-json) to its rgb files"
            )
        self.unmatched = unmatched
        self._digest = hashlib.sha256(self.predictions.read_bytes()).hexdigest()[:16]

    @staticmethod
    def _frame_names(dataset: FrameFiles) -> dict[str, str]:
        """Relative rgb path and key of every frame -> its key."""
        names = {}
        for ref in dataset.frame_refs():
            names[ref.key] = ref.key
            try:
                names[dataset.rgb_path(ref.key).relative_to(dataset.root).as_posix()] = ref.key
            except ValueError:
                pass
        return names

    @staticmethod
    def _match(name: str, by_name: dict[str, str]) -> str | None:
        name = name.replace("\\", "/")
        if name in by_name:
            return by_name[name]
        parts = name.split("/")
        for i in range(1, len(parts)):  # the longest suffix that names a frame
            suffix = "/".join(parts[i:])
            if suffix in by_name:
                return by_name[suffix]
        return None

    @property
    def frame_keys(self) -> list[str]:
        """Frames the file has masks for."""
        return sorted(self._masks)

    def config(self) -> dict:
        return {"predictions": self.predictions.name, "sha256": self._digest}

    def propose(self, frame: Frame) -> Proposals:
        entries = self._masks.get(frame.key, [])
        for rle, _ in entries:
            if tuple(rle["size"]) != (frame.height, frame.width):
                raise DataError(
                    f"{self.predictions}: a mask of {frame.key} has size {rle['size']}, the image is "
                    f"{[frame.height, frame.width]}; export masks at the image's resolution"
                )
        rles = [r for r, _ in entries]
        n = len(rles)
        heatmaps = np.zeros((n, *heatmap_shape(frame.height, frame.width)), np.uint8)
        for i, r in enumerate(rles):
            heatmaps[i] = soft_heatmap(rle_utils.decode_one(r))
        return Proposals(
            frame.height,
            frame.width,
            rles,
            [s for _, s in entries],
            np.ones(n),
            np.full((n, 2), np.nan),
            heatmaps,
        )
