"""Rotated-rectangle IoU, one prediction against many ground-truth grasps: time and agreement.

Compares, on the same pairs (GraspNet-size rectangles on a 1280 x 720 frame,
openings 10-150 px, jaws 0.3-0.7 of the opening):

- ``exact``: :func:`sgcli.geometry.exact_iou.rect_iou` (vectorised polygon clipping);
- ``raster``: :func:`sgcli.geometry.raster.raster_iou` (GG-CNN's pixel counting,
  vectorised row spans);
- ``ggcnn-loop``: GG-CNN's own procedure, a Python loop over pairs that
  rasterises both polygons (skimage.draw.polygon's rule, transcribed here:
  every pixel centre of the bounding box through O'Rourke's crossing test)
  onto a fresh canvas and counts; ``--skimage`` times the loop with
  scikit-image's ``polygon`` itself where it is installed;
- ``shapely``: shapely 2's vectorised ``intersection`` and ``area``
  (polygon construction included).

Two scenes: ``uniform`` (ground truth anywhere on the frame, most pairs
disjoint) and ``clustered`` (ground truth around the prediction, like the
target object's grasps, most pairs overlapping). GG-CNN's angle gate (it
skips pairs more than 30 degrees apart) is left out everywhere: all
methods see all pairs. Decision agreement is ``IoU > 0.25`` of exact vs
raster, over all pairs and over the pairs where either IoU is above 0.

    .venv/bin/python benchmarks/bench_iou.py --n 5000 --repeats 3
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import shapely

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from sgcli.geometry.exact_iou import rect_iou  # noqa: E402
from sgcli.geometry.raster import raster_iou  # noqa: E402
from sgcli.structures.rectangles import to_corners, wrap_angle  # noqa: E402

FRAME_W, FRAME_H = 1280, 720


def graspnet_rects(rng: np.random.Generator, n: int) -> np.ndarray:
    w = rng.uniform(10, 150, n)
    return np.stack(
        [
            rng.uniform(0, FRAME_W, n),
            rng.uniform(0, FRAME_H, n),
            rng.uniform(-math.pi / 2, math.pi / 2, n),
            w,
            rng.uniform(0.3, 0.7, n) * w,
        ],
        axis=1,
    )


def scene(name: str, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    pred = np.array([640.0, 360.0, 0.3, 80.0, 40.0])
    gt = graspnet_rects(rng, n)
    if name == "clustered":
        gt[:, 0] = pred[0] + rng.uniform(-60, 60, n)
        gt[:, 1] = pred[1] + rng.uniform(-40, 40, n)
        gt[:, 2] = wrap_angle(pred[2] + rng.uniform(-0.8, 0.8, n))
    return pred, gt


def skimage_rule_polygon(r: np.ndarray, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """skimage.draw.polygon(r, c) without shape: the pixels its crossing test keeps."""
    r0, r1 = int(max(0, r.min())), int(math.ceil(r.max()))
    c0, c1 = int(max(0, c.min())), int(math.ceil(c.max()))
    rr, cc = np.meshgrid(np.arange(r0, r1 + 1), np.arange(c0, c1 + 1), indexing="ij")
    rr, cc = rr.ravel(), cc.ravel()
    y, x = rr.astype(float), cc.astype(float)
    r_cross = np.zeros(len(x), int)
    l_cross = np.zeros(len(x), int)
    vertex = np.zeros(len(x), bool)
    x1, y1 = c[-1] - x, r[-1] - y
    for i in range(len(c)):
        x0, y0 = c[i] - x, r[i] - y
        vertex |= (np.abs(x0) < 1e-12) & (np.abs(y0) < 1e-12)
        with np.errstate(all="ignore"):
            cross = (x0 * y1 - x1 * y0) / (y1 - y0)
        r_cross += ((y0 > 0) != (y1 > 0)) & (cross > 0)
        l_cross += ((y0 < 0) != (y1 < 0)) & (cross < 0)
        x1, y1 = x0, y0
    keep = vertex | ((r_cross % 2) != (l_cross % 2)) | (r_cross % 2 == 1)
    return rr[keep], cc[keep]


def ggcnn_loop(pred: np.ndarray, gt: np.ndarray, polygon) -> np.ndarray:
    """GG-CNN's GraspRectangle.iou for every pair (angle gate left out)."""
    points_pred = to_corners(pred[None])[0][:, ::-1]  # GG-CNN keeps (row, col) points
    points_gt = to_corners(gt)[:, :, ::-1]
    out = np.zeros(len(gt))
    for k in range(len(gt)):
        rr1, cc1 = polygon(points_pred[:, 0], points_pred[:, 1])
        rr2, cc2 = polygon(points_gt[k, :, 0], points_gt[k, :, 1])
        if len(rr1) == 0 or len(rr2) == 0:
            continue
        r_max = max(rr1.max(), rr2.max()) + 1
        c_max = max(cc1.max(), cc2.max()) + 1
        canvas = np.zeros((r_max, c_max))
        canvas[rr1, cc1] += 1
        canvas[rr2, cc2] += 1
        union = np.sum(canvas > 0)
        if union:
            out[k] = np.sum(canvas == 2) / union
    return out


