"""Reading camera intrinsics and depth images given on the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import scipy.io

from sgcli.datasets.imageio import check_depth_factor, read_depth_mm
from sgcli.errors import DataError


def read_intrinsics(path: Path) -> np.ndarray:
    """A 3x3 camera matrix from ``K.json``, a GraspNet ``meta.mat`` or ``camK.npy``.

    JSON forms: ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, ``{"K": [[...]]}`` or
    ``{"fx": ..., "fy": ..., "cx": ..., "cy": ...}``.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: intrinsics file not found; pass --intrinsics K.json, meta.mat or camK.npy")
    try:
        if path.suffix == ".mat":
            meta = scipy.io.loadmat(str(path))
            if "intrinsic_matrix" not in meta:
                raise DataError(f"{path}: no intrinsic_matrix in this .mat file; pass GraspNet's meta .mat")
            K = np.asarray(meta["intrinsic_matrix"], np.float64)
        elif path.suffix == ".npy":
            K = np.asarray(np.load(path), np.float64)
        else:
            data = json.loads(path.read_text())
            if isinstance(data, dict) and {"fx", "fy", "cx", "cy"} <= set(data):
                K = np.array([[data["fx"], 0, data["cx"]], [0, data["fy"], data["cy"]], [0, 0, 1]], np.float64)
            else:
                K = np.asarray(data["K"] if isinstance(data, dict) and "K" in data else data, np.float64)
    except DataError:
        raise
    except Exception as exc:  # json, scipy and numpy raise many types
        raise DataError(f"{path}: not readable intrinsics ({str(exc).splitlines()[0][:100]})") from None
    if K.shape != (3, 3):
        raise DataError(f"{path}: intrinsics of shape {K.shape}, expected a 3x3 matrix")
    check_intrinsics(K, path)
    return K


def check_intrinsics(K: np.ndarray, source: Path | str, size: tuple[int, int] | None = None) -> None:
    """Refuse a camera matrix that is not one: non-finite entries, focal lengths that are not
    positive, a last row other than ``[0, 0, 1]`` or zeros under the diagonal (a transposed
    matrix has the principal point there), or, given the image ``size`` (height, width), a
    principal point outside the image."""
    shown = np.round(K, 3).tolist()
    if not np.isfinite(K).all() or not (K[0, 0] > 0 and K[1, 1] > 0):
        raise DataError(f"{source}: intrinsics {shown} need finite entries and positive fx, fy; pass the camera's calibration")
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or K[1, 0] != 0:
        raise DataError(
            f"{source}: intrinsics {shown} are not a camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
            "(transposed?); pass it row by row"
        )
    if size is not None:
        height, width = size
        cx, cy = float(K[0, 2]), float(K[1, 2])
        if not (0 <= cx <= width and 0 <= cy <= height):
            raise DataError(
                f"{source}: principal point ({cx:g}, {cy:g}) px lies outside the {width}x{height} image; "
                "pass the calibration of this camera at this resolution"
            )


def depth_factor_of(path: Path) -> float | None:
    """The depth units per metre an intrinsics file states (GraspNet meta.mat's ``factor_depth``), or None."""
    path = Path(path)
    if path.suffix != ".mat" or not path.is_file():
        return None
    try:
        meta = scipy.io.loadmat(str(path))
    except Exception:  # read_intrinsics names an unreadable file
        return None
    if "factor_depth" not in meta:
        return None
    value = float(np.asarray(meta["factor_depth"], np.float64).reshape(-1)[0])
    return value if np.isfinite(value) and value > 0 else None


def resolve_depth_factor(given: float | None, intrinsics: Path, default: float = 1000.0) -> float:
    """``--depth-factor``: the one given, else the intrinsics file's (meta.mat), else ``default``;
    a given one that contradicts the file's is refused (the grasp would be at the wrong depth)."""
    if given is not None:
        check_depth_factor(given)
    stated = depth_factor_of(intrinsics)
    if given is not None and stated is not None and not np.isclose(given, stated):
        raise DataError(
            f"{intrinsics}: states factor_depth {stated:g} depth units per metre, but --depth-factor is {given:g}; "
            f"drop --depth-factor (or pass {stated:g})"
        )
    return given if given is not None else stated if stated is not None else default


#: the depths a tabletop RGB-D camera sees, metres: a median outside is a unit error
PLAUSIBLE_DEPTH_M = (0.1, 10.0)


def load_npy(path: Path, dtype, fix: str, what: str = ".npy file") -> np.ndarray:
    """A ``.npy`` array (never a pickle) as ``dtype``; a file numpy cannot read is a DataError
    naming the file and ``fix``."""
    try:
        return np.asarray(np.load(path, allow_pickle=False), dtype)
    except (OSError, ValueError, TypeError) as exc:
        raise DataError(f"{path}: not a readable {what} ({' '.join(str(exc).split())[:120]}); {fix}") from None


def read_depth(path: Path, factor: float = 1000.0) -> np.ndarray:
    """Depth in metres from a uint16 png (millimetres / ``factor``) or a float ``.npy`` in metres."""
    path = Path(path)
    check_depth_factor(factor)
    if path.suffix == ".npy":
        if not path.is_file():
            raise DataError(f"{path}: depth file not found")
        depth = load_npy(path, np.float32, "pass HxW float metres", "depth .npy")
        if depth.ndim != 2:
            raise DataError(f"{path}: depth of shape {depth.shape}, expected HxW metres")
        depth[~(np.isfinite(depth) & (depth > 0))] = np.nan  # holes: zero, negative, NaN or inf
    else:
        depth = read_depth_mm(path, factor)
    if not np.isfinite(depth).any():
        # a frame without one valid depth gives no grasp position: refuse it rather than return
        # a grasp whose 3-D point is unknown
        raise DataError(
            f"{path}: no valid depth (every value is zero, negative or not finite); "
            "pass the registered depth (uint16 png in mm, or .npy in metres)"
        )
    median = float(np.nanmedian(depth))
    low, high = PLAUSIBLE_DEPTH_M
    if not low <= median <= high:
        unit = "a .npy holds metres" if path.suffix == ".npy" else f"--depth-factor {factor:g} png units per metre"
        raise DataError(
            f"{path}: median depth {median:.4g} m, outside the {low:g}-{high:g} m a tabletop camera sees: "
            f"probably another unit ({unit}); convert it or pass the right --depth-factor"
        )
    return depth
