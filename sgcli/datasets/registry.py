"""The dataset registry: name -> reader class (one line per dataset)."""

from __future__ import annotations

import os
from pathlib import Path

from sgcli.datasets.base import Dataset
from sgcli.datasets.graspnet import GraspNetDataset
from sgcli.datasets.ocid import OcidDataset
from sgcli.errors import ConfigError

DATASETS: dict[str, type[Dataset]] = {
    "graspnet": GraspNetDataset,
    "ocid": OcidDataset,
}

#: environment variable holding each dataset's default root
ROOT_ENV = {"graspnet": "GRASPNET_ROOT", "ocid": "OCID_ROOT"}


def open_dataset(
    name: str, root: Path, camera: str | None = None, split_file: Path | None = None
) -> Dataset:
    """Build the reader registered under ``name``.

    ``camera`` applies to datasets recorded with several cameras (GraspNet) and
    is ignored by the others.
    """
    if name not in DATASETS:
        raise ConfigError(f"unknown dataset {name!r}; choose one of {', '.join(DATASETS)}")
    reader = DATASETS[name]
    if reader.cameras and camera is not None:
        return reader(root, camera=camera, split_file=split_file)
    return reader(root, split_file=split_file)


def resolve_root(name: str, root: Path | None) -> Path:
    """``--root``, else the dataset's environment variable (``GRASPNET_ROOT``, ``OCID_ROOT``)."""
    if root is not None:
        return Path(root)
    env = ROOT_ENV.get(name)
    value = os.environ.get(env) if env else None
    if not value:
        raise ConfigError(f"no dataset root for {name}: pass --root DIR or set {env}")
    return Path(value)
