"""OCID-grasp reader (Ainetter & Fraundorfer, ICRA 2021).

Layout read (``<root>`` is the folder holding ``data_split/``)::

    data_split/training_0.txt                  lines "seq_path,img_name" (1411 images)
    data_split/validation_0.txt                lines "seq_path,img_name" (352 images)
    <seq>/rgb/<name>.png                       640x480 8-bit colour
    <seq>/depth/<name>.png                     uint16 depth in millimetres, 0 = invalid
    <seq>/seg_mask_instances_combi/<name>.png  instance id per pixel, 0 = background, 1..N
    <seq>/seg_mask_labeled_combi/<name>.png    class id per pixel (optional: a cross-check)
    <seq>/labels.txt                           one comma-separated line: class of instance k
                                               is labels[k-1]
    <seq>/Annotations_per_class/<stem>/<class_id>/<stem>.txt
                                               grasps of one class in that image: one "x y"
                                               corner per line, 4 lines a rectangle (p0-p1 the
                                               opening edge); a missing or empty file = none

``<seq>`` is a sequence path such as ``ARID20/table/top/seq08``, ``<name>`` a
timestamped file name such as ``result_2018-08-21-14-44-31.png`` and
``<stem>`` that name without ``.png``. The class folder is the decimal class
id without padding (``8``, ``26``).

Frame keys are ``"<seq>/<name>"``; a frame's scene is its sequence, so
supports are never taken from the query's sequence. OCID has no grasp score:
every grasp scores 1.

Grasp to instance (``grasp_assignment``). The annotation files are per class;
which instance of the class a grasp belongs to is a rule of the protocol:

- ``"bbox"`` (the default, GSMR-CNN's ``generate_COCO.py``): a grasp belongs to
  every instance of its class whose bounding box holds its centre (the mean of
  its four corners), boundary included. The box is pycocotools' ``toBbox`` of
  the instance mask read as GSMR-CNN reads it: ``x1 <= cx <= x2`` with
  ``x1`` the mask's first column and ``x2`` its last column + 1 (rows alike).
  Two instances of one class whose boxes overlap may share a grasp.
- ``"mask"`` (sgcli's rule before GSMR-CNN's became the default): a grasp belongs to the instance of its
  class whose mask holds its centre pixel (centre rounded to the nearest
  pixel); a centre on no instance of its class, or outside the image, drops
  the grasp.

The choice changes the instances' grasp counts, hence the instance index
(keyed by it, see ``labels_config``) and the episodes of the test splits (an
instance without grasps drops its class's episode).

Annotated quads. OCID-grasp's corners are hand-clicked quadrilaterals, not
exact rectangles: ``Grasps.rects`` holds each quad's refit rectangle (centre =
corner mean, ``w = |p1 - p0|``, ``h = |p2 - p1|``, angle of p0 -> p1; for the
heatmap targets and the A_sem test) and ``Grasps.polygons`` the quad as
annotated, which A_semGR's IoU uses, as grasp_det_seg_cnn does.

Splits: ``object`` / ``object-train`` are GSMR-CNN's object-wise protocol
(validation_0 images with the 8 novel classes, training_0 images with the 17
train classes); ``image`` / ``image-train`` are the original image-wise
protocol (the same image lists, every class 1..31). A JSON split file
(``--split-file``, else ``<root>/splits.json`` when present) replaces or adds
splits by name; its ``frames`` are frame keys and its ``scenes`` sequence paths.

OCID-grasp ships no camera intrinsics: :data:`XTION_INTRINSICS` is an
assumption (see there).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sgcli.datasets.base import (
    Dataset,
    EpisodeProtocol,
    FrameLabels,
    FrameRef,
    InstanceInfo,
    SplitSpec,
)
from sgcli.datasets.imageio import read_depth_mm, read_label, read_rgb
from sgcli.datasets.splits import SplitDef, check_split_ids, load_split_file
from sgcli.errors import ConfigError, DataError
from sgcli.structures import rectangles
from sgcli.structures.frame import Frame, Grasps

#: OCID-grasp class ids and names (1..31).
CLASS_NAMES: dict[int, str] = {
    1: "apple", 2: "ball", 3: "banana", 4: "bell_pepper", 5: "binder", 6: "bowl",
    7: "cereal_box", 8: "coffee_mug", 9: "flashlight", 10: "food_bag", 11: "food_box",
    12: "food_can", 13: "glue_stick", 14: "hand_towel", 15: "instant_noodles",
    16: "keyboard", 17: "kleenex", 18: "lemon", 19: "lime", 20: "marker", 21: "orange",
    22: "peach", 23: "pear", 24: "potato", 25: "shampoo", 26: "soda_can", 27: "sponge",
    28: "stapler", 29: "tomato", 30: "toothpaste", 31: "unknown",
}  # fmt: skip
ALL_CLASSES: tuple[int, ...] = tuple(range(1, 32))

# Object-wise split of GSMR-CNN (Holomjova et al., ICRA 2023; code at
# valerija-h/grasping_siamese_mask_rcnn): novel test classes, train classes, and
# the classes it ignores everywhere for "abundant missing grasps" (never episode
# classes of the object splits).
GSMR_TEST_CLASSES: tuple[int, ...] = (8, 2, 20, 3, 19, 26, 21, 10)
GSMR_TRAIN_CLASSES: tuple[int, ...] = (
    18, 29, 4, 30, 9, 25, 15, 28, 31, 13, 27, 23, 24, 1, 22, 6, 14,
)  # fmt: skip
GSMR_IGNORED_CLASSES: tuple[int, ...] = (5, 7, 11, 12, 16, 17)

#: The two image lists of OCID-grasp's data_split/ folder, in listing order.
SPLIT_LISTS: tuple[str, ...] = ("training_0", "validation_0")

#: Built-in splits: split name -> (image list, classes).
BUILTIN_SPLITS: dict[str, tuple[str, tuple[int, ...]]] = {
    "object": ("validation_0", GSMR_TEST_CLASSES),
    "object-train": ("training_0", GSMR_TRAIN_CLASSES),
    "image": ("validation_0", ALL_CLASSES),
    "image-train": ("training_0", ALL_CLASSES),
}

#: Grasp-to-instance rules (see the module docstring) and the default: GSMR-CNN's.
GRASP_ASSIGNMENTS: tuple[str, ...] = ("bbox", "mask")
DEFAULT_GRASP_ASSIGNMENT = "bbox"

#: Image size the default intrinsics are for (width, height).
XTION_SIZE: tuple[int, int] = (640, 480)

#: ASSUMPTION, not read from the dataset: OCID was recorded with an ASUS Xtion
#: at 640x480 and OCID-grasp ships no intrinsics file, so these are the standard
#: PrimeSense/Xtion defaults (fx = fy = 570.3 px, principal point at the image
#: centre). :func:`default_intrinsics` scales them to other image sizes.
XTION_INTRINSICS: np.ndarray = np.array(
    [[570.3, 0.0, 319.5], [0.0, 570.3, 239.5], [0.0, 0.0, 1.0]], dtype=np.float64
)
XTION_INTRINSICS.setflags(write=False)


def default_intrinsics(width: int, height: int) -> np.ndarray:
    """The assumed Xtion intrinsics (3, 3) float64, scaled to a ``width`` x ``height`` image.

    Focal lengths scale with the size; the principal point scales about the
    top-left pixel's corner (pixel centres sit at integer coordinates).
    """
    sx = width / XTION_SIZE[0]
    sy = height / XTION_SIZE[1]
    k = XTION_INTRINSICS.copy()
    k[0, 0] *= sx
    k[1, 1] *= sy
    k[0, 2] = (k[0, 2] + 0.5) * sx - 0.5
    k[1, 2] = (k[1, 2] + 0.5) * sy - 0.5
    return k


@dataclass
class _Labels:
    """The labels of one frame, shared by :meth:`OcidDataset.load` and ``read_instances``.

    Attributes:
        instances: (H, W) int32 instance ids, 0 = background.
        instance_classes: instance id -> class id, for the instances in the mask.
        grasps: the per-class grasps assigned to those instances.
        mask_path: the instance mask file (for error messages).
        labels_path: the sequence's labels.txt (for error messages).
    """

    instances: np.ndarray
    instance_classes: dict[int, int]
    grasps: Grasps
    mask_path: Path
    labels_path: Path


def _instance_boxes(instances: np.ndarray, ids: list[int]) -> dict[int, tuple[int, int, int, int]]:
    """Instance id -> GSMR-CNN's box ``(x1, y1, x2, y2)`` of its mask: pycocotools' ``toBbox``
    ``[x, y, w, h]`` as ``x1 = x``, ``x2 = x + w`` (first column, last column + 1; rows alike)."""
    boxes = {}
    for instance_id in ids:
        mask = instances == instance_id
        cols = np.flatnonzero(mask.any(axis=0))
        rows = np.flatnonzero(mask.any(axis=1))
        boxes[instance_id] = (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)
    return boxes


def parse_labels_text(text: str, source: str = "labels.txt") -> tuple[int, ...]:
    """An OCID ``labels.txt`` -> class id of instance k at index k-1.

    Whitespace around values and a trailing comma are tolerated, and so is a
    list broken over several lines; an empty field in the middle is not.

    Raises:
        DataError: an empty file, an empty field or a value that is not an integer.
    """
    lines = [line.strip().rstrip(",").strip() for line in text.splitlines()]
    body = ",".join(line for line in lines if line)
    if not body:
        raise DataError(
            f"{source}: empty; it must list the class id of each instance, comma-separated"
        )
    labels = []
    for index, token in enumerate(body.split(","), start=1):
        token = token.strip()
        try:
            labels.append(int(token))
        except ValueError:
            raise DataError(
                f"{source}: entry {index} ({token!r}) is not an integer class id; fix the file"
            ) from None
    return tuple(labels)


class OcidDataset(Dataset):
    """OCID-grasp frames, with GSMR-CNN's object-wise and the original image-wise splits."""

    name = "ocid"
    split_names: tuple[str, ...] = tuple(BUILTIN_SPLITS)
    folded_splits: dict[str, int] = {}
    grasp_width_range = (90.0, "px")  # OCID-grasp's rectangles are in pixels (no metric depth scale)

    def __init__(
        self,
        root: Path,
        split_file: Path | None = None,
        grasp_assignment: str = DEFAULT_GRASP_ASSIGNMENT,
    ) -> None:
        super().__init__(root)
        if grasp_assignment not in GRASP_ASSIGNMENTS:
            raise ConfigError(
                f"grasp assignment {grasp_assignment!r}: choose "
                f"{' or '.join(GRASP_ASSIGNMENTS)} (bbox: GSMR-CNN's instance boxes; "
                "mask: the centre pixel on the instance mask)"
            )
        self.grasp_assignment = grasp_assignment
        if not (self.root / "data_split").is_dir():
            raise DataError(
                f"{self.root}: not an OCID-grasp root (no data_split/); "
                "pass --root or set OCID_ROOT"
            )
        #: list name -> frame keys in file order (duplicates removed)
        self._lists: dict[str, list[str]] = {n: self._read_list(n) for n in SPLIT_LISTS}
        #: frame key -> (sequence path, image file name), training first
        self._frames: dict[str, tuple[str, str]] = {}
        for list_name in SPLIT_LISTS:
            for key in self._lists[list_name]:
                self._frames.setdefault(key, tuple(key.rsplit("/", 1)))  # type: ignore[arg-type]
        self._sequences = {seq for seq, _ in self._frames.values()}
        self._labels_cache: dict[str, tuple[int, ...]] = {}

        self.splits: dict[str, SplitDef] = {
            name: SplitDef(frames=tuple(self._lists[list_name]), classes=classes)
            for name, (list_name, classes) in BUILTIN_SPLITS.items()
        }
        if split_file is None and (self.root / "splits.json").is_file():
            split_file = self.root / "splits.json"
        self.split_file = Path(split_file) if split_file is not None else None
        if self.split_file is not None:
            overrides = load_split_file(self.split_file, scene_type=str)
            check_split_ids(overrides, self.split_file, self._sequences, set(ALL_CLASSES))
            for name, split in overrides.items():
                unknown = [f for f in split.frames or () if f not in self._frames]
                if unknown:
                    raise ConfigError(
                        f"{self.split_file}: split {name!r} names frames not in data_split/ "
                        f"{unknown[:3]}; use keys 'seq_path/img_name' from "
                        "training_0.txt or validation_0.txt"
                    )
            self.splits.update(overrides)
        self.split_names = tuple(self.splits)
        self.folded_splits = {n: len(s.folds) for n, s in self.splits.items() if s.folds}

    # ---- listing (reads no image) -------------------------------------------------
    def _read_list(self, list_name: str) -> list[str]:
        """Frame keys of one data_split list, in file order, without duplicates."""
        path = self.root / "data_split" / f"{list_name}.txt"
        try:
            text = path.read_text(encoding="utf-8-sig")
        except FileNotFoundError:
            raise DataError(
                f"{path}: missing; re-extract OCID-grasp's data_split/ folder"
            ) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise DataError(f"{path}: cannot read the image list ({exc}); re-extract it") from None
        keys: dict[str, None] = {}
        for number, line in enumerate(text.splitlines(), start=1):
            line = line.strip()
            if not line:
                continue
            parts = [p.strip() for p in line.split(",")]
            seq = parts[0].strip("/") if parts else ""
            if (
                len(parts) != 2
                or not seq
                or not parts[1].lower().endswith(".png")
                or "/" in parts[1]
            ):
                raise DataError(
                    f"{path}:{number}: expected 'seq_path,img_name.png', got {line!r}; fix the line"
                )
            keys[f"{seq}/{parts[1]}"] = None
        return list(keys)

    def sequences(self) -> list[str]:
        """The sequence paths named in data_split/, sorted."""
        return sorted(self._sequences)

    def split_spec(self, split: str, fold: int | None = None) -> SplitSpec:
        """The frames and episode classes of a split (frames are keys ``seq/name``)."""
        self.check_split(split, fold)
        return self.splits[split].spec(split, fold)

    def frame_refs(self, split: str | None = None, fold: int | None = None) -> list[FrameRef]:
        """Frames of a split, or all (training_0 then validation_0, file order) when None."""
        if split is None:
            keys = list(self._frames)
        else:
            spec = self.split_spec(split, fold)
            keys = (
                list(dict.fromkeys(spec.frames)) if spec.frames is not None else list(self._frames)
            )
            if spec.scenes is not None:
                scenes = set(spec.scenes)
                keys = [k for k in keys if self._frames[k][0] in scenes]
        return [FrameRef(key, self._frames[key][0]) for key in keys]

    def episode_protocol(self, split: str) -> EpisodeProtocol:
        """GSMR-CNN's protocol for the test splits: one episode per (image, class present),
        skipping a class with an instance without grasps; the support is the target cropped
        from the query itself (``same-image``) unless ``--support-mode other-image``.
        Training splits sample episodes with supports from other sequences."""
        if split in ("object", "image"):
            return EpisodeProtocol(
                min_area=0.0, enumerate_pairs=True, require_grasps=True, support_mode="same-image"
            )
        return EpisodeProtocol(min_area=0.0)

    def class_names(self) -> dict[int, str]:
        return dict(CLASS_NAMES)

    @property
    def index_tag(self) -> str | None:
        """Names the instance index when the assignment is not the default (``grasps_mask``)."""
        if self.grasp_assignment == DEFAULT_GRASP_ASSIGNMENT:
            return None
        return f"grasps_{self.grasp_assignment}"

    def labels_config(self) -> dict:
        """The reading choices that change the labels (here, which instance has which grasps)."""
        return {"grasp_assignment": self.grasp_assignment}

    # ---- reading one frame -----------------------------------------------------------
    def _locate(self, key: str) -> tuple[Path, str]:
        """Frame key -> (sequence folder, image file name)."""
        try:
            seq, name = self._frames[key]
        except KeyError:
            raise DataError(
                f"{key!r}: not an OCID-grasp frame of {self.root / 'data_split'}; "
                "keys are 'seq_path/img_name' as listed there"
            ) from None
        return self.root / seq, name

    def _sequence_labels(self, seq_dir: Path) -> tuple[int, ...]:
        """The class ids of labels.txt of a sequence (cached per sequence)."""
        cache_key = str(seq_dir)
        if cache_key not in self._labels_cache:
            path = seq_dir / "labels.txt"
            try:
                text = path.read_text(encoding="utf-8-sig")
            except FileNotFoundError:
                raise DataError(
                    f"{path}: missing; every OCID sequence needs its labels.txt"
                ) from None
            except (OSError, UnicodeDecodeError) as exc:
                raise DataError(f"{path}: cannot read ({exc}); re-extract the sequence") from None
            self._labels_cache[cache_key] = parse_labels_text(text, str(path))
        return self._labels_cache[cache_key]

    def _read_labels(self, key: str) -> _Labels:
        """Instance mask, instance classes and assigned grasps of a frame (no rgb, no depth)."""
        seq_dir, name = self._locate(key)
        mask_path = seq_dir / "seg_mask_instances_combi" / name
        labels_path = seq_dir / "labels.txt"
        instances = read_label(mask_path)
        labels = self._sequence_labels(seq_dir)
        ids = np.unique(instances)
        ids = ids[ids > 0]
        if len(ids) and ids[-1] > len(labels):
            missing = [int(i) for i in ids if i > len(labels)]
            raise DataError(
                f"{labels_path}: lists {len(labels)} instances but {mask_path} holds instance ids "
                f"{missing[:5]}; add their class ids to labels.txt"
            )
        classes = {int(i): labels[int(i) - 1] for i in ids}
        bad = sorted({c for c in classes.values() if c not in CLASS_NAMES})
        if bad:
            raise DataError(
                f"{labels_path}: class ids {bad[:5]} of instances in {mask_path} "
                "are outside 1..31; fix labels.txt"
            )
        grasps = self._assign_grasps(seq_dir, Path(name).stem, instances, classes)
        return _Labels(instances, classes, grasps, mask_path, labels_path)

    def _assign_grasps(
        self, seq_dir: Path, stem: str, instances: np.ndarray, classes: dict[int, int]
    ) -> Grasps:
        """Read every per-class grasp file of a frame and give each quad its instance(s).

        Args:
            seq_dir: the sequence folder.
            stem: the image name without ``.png``.
            instances: (H, W) int32 instance ids.
            classes: instance id -> class id of the instances in ``instances``.

        Returns:
            Grasps with rects (N, 5) float32 ``(x, y, theta, w, h)`` in pixels and
            radians (the quads' refit rectangles), polygons (N, 4, 2) the quads as
            annotated, the instance of each, and scores 1. With ``bbox``
            assignment a quad appears once per instance it is given to, grouped
            by class, then instance, then file order.
        """
        height, width = instances.shape
        boxes = _instance_boxes(instances, list(classes)) if self.grasp_assignment == "bbox" else {}
        parts = []
        for class_id in sorted(set(classes.values())):
            path = seq_dir / "Annotations_per_class" / stem / str(class_id) / f"{stem}.txt"
            if not path.is_file():
                continue
            corners = rectangles.read_ocid_file(path)
            if not len(corners):
                continue
            rects = rectangles.from_corners(corners)
            finite = np.isfinite(rects).all(axis=1)
            rects, corners = rects[finite], corners[finite]
            own = sorted(i for i, c in classes.items() if c == class_id)
            ones = np.ones(len(rects), np.float32)
            if self.grasp_assignment == "bbox":
                for instance_id in own:
                    x1, y1, x2, y2 = boxes[instance_id]
                    keep = (
                        (x1 <= rects[:, 0]) & (rects[:, 0] <= x2)
                        & (y1 <= rects[:, 1]) & (rects[:, 1] <= y2)
                    )  # fmt: skip
                    ids = np.full(int(keep.sum()), instance_id, np.int32)
                    parts.append(Grasps(rects[keep], ids, ones[keep], corners[keep]))
                continue
            px = np.rint(rects[:, 0])
            py = np.rint(rects[:, 1])
            inside = (px >= 0) & (px < width) & (py >= 0) & (py < height)
            ids = np.zeros(len(rects), dtype=np.int32)
            ids[inside] = instances[py[inside].astype(np.intp), px[inside].astype(np.intp)]
            keep = inside & np.isin(ids, own)
            parts.append(Grasps(rects[keep], ids[keep], ones[keep], corners[keep]))
        return Grasps.concatenate(parts)

    def _check_semantic(self, seq_dir: Path, name: str, labels: _Labels) -> None:
        """Cross-check labels.txt against seg_mask_labeled_combi, when that file exists.

        An instance disagrees when the most frequent semantic id over its
        pixels is not its labels.txt class (a few boundary pixels may differ).
        """
        path = seq_dir / "seg_mask_labeled_combi" / name
        if not path.is_file():
            return
        semantic = read_label(path)
        if semantic.shape != labels.instances.shape:
            raise DataError(
                f"{path}: size {semantic.shape[::-1]} differs from {labels.mask_path}'s "
                f"{labels.instances.shape[::-1]}; re-extract the frame"
            )
        if not labels.instance_classes:
            return
        on = labels.instances > 0
        inst = labels.instances[on].astype(np.int64)
        sem = semantic[on].astype(np.int64)
        n_sem = int(sem.max()) + 1
        n_inst = int(inst.max()) + 1
        counts = np.bincount(inst * n_sem + sem, minlength=n_inst * n_sem).reshape(n_inst, n_sem)
        majority = counts.argmax(axis=1)
        for instance_id, class_id in labels.instance_classes.items():
            if majority[instance_id] != class_id:
                raise DataError(
                    f"{labels.labels_path}: instance {instance_id} has class {class_id} but "
                    f"{path} labels its pixels {int(majority[instance_id])}; fix labels.txt "
                    "or the mask"
                )

    def rgb_path(self, key: str) -> Path:
        seq_dir, name = self._locate(key)
        return seq_dir / "rgb" / name

    def frame_files(self, key: str, parts: tuple[str, ...] = ("image",)) -> list[Path]:
        seq_dir, name = self._locate(key)
        files = []
        if "image" in parts:
            files += [seq_dir / "rgb" / name, seq_dir / "depth" / name]
        if "masks" in parts:
            files += [seq_dir / "seg_mask_instances_combi" / name, seq_dir / "labels.txt"]
            files.append(seq_dir / "seg_mask_labeled_combi" / name)
        if "grasps" in parts:
            stem = Path(name).stem
            folder = seq_dir / "Annotations_per_class" / stem
            files += sorted(folder.glob(f"*/{stem}.txt")) if folder.is_dir() else [folder]
        return files

    def load(self, key: str) -> Frame:
        """Read one frame.

        Returns:
            Frame with rgb (H, W, 3) uint8, depth (H, W) float32 metres (NaN =
            invalid), instances (H, W) int32, the classes of the instances in the
            mask, the assumed Xtion intrinsics (3, 3) and the assigned grasps.
        """
        seq_dir, name = self._locate(key)
        rgb = read_rgb(seq_dir / "rgb" / name)
        depth = read_depth_mm(seq_dir / "depth" / name)
        labels = self._read_labels(key)
        size = rgb.shape[:2]
        for path, image in (
            (seq_dir / "depth" / name, depth),
            (labels.mask_path, labels.instances),
        ):
            if image.shape != size:
                raise DataError(
                    f"{path}: size {image.shape[1]}x{image.shape[0]} differs from the rgb image's "
                    f"{size[1]}x{size[0]}; re-extract the frame"
                )
        self._check_semantic(seq_dir, name, labels)
        intrinsics = default_intrinsics(width=size[1], height=size[0])
        return Frame(
            key, rgb, depth, labels.instances, labels.instance_classes, intrinsics, labels.grasps
        )

    def read_instances(self, key: str) -> FrameLabels:
        """Instances of a frame with class, pixel area and grasp count (no rgb or depth read)."""
        labels = self._read_labels(key)
        areas = np.bincount(labels.instances.ravel())
        n_grasps = np.bincount(labels.grasps.instance_ids, minlength=len(areas))
        infos = tuple(
            InstanceInfo(i, c, int(areas[i]), int(n_grasps[i]))
            for i, c in sorted(labels.instance_classes.items())
        )
        return FrameLabels(labels.instances.shape[0], labels.instances.shape[1], infos)
