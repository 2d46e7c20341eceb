"""The dataset registry: name -> reader class (one line per dataset).

A reader's options are its constructor's parameters after ``root``
(``sgcli._registry`` states the rules). :func:`open_dataset` is the
registry's front door: the CLI passes all of its dataset options (``--camera``
to OCID too), each reader gets its own, and a name no reader takes is a
:class:`~sgcli.errors.ConfigError`.
"""

from __future__ import annotations

import os
from pathlib import Path

from sgcli._registry import select_options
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
#: where each dataset is downloaded (sgcli never downloads: the missing-root error names these)
DOWNLOAD = {
    "graspnet": "GraspNet-1Billion from https://graspnet.net/datasets.html",
    "ocid": "OCID-grasp through the link in the README of https://github.com/stefan-ainetter/grasp_det_seg_cnn "
    "(the OCID dataset it labels: https://www.acin.tuwien.ac.at/en/vision-for-robotics/software-tools/"
    "object-clutter-indoor-dataset/)",
}


def open_dataset(name: str, root: Path, **options) -> Dataset:
    """Build the reader registered under ``name``.

    Args:
        name: a key of ``DATASETS``.
        root: the dataset's root folder.
        options: the reader's keyword options (GraspNet: ``camera``,
            ``split_file``; OCID: ``split_file``, ``grasp_assignment``); None keeps the reader's
            default, and an option only another reader takes (``camera`` for
            OCID, recorded with one camera) is dropped.

    Raises:
        ConfigError: an unknown dataset, or an option no reader takes.
    """
    if name not in DATASETS:
        raise ConfigError(f"unknown dataset {name!r}; choose one of {', '.join(DATASETS)}")
    own = select_options("dataset", name, DATASETS, options)
    return DATASETS[name](root, **{k: v for k, v in own.items() if v is not None})


def resolve_root(name: str, root: Path | None) -> Path:
    """``--root``, else the dataset's environment variable (``GRASPNET_ROOT``, ``OCID_ROOT``).

    Raises:
        ConfigError: neither; one line naming both, where the data is downloaded, and how to
            try sgcli without it (``make demo``, ``sgcli synth``).
    """
    if root is not None:
        return Path(root)
    env = ROOT_ENV.get(name)
    value = os.environ.get(env) if env else None
    if not value:
        where = f"; download {DOWNLOAD[name]}" if name in DOWNLOAD else ""
        raise ConfigError(
            f"no dataset root for {name}: pass --root DIR or set {env}{where}; to try sgcli without "
            "it: `make demo`, or `sgcli synth DIR` (synthetic scenes in GraspNet-1B's layout: "
            "`sgcli propose graspnet --root DIR`)"
        )
    return Path(value)


def recorded_sources(attrs: dict):
    """The frames a cache file says it was computed from (its ``dataset``, ``camera`` and
    ``source_root`` attrs, ``sgcli.store.sources``), for ``sgcli cache verify``; None when the
    file records no root or the root cannot be read any more."""
    from sgcli.datasets.base import IMAGE_FILES
    from sgcli.errors import SgcliError
    from sgcli.store.sources import ROOT_ATTR

    root, name = str(attrs.get(ROOT_ATTR, "")), str(attrs.get("dataset", ""))
    if not root or name not in DATASETS or not Path(root).is_dir():
        return None
    try:
        dataset = open_dataset(name, Path(root), camera=str(attrs.get("camera", "")) or None)
    except SgcliError:
        return None
    return dataset.sources(IMAGE_FILES)
