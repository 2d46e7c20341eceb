"""The real frames of ``../shared/realdata`` as a yardstick for the weight-free default (issue 13).

Shared by ``tests/realdata/test_realframes.py`` and ``benchmarks/bench_realframes.py``.

- **OCID** (640x480 RGB, no depth): the instance mask is the ground truth. A
  proposal *recalls* an instance at IoU >= t. Selection: for every instance a
  one-shot support is made from its own crop under a photometric or geometric
  transform (:data:`TRANSFORMS`), and the classifier ranks the frame's kept
  candidates against it; a *hit* is a chosen candidate with IoU >= 0.5.
- **GraspNet Kinect** (1280x720 RGB-D): no instance mask and no object models
  in realdata, so each of the 9 object poses of ``meta.mat`` is checked by the
  projection of its translation (the model origin) through the intrinsics, and
  by a box drawn by hand around each object (:data:`KINECT_BOXES`, read off the
  picture, x, y, w, h in pixels). An object is *covered* by a candidate that
  contains its projected centre (the 5x5 neighbourhood around it), no other
  object's centre, and whose bounding box has IoU >= 0.5 with the hand box (a
  fragment or the rim of a cup does not count). The *right object* is chosen
  when the chosen candidate covers it in this sense; the supports are the
  frame itself with the hand box as ``support add --box`` turns it into a mask.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import scipy.io

from sgcli.datasets.imageio import read_depth_mm, read_label, read_rgb
from sgcli.fewshot.base import Embedder
from sgcli.fewshot.crops import CropConfig, masked_crops
from sgcli.fewshot.ranking import prototype, rank
from sgcli.segment.candidate_filter import FilterConfig, filter_candidates
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals

OCID_RGB = "ocid/example_rgb_2018-08-21-11-40-54.png"
OCID_MASK = "ocid/example_mask_2018-08-21-11-40-54.png"

#: hand-drawn boxes (x, y, w, h) of the 9 objects of the Kinect frame, in meta.mat's pose order
KINECT_BOXES = (
    (720, 228, 210, 402),  # cheez-it box
    (465, 365, 167, 160),  # soup can
    (455, 95, 155, 270),  # banana
    (410, 425, 245, 190),  # drill
    (595, 268, 120, 112),  # cup (blue)
    (345, 320, 60, 98),  # plug (flat, blue)
    (565, 20, 127, 215),  # toy elephant
    (292, 193, 240, 195),  # white bottle
    (625, 315, 117, 195),  # glue bottle
)
KINECT_NAMES = (
    "cheez-it box", "soup can", "banana", "drill", "cup", "plug", "elephant", "white bottle", "glue",
)


@dataclass
class KinectFrame:
    frame: Frame
    centres: np.ndarray  # (9, 2) int x, y: each pose's translation projected
    boxes: np.ndarray  # (9, 4) float x, y, w, h


def ocid_frame(realdata: Path) -> Frame:
    rgb = read_rgb(realdata / OCID_RGB)
    instances = read_label(realdata / OCID_MASK).astype(np.int32)
    return Frame("ocid", rgb, None, instances, {}, None)


def kinect_frame(realdata: Path) -> KinectFrame:
    folder = realdata / "graspnet-kinect"
    rgb = read_rgb(folder / "color.png")
    depth = read_depth_mm(folder / "depth.png")
    meta = scipy.io.loadmat(folder / "meta.mat")
    k = meta["intrinsic_matrix"].astype(np.float64)
    poses = meta["poses"].astype(np.float64)  # (3, 4, n): camera <- object
    uvw = k @ poses[:, 3, :]
    centres = np.round(uvw[:2] / uvw[2]).T.astype(int)
    frame = Frame("graspnet-kinect", rgb, depth, np.zeros(depth.shape, np.int32), {}, k)
    return KinectFrame(frame, centres, np.asarray(KINECT_BOXES, np.float64))


# ---- support transforms -------------------------------------------------------------------------


def _darker(rgb, mask):
    return np.clip(rgb.astype(np.float32) * 0.55, 0, 255).astype(np.uint8), mask


def _white_balance(rgb, mask):  # a warm (tungsten-like) cast
    gains = np.array([1.25, 1.0, 0.7], np.float32)
    return np.clip(rgb.astype(np.float32) * gains, 0, 255).astype(np.uint8), mask


def _rotate(rgb, mask, angle: float = 35.0):
    h, w = mask.shape
    m = cv2.getRotationMatrix2D((w / 2, h / 2), angle, 1.0)
    cos, sin = abs(m[0, 0]), abs(m[0, 1])
    nw, nh = int(h * sin + w * cos), int(h * cos + w * sin)
    m[0, 2] += nw / 2 - w / 2
    m[1, 2] += nh / 2 - h / 2
    out = cv2.warpAffine(rgb, m, (nw, nh), flags=cv2.INTER_LINEAR, borderValue=(128, 128, 128))
    mk = cv2.warpAffine(mask.astype(np.uint8), m, (nw, nh), flags=cv2.INTER_NEAREST) > 0
    return out, mk


def _scale(rgb, mask, factor: float = 0.5):
    h, w = mask.shape
    size = (max(8, round(w * factor)), max(8, round(h * factor)))
    out = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
    return out, cv2.resize(mask.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST) > 0


def _blur(rgb, mask):
    return cv2.GaussianBlur(rgb, (0, 0), 2.0), mask


#: support transforms: name -> (rgb, mask) -> (rgb, mask)
TRANSFORMS: dict[str, Callable] = {
    "identity": lambda rgb, mask: (rgb, mask),
    "darker": _darker,
    "white-balance": _white_balance,
    "rotation": _rotate,
    "scale": _scale,
    "blur": _blur,
}


def instance_crop(frame: Frame, instance: int, margin: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The instance's box grown by ``margin`` of its size on each side: (rgb, mask) crops."""
    mask = frame.instances == instance
    ys, xs = np.nonzero(mask)
    h, w = mask.shape
    bw, bh = xs.max() - xs.min() + 1, ys.max() - ys.min() + 1
    x0, x1 = max(0, int(xs.min() - margin * bw)), min(w, int(xs.max() + 1 + margin * bw))
    y0, y1 = max(0, int(ys.min() - margin * bh)), min(h, int(ys.max() + 1 + margin * bh))
    return frame.rgb[y0:y1, x0:x1].copy(), mask[y0:y1, x0:x1].copy()