def shapely_iou(pred: np.ndarray, gt: np.ndarray) -> np.ndarray:
    pa = shapely.polygons(to_corners(pred[None]))
    pb = shapely.polygons(to_corners(gt))
    inter = shapely.area(shapely.intersection(pa, pb))
    return inter / (shapely.area(pa) + shapely.area(pb) - inter)


def best_time(repeats: int, fn, *args) -> tuple[float, np.ndarray]:
    """Best wall time of ``fn(*args)`` over ``repeats`` runs, and its result."""
    best, result = math.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn(*args)
        best = min(best, time.perf_counter() - start)
    return best, result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=5000, help="ground-truth rectangles")
    parser.add_argument("--repeats", type=int, default=3, help="best of this many runs")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--loop-pairs", type=int, default=0, help="pairs for the GG-CNN loop (0: all)"
    )
    parser.add_argument("--skimage", action="store_true", help="also time skimage.draw.polygon")
    args = parser.parse_args()

    polygons = [("ggcnn-loop", skimage_rule_polygon)]
    if args.skimage:
        try:
            from skimage.draw import polygon as sk_polygon
        except ImportError:
            print("scikit-image is not installed: --skimage ignored")
        else:
            polygons.append(("ggcnn-skimage", sk_polygon))

    for name in ("uniform", "clustered"):
        pred, gt = scene(name, args.n, args.seed)
        loop_n = args.loop_pairs or args.n
        t_exact, exact = best_time(args.repeats, rect_iou, pred, gt)
        t_raster, raster = best_time(args.repeats, raster_iou, pred, gt)
        t_shapely, ref = best_time(args.repeats, shapely_iou, pred, gt)
        loops = []
        for label, polygon in polygons:
            t_loop, loop = best_time(1, ggcnn_loop, pred, gt[:loop_n], polygon)
            loops.append((label, t_loop * args.n / loop_n, loop))

        print(f"\n== {name}: 1 prediction vs {args.n} ground truth, 1280 x 720 ==")
        print(f"  pairs overlapping (exact IoU > 0): {int((exact > 0).sum())}")
        rows = [("exact rect_iou", t_exact), ("raster raster_iou", t_raster)]
        rows += [("shapely", t_shapely)]
        rows += [
            (f"{label} (x{args.n / loop_n:.1f} scaled)" if loop_n < args.n else label, t)
            for label, t, _ in loops
        ]
        for label, t in rows:
            print(
                f"  {label:28s} {t * 1e3:9.2f} ms  {t / args.n * 1e6:8.2f} us/pair  "
                f"{t / t_exact:8.1f} x exact"
            )
        for label, t, _ in loops:
            print(f"  {label} / raster: {t / t_raster:.1f} x")
        print(f"  exact vs shapely: max |diff| {np.abs(exact - ref).max():.2e}")
        for label, _, loop in loops:
            diff = np.abs(raster[:loop_n] - loop).max()
            print(f"  raster vs {label}: max |diff| {diff:.2e} over {loop_n} pairs")
        agree = (exact > 0.25) == (raster > 0.25)
        either = (exact > 0) | (raster > 0)
        print(
            f"  decisions IoU > 0.25, exact vs raster: agree {agree.mean():.4f} of all pairs, "
            f"{agree[either].mean() if either.any() else float('nan'):.4f} of the "
            f"{int(either.sum())} overlapping; exact {int((exact > 0.25).sum())} matches, "
            f"raster {int((raster > 0.25).sum())}"
        )


if __name__ == "__main__":
    main()
