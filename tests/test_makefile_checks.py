"""The paper targets check every variable they need at once, and that each path exists (issue 17)."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
NEEDS = ("GRASPNET_ROOT", "OCID_ROOT", "SAM_CKPT", "PMF_CKPT")


def make(target: str, **variables: str) -> subprocess.CompletedProcess:
    if shutil.which("make") is None:
        pytest.skip("no make on PATH")
    env = {k: v for k, v in os.environ.items() if k not in NEEDS}
    args = ["make", "-s", "-C", str(REPO), target, *(f"{k}={v}" for k, v in variables.items())]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)


def test_paper_names_everything_missing_in_one_message(tmp_path):
    result = make("paper")  # nothing set: stops before any work
    assert result.returncode != 0
    (line,) = [line for line in result.stderr.splitlines() if "***" in line]
    for name in NEEDS:
        assert f"{name} is not set" in line
    weights = tmp_path / "sam.pth"
    weights.write_bytes(b"")
    result = make("check-paper", GRASPNET_ROOT=str(tmp_path), SAM_CKPT=str(weights), PMF_CKPT=str(tmp_path / "no.pth"))
    (line,) = [line for line in result.stderr.splitlines() if "***" in line]
    assert f"PMF_CKPT={tmp_path / 'no.pth'} does not exist" in line and "OCID_ROOT is not set" in line
    assert "GRASPNET_ROOT" not in line and "SAM_CKPT" not in line


def test_a_target_with_every_path_present_passes_its_check(tmp_path):
    weights = tmp_path / "w.pth"
    weights.write_bytes(b"")
    result = make("check-ocid", OCID_ROOT=str(tmp_path), SAM_CKPT=str(weights), PMF_CKPT=str(weights))
    assert result.returncode == 0, result.stderr