# ---- measures -----------------------------------------------------------------------------------


def kept_masks(proposals: Proposals, frame: Frame | None = None) -> np.ndarray:
    """(n, H, W) bool: the candidates the filter keeps, as ``sgcli propose`` runs it after ``classic``.

    With ``frame`` its depth goes to the filter (its flat-object rule, issue 13;
    a version of the code without it runs the paper's filter alone).
    """
    config = FilterConfig()
    if hasattr(config, "for_segmentator"):
        from sgcli.segment.classic import ClassicSegmentator

        config = config.for_segmentator(ClassicSegmentator.flat_min_area)
        depth = frame.depth if frame is not None else None
        intrinsics = frame.intrinsics if frame is not None else None
        keep = filter_candidates(proposals, config, depth, intrinsics).keep
    else:
        keep = filter_candidates(proposals).keep
    if len(keep) == 0:
        return np.zeros((0, proposals.height, proposals.width), bool)
    return rle_utils.decode([proposals.rles[k] for k in keep])


def ocid_best_ious(frame: Frame, masks: np.ndarray) -> np.ndarray:
    """(13,) best IoU of each ground-truth instance among ``masks``."""
    ids = [int(i) for i in np.unique(frame.instances) if i > 0]
    gt = rle_utils.encode(np.stack([frame.instances == i for i in ids]))
    if len(masks) == 0:
        return np.zeros(len(ids))
    return rle_utils.iou_matrix(rle_utils.encode(masks), gt).max(axis=0)


def embed_masks(embedder: Embedder, rgb: np.ndarray, masks: np.ndarray) -> np.ndarray:
    crops, crop_masks = masked_crops(rgb, masks, embedder.input_size, CropConfig())
    return embedder.embed(crops, crop_masks)


