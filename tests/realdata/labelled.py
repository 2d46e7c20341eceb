"""Real RGB-D frames with instance labels as a yardstick for the robot path (issue 25).

Shared by ``tests/realdata/test_labelled.py`` and ``benchmarks/bench_realframes.py``.
The frames are every labelled RGB-D view under ``realdata`` (docs/propose.md
names them): the GraspNet-1Billion scene in the reader's layout
(``graspnet-scene0000``: Kinect and RealSense views, real ``rect`` grasp
labels) and the M2T2 lab frames (``m2t2/NN``: RealSense, object names).

Measures, per frame, through :class:`sgcli.Pipeline` as a user calls it (the
weight-free default ``classic`` + ``handcrafted`` unless told):

- **proposal recall**: objects whose best kept candidate has mask IoU >= 0.5
  and >= 0.75 with the instance label;
- **right object**: for each object, a one-shot support made of *another*
  frame's picture of it (its ground-truth mask there: the same object id in
  GraspNet's other view, the same name in the other M2T2 frame), or of the
  same frame where the object appears in no other; the chosen candidate is
  right when its IoU with the object's label is >= 0.5;
- **grasp success** (frames with rect labels): the returned grasp against the
  target's labelled rectangles by A_semGR's rule (exact IoU >= 0.25, angle
  within 30 degrees), counted over every object and over the right choices;
- **"no grasp fits" refusals**: right when no labelled grasp of the target
  opens narrower than the stroke (in metres, measured as the pipeline
  measures its own), wrong otherwise;
- seconds per stage (propose once per frame; choose + grasp per object).

The same measures on ground-truth masks (:func:`first_grasps_on_truth`)
judge the grasp rule alone: the first grasp of each labelled object's true mask.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.imageio import read_depth_mm, read_label, read_rgb
from sgcli.geometry.camera import object_height, reproject, table_plane
from sgcli.metrics.grasping import grasp_hits
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.supports import SupportPicture

GRASPNET = "graspnet-scene0000"
M2T2 = "m2t2"


@dataclass
class LabelledFrame:
    """One real frame: its pixels and labels, each instance's identity across frames."""

    key: str
    frame: Frame
    identity: dict[int, str]  # instance id -> an object name shared by frames of the same object


def labelled_frames(realdata: Path) -> list[LabelledFrame]:
    """Every labelled RGB-D frame under ``realdata`` (module docstring), in a fixed order."""
    frames = []
    root = realdata / GRASPNET
    if root.is_dir():
        dataset = GraspNetDataset(root)
        for ref in dataset.frame_refs("real"):
            frame = dataset.load(ref.key)
            # the label is object id + 1: the object id names the object in every view
            ids = {int(i): f"graspnet-object-{int(i) - 1}" for i in np.unique(frame.instances) if i > 0}
            frames.append(LabelledFrame(f"{GRASPNET}/{ref.key}", frame, ids))
    for folder in sorted((realdata / M2T2).glob("[0-9][0-9]")):
        k = json.loads((folder / "K.json").read_text())
        K = np.array([[k["fx"], 0.0, k["cx"]], [0.0, k["fy"], k["cy"]], [0.0, 0.0, 1.0]])
        meta = json.loads((folder / "meta.json").read_text())
        instances = read_label(folder / "label.png").astype(np.int32)
        present = set(np.unique(instances).tolist()) - {0}
        names = {int(i): v["name"] for i, v in meta["instances"].items() if int(i) in present}
        frame = Frame(f"{M2T2}/{folder.name}", read_rgb(folder / "rgb.png"), read_depth_mm(folder / "depth.png"),
                      instances, {}, K)  # fmt: skip
        frames.append(LabelledFrame(frame.key, frame, names))
    return frames


def best_ious(frame: Frame, rles: list[dict]) -> dict[int, float]:
    """Each instance's best IoU with a kept candidate (COCO RLEs)."""
    ids = sorted(set(np.unique(frame.instances).tolist()) - {0})
    if not rles:
        return dict.fromkeys(ids, 0.0)
    truth = rle_utils.encode(np.stack([frame.instances == i for i in ids]))
    best = rle_utils.iou_matrix(rles, truth).max(axis=0)
    return {i: float(b) for i, b in zip(ids, best)}


