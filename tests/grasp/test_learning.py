"""The heads learn: on a tiny in-memory scene set the angle head follows the object.

Each frame is a table with one box (a raised rectangle) at a random
orientation; its grasps close across the box's short side. The angle head,
trained a few epochs with ground-truth heatmaps, must turn its prediction
with the box: the same scene rotated by 90 degrees gives an angle 90 degrees
apart (within one bin). A head that ignores its input (the collapse of
issue 11) predicts the same angle on both and fails.
"""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
import pytest
import torch

from sgcli.grasp.bins import Bins
from sgcli.grasp.checkpoint import HeadsCheckpoint
from sgcli.grasp.heads import PRESETS, HeadsPreset
from sgcli.grasp.targets import WorkGrid, head_inputs
from sgcli.grasp.train import Sample, train_heads
from sgcli.structures.frame import Frame, Grasps
from sgcli.structures.proposals import soft_heatmap

SIZE = 64  # frames are SIZE x SIZE, the tiny preset's grid
FX = 300.0
#: a preset small enough to train in seconds: the real UNet and training code, tiny widths
TINY = HeadsPreset("tiny", (4, 8, 16), (8, 16, 32), (8, 16, 32), SIZE, 3e-3, 8, 4.0)


def box_frame(key: str, theta: float, cx: float, cy: float, length: float = 26.0, thickness: float = 8.0) -> Frame:
    """A table at 0.6 m with one box 3 cm high whose long side points along ``theta``."""
    ys, xs = np.mgrid[0:SIZE, 0:SIZE].astype(np.float64)
    along = (xs - cx) * math.cos(theta) - (ys - cy) * math.sin(theta)
    across = (xs - cx) * math.sin(theta) + (ys - cy) * math.cos(theta)
    box = (np.abs(along) <= length / 2) & (np.abs(across) <= thickness / 2)
    depth = np.where(box, 0.57, 0.60).astype(np.float32)
    instances = box.astype(np.int32)
    # Grasps across the short side (closing perpendicular to the long axis), along the box.
    grasp_theta = float(np.arctan2(np.sin(theta + math.pi / 2), np.cos(theta + math.pi / 2)))
    grasp_theta = (grasp_theta + math.pi / 2) % math.pi - math.pi / 2
    offsets = np.linspace(-length / 3, length / 3, 7)
    rects = np.array(
        [[cx + t * math.cos(theta), cy - t * math.sin(theta), grasp_theta, thickness + 8.0, (thickness + 8.0) / 2]
         for t in offsets],
        np.float32,
    )  # fmt: skip
    grasps = Grasps(rects, np.ones(len(rects), np.int64), np.full(len(rects), 0.5, np.float32))
    rgb = np.zeros((SIZE, SIZE, 3), np.uint8)
    intrinsics = np.array([[FX, 0, SIZE / 2], [0, FX, SIZE / 2], [0, 0, 1.0]])
    return Frame(key, rgb, depth, instances, {1: 1}, intrinsics, grasps)


