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


def training_seed() -> int:
    """The seed of the tests that train a network: ``SGCLI_TEST_SEED`` (default 0).

    Their assertions hold for every seed with a margin measured across seeds, thread counts and
    CPU kernels (docs/reproduce.md has the command that checks it): a trained network's weights
    differ between CPUs, so no test of learning asserts one run's exact outcome."""
    return int(os.environ.get("SGCLI_TEST_SEED", "0"))


def _torch_threads(n: int):
    """Set torch's intra-op thread count for a fixture's life, then restore it."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(n)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def training_threads():
    """The torch thread count of a module that trains: ``OMP_NUM_THREADS`` when set (the
    learning tests' floors are measured at 1 and 2), else one (a busy 2-core runner starves a
    thread pool)."""
    yield from _torch_threads(int(os.environ.get("OMP_NUM_THREADS") or 1))


@pytest.fixture(scope="module")
def reproducible_torch():
    """For a module that compares two runs of the same computation: one intra-op torch thread
    (a sum split over another thread count is rounded otherwise) and torch's deterministic
    algorithms (an op without one raises instead of differing from run to run)."""
    import torch

    deterministic = torch.are_deterministic_algorithms_enabled()
    torch.use_deterministic_algorithms(True)
    yield from _torch_threads(1)
    torch.use_deterministic_algorithms(deterministic)


@pytest.fixture(scope="module")
def one_thread():
    """One intra-op torch thread for a module: its tensors are small, and a busy 2-core runner
    starves a thread pool (seen: 42 s instead of 12 s)."""
    yield from _torch_threads(1)


@pytest.fixture(scope="session")
def synth_root(tmp_path_factory) -> Path:
    """A small synthetic GraspNet-layout dataset shared by the tests (read-only)."""
    from sgcli.datasets.synth import SynthConfig, generate_synthetic

    root = tmp_path_factory.mktemp("synth") / "graspnet"
    generate_synthetic(
        root, SynthConfig(scenes=6, frames=3, classes=8, width=160, height=120, seed=0)
    )
    return root