def support_for(frames: list[LabelledFrame], at: int, instance: int) -> tuple[SupportPicture, str]:
    """A one-shot support of ``frames[at]``'s ``instance``: its picture in another frame (the first
    frame holding the same object), else in its own frame; and where it came from."""
    name = frames[at].identity[instance]
    for j, other in enumerate(frames):
        if j == at:
            continue
        for i, n in other.identity.items():
            if n == name:
                return SupportPicture(other.frame.rgb, other.frame.instances == i), other.key
    return SupportPicture(frames[at].frame.rgb, frames[at].frame.instances == instance), "same frame"


def narrowest_label_m(frame: Frame, instance: int, plane) -> float:
    """The narrowest labelled grasp of an instance in metres (NaN: none measurable)."""
    gt = frame.grasps.rects[frame.grasps.instance_ids == instance]
    if not len(gt):
        return float("nan")
    height = object_height(frame.depth, frame.intrinsics, frame.instances == instance, plane) if plane else None
    camera = reproject(gt, frame.depth, frame.intrinsics, plane=plane, heights=height)
    widths = camera.width[camera.valid]
    return float(widths.min()) if len(widths) else float("nan")


@dataclass
class ObjectResult:
    frame: str
    instance: int
    name: str
    support_from: str
    best_iou: float
    chosen_iou: float
    found: bool
    refused: bool  # "no grasp of the target fits the gripper"
    labelled: bool  # the frame has rect labels for this object
    grasp_hit: bool | None  # A_semGR on the real labels (None: no labels)
    narrowest_label_m: float
    seconds: float

    @property
    def right(self) -> bool:
        return self.chosen_iou >= 0.5


@dataclass
class FrameResult:
    key: str
    candidates: int
    propose_seconds: float
    objects: list[ObjectResult] = field(default_factory=list)


def run_frames(frames: list[LabelledFrame], pipeline, max_opening: float = 0.08) -> list[FrameResult]:
    """The robot path on every object of every frame (module docstring)."""
    results = []
    for at, lf in enumerate(frames):
        f = lf.frame
        started = time.perf_counter()
        proposed = pipeline.proposed(f.rgb, f.depth, f.intrinsics)
        propose_seconds = time.perf_counter() - started
        candidates, plane = proposed
        ious = best_ious(f, list(candidates.rles))
        fr = FrameResult(lf.key, len(candidates), propose_seconds)
        for instance in sorted(lf.identity):
            support, source = support_for(frames, at, instance)
            started = time.perf_counter()
            result = pipeline.grasp(f.rgb, f.depth, f.intrinsics, [support], proposed=proposed)
            seconds = time.perf_counter() - started
            truth = rle_utils.encode((f.instances == instance)[None])
            chosen_iou = float(rle_utils.iou_matrix([result.mask_rle], truth)[0, 0]) if result.mask_rle else 0.0
            gt = f.grasps.rects[f.grasps.instance_ids == instance]
            refused = result.reason is not None and "fits the gripper" in result.reason
            hit = None
            if len(gt):
                hit = result.grasp_px is not None and not refused and grasp_hits(result.grasp_px, gt)[1]
            fr.objects.append(ObjectResult(
                lf.key, instance, lf.identity[instance], source, ious[instance],
                chosen_iou, result.found, refused, bool(len(gt)), hit,
                narrowest_label_m(f, instance, plane) if len(gt) else float("nan"), seconds,
            ))  # fmt: skip
        results.append(fr)
    return results


def first_grasps_on_truth(frames: list[LabelledFrame], pipeline) -> list[tuple[str, int, bool | None, bool]]:
    """The grasp rule alone: (frame, instance, A_semGR hit or None when refused, refused
    wrongly) of the first grasp on each rect-labelled object's ground-truth mask."""
    out = []
    for lf in frames:
        f = lf.frame
        if not len(f.grasps.rects):
            continue
        plane = table_plane(f.depth, f.intrinsics, (f.instances == 0) & np.isfinite(f.depth), seed=0)
        for instance in sorted(lf.identity):
            gt = f.grasps.rects[f.grasps.instance_ids == instance]
            if not len(gt):
                continue
            mask = f.instances == instance
            rect = pipeline.first_grasp_on_mask(f.depth, f.intrinsics, mask, plane)
            narrow = narrowest_label_m(f, instance, plane)
            if rect is None:
                out.append((lf.key, instance, None, bool(np.isfinite(narrow) and narrow <= pipeline.max_opening)))
            else:
                out.append((lf.key, instance, bool(grasp_hits(rect, gt)[1]), False))
    return out
