"""Shared fixtures: paths to ../shared/realdata and small synthetic datasets."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """``../shared`` beside the repository (``SGCLI_SHARED`` overrides)."""
    return Path(os.environ.get("SGCLI_SHARED", REPO.parent / "shared"))


@pytest.fixture(scope="session")
def realdata() -> Path:
    path = shared_dir() / "realdata"
    if not path.is_dir():
        pytest.fail(f"{path} is missing: the tests need ../shared/realdata beside the repository")
    return path


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op torch thread for a module: its tensors are small, and a busy 2-core runner
    starves a thread pool (seen: 42 s instead of 12 s)."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    """A small synthetic GraspNet-layout dataset shared by the tests (read-only)."""
    from sgcli.datasets.synth import SynthConfig, generate_synthetic

    root = tmp_path_factory.mktemp("synth") / "graspnet"
    generate_synthetic(
        root, SynthConfig(scenes=6, frames=3, classes=8, width=160, height=120, seed=0)
    )
    return root