class BoxScenes:
    """A FrameSource of box frames (``load(key)``)."""

    def __init__(self, n: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        self.frames = {
            f"box/{i:03d}": box_frame(f"box/{i:03d}", float(rng.uniform(-math.pi / 2, math.pi / 2)),
                                      float(rng.uniform(22, 42)), float(rng.uniform(22, 42)))
            for i in range(n)
        }  # fmt: skip

    def load(self, key: str) -> Frame:
        return self.frames[key]


#: 30 epochs of 192 frames (480 steps): the angle head leaves its plateau after 150-250 steps
#: (docs/grasp.md); 20 epochs of 96 frames left it turning wrongly on 2 of the 4 boxes
EPOCHS = 30
#: the code's defaults (FSG-Net's targets and augmentation, the loss on the labelled pixels: with
#: one object a frame, the same pixels as the graspable ones); the demo flips instead
RECIPE = {"augmentation": "fsg", "loss_region": "labelled"}


def train_boxes(out, epochs: int = EPOCHS, n_frames: int = 192, **options) -> HeadsCheckpoint:
    scenes = BoxScenes(n_frames, seed=0)
    samples = [Sample(k, 1, -1) for k in scenes.frames]
    with mock.patch.dict(PRESETS, {"tiny": TINY}):
        return train_heads(
            scenes, samples, None, out, "tiny", epochs, heads=("angle",), heatmap="gt", seed=0,
            bins=Bins(width_max=150.0, width_unit="mm"), dataset_name="boxes", **options,
        )  # fmt: skip


@pytest.fixture(scope="module")
def box_heads(tmp_path_factory, one_thread):
    # one torch thread: the trained weights (and so the figures asserted) do not depend on the
    # runner's core count
    return train_boxes(tmp_path_factory.mktemp("boxes") / "heads.pt", **RECIPE)


def predicted_angle(checkpoint: HeadsCheckpoint, frame: Frame) -> float:
    """The angle head's bin centre at the box centre (radians)."""
    grid = WorkGrid.for_frame(SIZE, SIZE, checkpoint.preset.long_side)
    heat = soft_heatmap(frame.class_mask(1))
    inputs = torch.from_numpy(head_inputs(frame.depth, heat, grid))[None]
    net = checkpoint.model("angle").eval()
    with torch.inference_mode():
        logits = net(inputs)[0].numpy()
    centre = frame.grasps.rects[len(frame.grasps.rects) // 2]
    gx, gy = int(round(centre[0] * grid.scale)), int(round(centre[1] * grid.scale))
    return float(checkpoint.bins.angle_centre(int(np.argmax(logits[:, gy, gx]))))


def rotated_90(frame: Frame) -> Frame:
    """The frame turned 90 degrees counter-clockwise (as displayed), its grasps turned alike."""
    depth, instances = np.rot90(frame.depth).copy(), np.rot90(frame.instances).copy()
    rects = frame.grasps.rects.copy()
    x, y = rects[:, 0].copy(), rects[:, 1].copy()
    rects[:, 0], rects[:, 1] = y, SIZE - 1 - x
    rects[:, 2] = (rects[:, 2] + math.pi / 2 + math.pi / 2) % math.pi - math.pi / 2
    grasps = Grasps(rects, frame.grasps.instance_ids, frame.grasps.scores)
    return Frame(frame.key + "-r90", frame.rgb, depth, instances, frame.instance_classes, frame.intrinsics, grasps)


def angle_apart(a: float, b: float) -> float:
    """|a - b| modulo 180 degrees, in degrees."""
    return abs(math.degrees(math.remainder(a - b, math.pi)))


def test_the_angle_loss_falls_and_the_held_out_angles_improve(box_heads):
    losses = box_heads.losses["angle"]
    assert losses[-1] < 0.8 * losses[0], losses
    assert "angle" not in box_heads.collapsed
    near = [v["within_30"] for v in box_heads.validation["angle"]]
    # chance: 5 of 18 bins lie within 30 degrees (0.28); the first epoch is below it
    assert near[-1] > 0.5 and near[-1] > near[0] + 0.2, near


def test_the_angle_head_turns_with_the_object(box_heads):
    wrong = []
    for theta_deg in (10.0, 35.0, -50.0, 70.0):
        frame = box_frame("test", math.radians(theta_deg), 32.0, 32.0)
        turned = rotated_90(frame)
        a, b = predicted_angle(box_heads, frame), predicted_angle(box_heads, turned)
        wanted = float(frame.grasps.rects[0, 2])
        # its own bin or the next, and 90 degrees apart within one 10-degree bin
        if angle_apart(a, wanted) > 15.0 + 1e-6 or abs(angle_apart(a, b) - 90.0) > 10.0 + 1e-6:
            wrong.append((theta_deg, round(math.degrees(a)), round(math.degrees(b))))
    assert not wrong, wrong
