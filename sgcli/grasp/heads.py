"""GG-CNN / FSG-Net-style UNet heads and their presets.

Three heads, each a UNet on the 2-channel input (depth, heatmap H_q), trained
on its own with cross-entropy (METHOD.md section 2):

- ``quality``: 2 classes (background / graspable point of the target);
- ``angle``: 18 classes (10-degree bins);
- ``width``: 16 classes (background + 15 bins).

Presets fix the channel widths of each head and the grid's long side:

- ``paper``: quality [4, 8, 16, 32] (the paper's), angle [32 .. 512] and width
  [16 .. 256] (FSG-Net's), long side 640 (half of a GraspNet frame; FSG-Net
  trains on 721x721 full-resolution crops, far beyond a CPU);
- ``cpu``: quality [4, 8, 16, 32], angle and width [8, 16, 32, 64], long side
  160, small enough to train the demo on 2 CPU cores in minutes; its quality
  loss weighs the graspable class 4x (an assumption for short training, see
  docs/grasp.md).

Both upsample bilinearly in the decoder (FSG-Net's ``Up``; ``upsample``
replaces it with a 2x2 transposed convolution).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import torch
from torch import nn

from sgcli.errors import ConfigError

HEADS = ("quality", "angle", "width")


@dataclass(frozen=True)
class HeadsPreset:
    name: str
    quality: tuple[int, ...]
    angle: tuple[int, ...]
    width: tuple[int, ...]
    long_side: int
    lr: float
    batch_size: int
    quality_foreground_weight: float = 1.0  # CE weight of the graspable class (paper: plain CE)
    #: how the decoder doubles its resolution: ``bilinear`` (FSG-Net's ``Up``) or ``transposed``
    #: (a 2x2 transposed convolution, sgcli before issue 11; checkpoints of then read as it)
    upsample: str = "bilinear"
    #: the learning rate over the epochs: ``constant`` (the paper preset's, and every checkpoint
    #: written before the option) or ``cosine`` (half a cosine from ``lr`` at the first epoch
    #: towards 0 at the last, set once per epoch: the last epochs' weights settle)
    lr_schedule: str = "constant"

    def widths(self, head: str) -> tuple[int, ...]:
        return getattr(self, head)

    def to_json(self) -> dict:
        return asdict(self)


PRESETS = {
    "paper": HeadsPreset("paper", (4, 8, 16, 32), (32, 64, 128, 256, 512), (16, 32, 64, 128, 256), 640, 1e-4, 4),
    # Few epochs on a CPU: weighting the rare graspable pixels (under 1 % of a frame) makes the
    # quality head leave the all-background solution sooner. The paper preset keeps plain CE.
    # Cosine decay (an sgcli choice): with a constant 3e-3 the demo's held-out angle figures swung
    # by 0.09 from one epoch to the next, so the last epoch's weights were a lottery.
    "cpu": HeadsPreset("cpu", (4, 8, 16, 32), (8, 16, 32, 64), (8, 16, 32, 64), 160, 3e-3, 8, 4.0, lr_schedule="cosine"),
}


UPSAMPLE = ("bilinear", "transposed")
LR_SCHEDULES = ("constant", "cosine")


def get_preset(name: str, upsample: str | None = None, lr_schedule: str | None = None) -> HeadsPreset:
    """A preset by name; ``upsample`` and ``lr_schedule`` replace the preset's when given."""
    if name not in PRESETS:
        raise ConfigError(f"unknown --preset {name!r}; choose one of {', '.join(PRESETS)}")
    if upsample is not None and upsample not in UPSAMPLE:
        raise ConfigError(f"unknown --upsample {upsample!r}; choose {' or '.join(UPSAMPLE)}")
    if lr_schedule is not None and lr_schedule not in LR_SCHEDULES:
        raise ConfigError(f"unknown --lr-schedule {lr_schedule!r}; choose {' or '.join(LR_SCHEDULES)}")
    preset = PRESETS[name] if upsample is None else replace(PRESETS[name], upsample=upsample)
    return preset if lr_schedule is None else replace(preset, lr_schedule=lr_schedule)


def scheduled_lr(preset: HeadsPreset, base_lr: float, epoch: int, epochs: int) -> float:
    """The learning rate of (0-based) ``epoch`` of ``epochs`` under the preset's schedule."""
    if preset.lr_schedule == "cosine" and epochs > 1:
        return base_lr * 0.5 * (1.0 + math.cos(math.pi * epoch / epochs))
    return base_lr


class _DoubleConv(nn.Sequential):
    def __init__(self, c_in: int, c_out: int, c_mid: int | None = None) -> None:
        c_mid = c_mid or c_out
        super().__init__(
            nn.Conv2d(c_in, c_mid, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_mid),
            nn.ReLU(inplace=True),
            nn.Conv2d(c_mid, c_out, 3, padding=1, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )


class UNet(nn.Module):
    """A UNet with configurable channel widths.

    Args:
        in_channels: input channels (2: depth, heatmap).
        out_channels: classes of the head.
        widths: channels at each level, shallow to deep; the input's sides must
            be multiples of ``2 ** (len(widths) - 1)``.
    """

    def __init__(
        self, in_channels: int, out_channels: int, widths: tuple[int, ...], upsample: str = "transposed"
    ) -> None:
        super().__init__()
        bilinear = upsample == "bilinear"
        # FSG-Net's bilinear UNet halves the deepest level and every upsampling stage's output
        # (its ``factor``), the weightless upsampling leaving the merge to reduce the channels.
        levels = [*widths[:-1], widths[-1] // 2 if bilinear else widths[-1]]
        self.down = nn.ModuleList()
        prev = in_channels
        for w in levels:
            self.down.append(_DoubleConv(prev, w))
            prev = w
        self.up = nn.ModuleList()
        self.merge = nn.ModuleList()
        skips = list(reversed(widths[:-1]))
        for i, w in enumerate(skips):
            if bilinear:
                out = skips[i + 1] if i + 1 < len(skips) else w  # the next skip's width; the last: w
                self.up.append(nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True))
                self.merge.append(_DoubleConv(prev + w, out, (prev + w) // 2))
                prev = out
            else:
                self.up.append(nn.ConvTranspose2d(prev, w, 2, stride=2))
                self.merge.append(_DoubleConv(2 * w, w))
                prev = w
        self.out = nn.Conv2d(prev, out_channels, 1)
        self.pool = nn.MaxPool2d(2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C, H, W) -> (B, classes, H, W) logits."""
        skips = []
        for i, block in enumerate(self.down):
            x = block(x)
            if i < len(self.down) - 1:
                skips.append(x)
                x = self.pool(x)
        for up, merge, skip in zip(self.up, self.merge, reversed(skips)):
            x = merge(torch.cat([up(x), skip], dim=1))
        return self.out(x)


def build_head(head: str, preset: HeadsPreset, n_classes: int) -> UNet:
    return UNet(2, n_classes, preset.widths(head), preset.upsample)
