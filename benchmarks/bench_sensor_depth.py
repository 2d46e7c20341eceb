"""How the synthetic default's depth compares with real sensors' (issue 26 item 3).

Per camera, on the real labelled frames of ``../shared/realdata`` (GraspNet-1Billion
scene_0000's Kinect Azure and RealSense D435 views, the M2T2 RealSense frames) and on
frames of ``sgcli synth`` (its default sensor model, ``sgcli/datasets/synth/frame.py``):

- the share of pixels without depth, in all and by distance to the nearest label edge
  (a change of instance id, the table's included): 0-2, 2-5, 5-10 and over 10 pixels,
  scaled to a 1280-pixel-wide frame so that frames of other sizes compare;
- the depth noise on the table: the robust standard deviation (1.4826 x MAD) of the
  table pixels' distances to the table plane (``sgcli.geometry.camera.table_plane``,
  RANSAC), millimetres, beside the table's median depth (noise grows with distance).

Usage::

    python benchmarks/bench_sensor_depth.py [--shared ../shared] [--synth-scenes 4]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sgcli.datasets.graspnet import GraspNetDataset  # noqa: E402
from sgcli.datasets.synth import SynthConfig, generate_synthetic  # noqa: E402
from sgcli.geometry.camera import back_project, table_plane  # noqa: E402
from tests.realdata import labelled as L  # noqa: E402

#: distance bands to the nearest label edge, pixels of a 1280-wide frame
BANDS = ((0, 2), (2, 5), (5, 10), (10, 10**6))


def edge_distance(instances: np.ndarray) -> np.ndarray:
    """(H, W) pixels to the nearest change of instance id, scaled to a 1280-wide frame."""
    edges = np.zeros(instances.shape, bool)
    edges[:, 1:] |= instances[:, 1:] != instances[:, :-1]
    edges[1:] |= instances[1:] != instances[:-1]
    distance = cv2.distanceTransform((~edges).astype(np.uint8), cv2.DIST_L2, 5)
    return distance * (1280.0 / instances.shape[1])


def measure(depth: np.ndarray, instances: np.ndarray, K: np.ndarray) -> dict:
    valid = np.isfinite(depth) & (depth > 0)
    distance = edge_distance(instances)
    out = {"missing": float(1 - valid.mean())}
    for lo, hi in BANDS:
        band = (distance >= lo) & (distance < hi)
        out[f"{lo}-{hi}"] = float(1 - valid[band].mean()) if band.any() else float("nan")
    table = (instances == 0) & valid & (distance >= 10)
    plane = table_plane(depth, K, table, seed=0)
    if plane is None:
        out["noise_mm"], out["table_m"] = float("nan"), float("nan")
    else:
        points = back_project(depth, K, table)
        residual = plane.height(points)
        out["noise_mm"] = float(1.4826 * np.median(np.abs(residual - np.median(residual))) * 1000)
        out["table_m"] = float(np.median(depth[table]))
    return out


def _mean(values: list[float]) -> float:
    """The mean of the finite values (NaN: none, e.g. no table plane found)."""
    finite = [v for v in values if np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def camera_of(key: str) -> str:
    if key.startswith("m2t2"):
        return "RealSense D435 (M2T2)"
    return "Kinect Azure (GraspNet)" if "scene_0000/" in key else "RealSense D435 (GraspNet)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=ROOT.parent / "shared")
    parser.add_argument("--synth-scenes", type=int, default=4)
    args = parser.parse_args()
    rows: dict[str, list[dict]] = {}
    for lf in L.labelled_frames(args.shared / "realdata"):
        f = lf.frame
        rows.setdefault(camera_of(lf.key), []).append(measure(f.depth, f.instances, f.intrinsics))
    with tempfile.TemporaryDirectory() as tmp:
        generate_synthetic(Path(tmp) / "ds", SynthConfig(scenes=args.synth_scenes, frames=2, seed=0))
        dataset = GraspNetDataset(Path(tmp) / "ds")
        for ref in dataset.frame_refs():
            f = dataset.load(ref.key)
            rows.setdefault("sgcli synth (default sensor)", []).append(measure(f.depth, f.instances, f.intrinsics))
    bands = [f"{lo}-{hi}" for lo, hi in BANDS]
    print("| camera | frames | missing | " + " | ".join(f"{b} px" if hi < 10**6 else ">10 px" for b, (lo, hi) in zip(bands, BANDS))
          + " | table noise (mm) | table depth (m) |")  # fmt: skip
    print("|---" * (6 + len(bands)) + "|")
    for camera, found in rows.items():
        mean = {k: _mean([r[k] for r in found]) for k in found[0]}
        cells = [f"{100 * mean['missing']:.1f} %", *(f"{100 * mean[b]:.1f} %" for b in bands),
                 f"{mean['noise_mm']:.2f}", f"{mean['table_m']:.2f}"]  # fmt: skip
        print(f"| {camera} | {len(found)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
