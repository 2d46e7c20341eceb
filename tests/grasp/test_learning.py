"""The heads learn: on a tiny in-memory scene set the angle head follows the object.

Each frame is a table with one box (a raised rectangle) at a random
orientation; its grasps close across the box's short side. The angle head,
trained a few epochs with ground-truth heatmaps, must predict the grasp's
angle on held-out boxes (orientations and positions the training set did not
draw) and turn its prediction with the box: the same scene rotated by 90
degrees gives an angle 90 degrees apart. A head that ignores its input (the
collapse of issue 11) predicts the same angle on both and fails; the untrained
head is checked to fail the same floors.

The floors are shares over 48 held-out boxes, set below the lowest share
measured over 10 training seeds, 1 and 2 threads and torch's default, AVX2 and
AVX-512 kernels (docs/reproduce.md has the table): a trained network's weights
differ between CPUs, so no assertion here depends on one run's exact bins.
``SGCLI_TEST_SEED`` picks the seed (docs/reproduce.md: the command that runs
these tests over seeds, threads and kernels).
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
from tests.conftest import training_seed

SIZE = 64  # frames are SIZE x SIZE, the tiny preset's grid
FX = 300.0
#: a preset small enough to train in seconds: the real UNet and training code, small widths. The
#: angle UNet at (8, 16, 32) stayed on its plateau (loss ratio 0.97) for 1 of 14 seeds; at
#: (16, 32, 64) it left it for every seed measured (docs/experiments/grasp.md)
TINY = HeadsPreset("tiny", (4, 8, 16), (16, 32, 64), (8, 16, 32), SIZE, 3e-3, 8, 4.0)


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


#: epochs of 192 frames (24 steps each): the angle head leaves its plateau after 150-250 steps
EPOCHS = 30
#: the code's defaults (FSG-Net's targets and augmentation, the loss on the labelled pixels: with
#: one object a frame, the same pixels as the graspable ones); the demo flips instead
RECIPE = {"augmentation": "fsg", "loss_region": "labelled"}


def train_boxes(out, seed: int, epochs: int = EPOCHS, n_frames: int = 192, **options) -> HeadsCheckpoint:
    scenes = BoxScenes(n_frames, seed=seed)
    samples = [Sample(k, 1, -1) for k in scenes.frames]
    with mock.patch.dict(PRESETS, {"tiny": TINY}):
        return train_heads(
            scenes, samples, None, out, "tiny", epochs, heads=("angle",), heatmap="gt", seed=seed,
            bins=Bins(width_max=150.0, width_unit="mm"), dataset_name="boxes", **options,
        )  # fmt: skip


@pytest.fixture(scope="module")
def box_heads(tmp_path_factory, training_threads):
    return train_boxes(tmp_path_factory.mktemp("boxes") / "heads.pt", training_seed(), **RECIPE)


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


#: held-out boxes: their own orientations and positions (a generator the training never used)
HELD_OUT = 48
#: the floors on the held-out shares (chance: 3 of 18 bins lie within 15 degrees, 1/6; a head
#: that ignores its input turns by 0); the lowest shares measured are in docs/reproduce.md
RIGHT_FLOOR = 0.7
TURNED_FLOOR = 0.7


def held_out_shares(checkpoint: HeadsCheckpoint) -> tuple[float, float]:
    """(right, turned) over :data:`HELD_OUT` boxes: *right* the share of predictions within 15
    degrees (its bin or the next) of the box's grasp angle, over the boxes and their turned
    copies; *turned* the share of boxes whose prediction turns 90 degrees within 30 with the box."""
    rng = np.random.default_rng(10_000)
    right = turned = 0
    for _ in range(HELD_OUT):
        theta = float(rng.uniform(-math.pi / 2, math.pi / 2))
        cx, cy = (float(v) for v in rng.uniform(26.0, 38.0, 2))
        frame = box_frame("held-out", theta, cx, cy)
        turned_frame = rotated_90(frame)
        a, b = predicted_angle(checkpoint, frame), predicted_angle(checkpoint, turned_frame)
        right += angle_apart(a, float(frame.grasps.rects[0, 2])) <= 15.0 + 1e-6
        right += angle_apart(b, float(turned_frame.grasps.rects[0, 2])) <= 15.0 + 1e-6
        turned += abs(angle_apart(a, b) - 90.0) <= 30.0 + 1e-6
    return right / (2 * HELD_OUT), turned / HELD_OUT


def test_the_angle_loss_falls_and_the_held_out_angles_improve(box_heads):
    losses = box_heads.losses["angle"]
    # measured: the last epoch's loss 0.26-0.36 of the first's; on the plateau 0.97
    assert losses[-1] < 0.6 * losses[0], losses
    assert "angle" not in box_heads.collapsed
    near = [v["within_30"] for v in box_heads.validation["angle"]]
    # chance: 5 of 18 bins lie within 30 degrees (0.28)
    assert near[-1] > 0.8 and near[-1] > near[0] + 0.2, near


def test_the_angle_head_turns_with_the_object(box_heads):
    right, turned = held_out_shares(box_heads)
    print(f"held-out shares: right {right:.3f}, turned {turned:.3f} (seed {training_seed()}, "
          f"{torch.get_num_threads()} thread(s), {torch.backends.cpu.get_cpu_capability()})")
    assert right >= RIGHT_FLOOR and turned >= TURNED_FLOOR, (right, turned)


def test_an_untrained_head_fails_the_floors():
    # the floors can fail: the same measure on the heads before any step
    torch.manual_seed(training_seed())
    untrained = HeadsCheckpoint(TINY, Bins(width_max=150.0, width_unit="mm"), "boxes", "gt")
    untrained.state["angle"] = untrained.model("angle").state_dict()  # one network for every call
    right, turned = held_out_shares(untrained)
    print(f"untrained: right {right:.3f}, turned {turned:.3f}")
    assert right < RIGHT_FLOOR and turned < TURNED_FLOOR, (right, turned)