def ocid_selection(
    frame: Frame, masks: np.ndarray, embedder: Embedder, transform: str, **rank_options
) -> np.ndarray:
    """(13,) bool: for each instance, whether the candidate chosen for its transformed support hits it."""
    ids = [int(i) for i in np.unique(frame.instances) if i > 0]
    features = embed_masks(embedder, frame.rgb, masks)
    gt = rle_utils.encode(np.stack([frame.instances == i for i in ids]))
    ious = rle_utils.iou_matrix(rle_utils.encode(masks), gt)  # (n, 13)
    hits = np.zeros(len(ids), bool)
    for j, i in enumerate(ids):
        rgb, mask = TRANSFORMS[transform](*instance_crop(frame, i))
        support = embed_masks(embedder, rgb, mask[None])
        chosen = rank(features, prototype(support), **rank_options).chosen
        hits[j] = chosen >= 0 and ious[chosen, j] >= 0.5
    return hits


def _box_iou(a: np.ndarray, b: np.ndarray) -> float:
    ax1, ay1, bx1, by1 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw = max(0.0, min(ax1, bx1) - max(a[0], b[0]))
    ih = max(0.0, min(ay1, by1) - max(a[1], b[1]))
    inter = iw * ih
    return inter / (a[2] * a[3] + b[2] * b[3] - inter)


def kinect_cover_matrix(kinect: KinectFrame, masks: np.ndarray) -> np.ndarray:
    """(n, 9) bool: candidate covers object (its centre's 5x5 patch, no other centre, box IoU >= 0.5)."""
    n = len(masks)
    out = np.zeros((n, len(kinect.centres)), bool)
    h, w = kinect.frame.height, kinect.frame.width
    for c in range(n):
        m = masks[c]
        ys, xs = np.nonzero(m)
        if len(xs) == 0:
            continue
        box = np.array([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
        inside = []
        for x, y in kinect.centres:
            patch = m[max(0, y - 2) : min(h, y + 3), max(0, x - 2) : min(w, x + 3)]
            inside.append(bool(patch.size) and bool(patch.all()))
        inside = np.array(inside)
        if inside.sum() != 1:
            continue
        j = int(np.flatnonzero(inside)[0])
        out[c, j] = _box_iou(box, kinect.boxes[j]) >= 0.5
    return out


def kinect_selection(
    kinect: KinectFrame,
    masks: np.ndarray,
    embedder: Embedder,
    box_mask: Callable[[np.ndarray, tuple], np.ndarray],
    **rank_options,
) -> np.ndarray:
    """(9,) bool: the candidate chosen for each object's box support covers that object.

    ``box_mask(rgb, box)`` turns the hand box into the support mask, as ``support add --box`` does.
    """
    cover = kinect_cover_matrix(kinect, masks)
    features = embed_masks(embedder, kinect.frame.rgb, masks)
    hits = np.zeros(len(kinect.boxes), bool)
    for j, box in enumerate(kinect.boxes):
        support_mask = box_mask(kinect.frame.rgb, tuple(box))
        support = embed_masks(embedder, kinect.frame.rgb, support_mask[None])
        chosen = rank(features, prototype(support), **rank_options).chosen
        hits[j] = chosen >= 0 and cover[chosen, j]
    return hits


def rectangle_mask(rgb: np.ndarray, box: tuple) -> np.ndarray:
    """The box itself as the mask (what ``support add --box`` did without SAM before issue 13)."""
    x, y, w, h = box
    out = np.zeros(rgb.shape[:2], bool)
    out[max(0, int(round(y))) : int(round(y + h)), max(0, int(round(x))) : int(round(x + w))] = True
    return out


def kinect_best_box_ious(kinect: KinectFrame, masks: np.ndarray) -> np.ndarray:
    """(9,) per object: the best box IoU of a candidate holding its centre patch and no other centre."""
    best = np.zeros(len(kinect.centres))
    h, w = kinect.frame.height, kinect.frame.width
    for m in masks:
        ys, xs = np.nonzero(m)
        if len(xs) == 0:
            continue
        box = np.array([xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1], float)
        inside = [
            bool(m[max(0, y - 2) : min(h, y + 3), max(0, x - 2) : min(w, x + 3)].all())
            for x, y in kinect.centres
        ]
        if sum(inside) == 1:
            j = inside.index(True)
            best[j] = max(best[j], _box_iou(box, kinect.boxes[j]))
    return best


def grabcut_mask(rgb: np.ndarray, box: tuple) -> np.ndarray:
    """What ``support add --box`` does without SAM since issue 13."""
    from sgcli.support import grabcut_box_mask

    return grabcut_box_mask(rgb, box)
