"""Held-out figures of one head, and the check that it learned something.

Training holds out a seeded part of the training split's frames
(``sgcli.grasp.train``) and, after every epoch, runs the head on them (no
augmentation):

- ``quality``: ``peak_on_target``, the share of samples whose decoded peak
  (the pixels at or above 95 % of the foreground probability's maximum, as the
  decoder takes them) is centred on a graspable target pixel; ``iou``, the IoU
  of argmax-graspable pixels with the target's; ``iou_top``, the IoU of as
  many highest-probability pixels as the target has graspable ones (no
  threshold: ``iou`` stays 0 while the probabilities, weighed against a
  background of over 99 % of the frame, never pass 0.5, however well they
  rank the pixels); ``spread``, the mean standard deviation of the foreground
  probability over the frame;
- ``angle`` and ``width``: ``accuracy``, the share of graspable target pixels
  whose argmax class is the target's (width: among the non-background classes,
  as the decoder reads it); ``angle`` also ``within_30``, the share whose bin
  centre is less than 30 degrees from the target bin's (A_semGR's angle
  tolerance: neighbouring bins count, as the grasps of an object spread over
  several).

A head has **collapsed** when its output does not follow the input: the
quality head's foreground probability is flat over every frame
(``spread`` < 1e-4), or the angle / width head gives one class on every
graspable pixel of every held-out frame while the targets there hold several.
"""

from __future__ import annotations

import numpy as np
import torch

from sgcli.grasp.decode import PEAK_FRACTION, softmax
from sgcli.grasp.targets import item_index

FLAT_SPREAD = 1e-4


def _logits(net: torch.nn.Module, inputs: torch.Tensor, device) -> np.ndarray:
    net.eval()
    with torch.inference_mode():
        return net(inputs[None].to(device))[0].float().cpu().numpy()


def head_figures(net: torch.nn.Module, head: str, items, device) -> tuple[dict, str | None]:
    """Figures of ``head`` on held-out items ``(inputs, quality, angle, width)`` (tensors), and the
    collapse reason (None when the head follows its input)."""
    target_index, graspable_index = item_index(head), item_index("quality")
    hits, inter, union, spreads, correct, total, near = 0, 0, 0, [], 0, 0, 0
    inter_top, union_top = 0, 0
    predicted, wanted = set(), set()
    for item in items:
        inputs, graspable = item[0], item[graspable_index].numpy() > 0
        target = item[target_index].numpy()
        logits = _logits(net, inputs, device)
        if head == "quality":
            p = softmax(logits)[1]
            spreads.append(float(p.std()))
            peak = p >= PEAK_FRACTION * p.max()
            ys, xs = np.nonzero(peak)
            cy, cx = int(round(ys.mean())), int(round(xs.mean()))
            hits += bool(graspable[cy, cx])
            fg = logits.argmax(axis=0) == 1
            inter += int((fg & graspable).sum())
            union += int((fg | graspable).sum())
            size = int(graspable.sum())
            if size:
                top = np.zeros(p.size, dtype=bool)
                top[np.argpartition(p.ravel(), -size)[-size:]] = True
                top = top.reshape(p.shape)
                inter_top += int((top & graspable).sum())
                union_top += int((top | graspable).sum())
            continue
        if head == "width":
            logits = logits.copy()
            logits[0] = -np.inf  # the decoder never reads the background class
        classes = logits.argmax(axis=0)[graspable]
        correct += int((classes == target[graspable]).sum())
        if head == "angle":  # bins are 180/n degrees: the class distance modulo n, in degrees
            n_bins = logits.shape[0]
            apart = np.abs(classes - target[graspable]) % n_bins
            near += int((np.minimum(apart, n_bins - apart) * 180.0 / n_bins < 30.0).sum())
        total += int(graspable.sum())
        predicted.update(np.unique(classes).tolist())
        wanted.update(np.unique(target[graspable]).tolist())
    n = max(len(items), 1)
    if head == "quality":
        spread = float(np.mean(spreads)) if spreads else 0.0
        figures = {
            "peak_on_target": hits / n,
            "iou": inter / union if union else 0.0,
            "iou_top": inter_top / union_top if union_top else 0.0,
            "spread": spread,
        }
        flat = spreads and max(spreads) < FLAT_SPREAD
        return figures, "foreground probability flat over every frame" if flat else None
    figures = {"accuracy": correct / total if total else 0.0}
    if head == "angle":
        figures["within_30"] = near / total if total else 0.0
    if len(predicted) == 1 and len(wanted) > 1:
        return figures, f"one class ({next(iter(predicted))}) on every graspable pixel, targets hold {len(wanted)}"
    return figures, None


def score_of(head: str, figures: dict) -> float:
    """The figure the best epoch is chosen by."""
    return figures["peak_on_target"] + 1e-3 * figures["iou"] if head == "quality" else figures["accuracy"]
