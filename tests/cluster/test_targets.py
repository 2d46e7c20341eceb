"""The targets sgcli slurm submits are the Makefile's: the same commands in the same order."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from sgcli.cluster.targets import TARGETS, build_target
from sgcli.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]
PAPER_VARIABLES = {"GRASPNET_ROOT": "/data/gn", "SAM_CKPT": "/ck/sam.pth", "PMF_CKPT": "/ck/pmf.pth", "OCID_ROOT": "/data/ocid"}


def make_commands(target: str, variables: dict[str, str]) -> list[tuple[str, ...]]:
    """The sgcli calls ``make <target>`` runs, printed by ``SGCLI="echo sgcli"`` (the install step skipped)."""
    stamp = "/nonexistent/sgcli-stamp"
    out = subprocess.run(
        ["make", "-s", "-C", str(REPO), "-o", stamp, f"STAMP={stamp}", "SGCLI=echo sgcli", target,
         *[f"{k}={v}" for k, v in variables.items()]],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return [tuple(line.split()[1:]) for line in out.stdout.splitlines() if line.startswith("sgcli ")]


@pytest.mark.skipif(shutil.which("make") is None, reason="needs make")
@pytest.mark.parametrize("target", sorted(TARGETS))
def test_every_target_runs_what_make_runs(target, tmp_path):
    # the paper targets check that their paths exist (one message for all): give them real ones
    paths = {k: tmp_path / v.strip("/") for k, v in PAPER_VARIABLES.items()}
    for key, path in paths.items():
        path.parent.mkdir(parents=True, exist_ok=True)
        path.touch() if key.endswith("CKPT") else path.mkdir()
    variables = {k: str(v) for k, v in paths.items()} | {"DEMO_EPISODES": "7", "EPISODES": "33", "CACHE": "/scratch/c"}
    expected = make_commands(target, variables)
    assert len(expected) > 3
    built = build_target(target, variables, environ={})
    assert built.commands() == expected
    # every step runs after the one before it, or (paper's OCID chain) starts a chain of its own
    names = [s.name for s in built.steps]
    assert len(set(names)) == len(names)
    for step in built.steps:
        assert all(names.index(a) < names.index(step.name) for a in step.after)
        assert step.sharded == (step.stage == "propose")


def test_paper_chains():
    steps = {s.name: s for s in build_target("paper", PAPER_VARIABLES, environ={}).steps}
    # the second GraspNet chain writes into the first one's shard files and embeddings: it waits for all of it
    assert steps["graspnet-grasp.propose"].after == ("graspnet10i.evaluate",)
    assert steps["ocid.propose"].after == ()
    assert steps["graspnet-grasp.score-2"].after == ("graspnet-grasp.train-heads",)


def test_variables_come_from_set_then_environment_then_default():
    demo = build_target("demo", {"DEMO_DIR": "/x"}, environ={"DEMO_DIR": "/env", "DEMO_EPISODES": "9"})
    assert demo.variables["DEMO_DIR"] == "/x" and demo.variables["DEMO_EPISODES"] == "9"
    assert demo.variables["DEMO_SCENES"] == "16"
    assert demo.step("propose").commands == (("propose", "graspnet", "--root", "/x/graspnet", "--cache", "/x/cache"),)
    with pytest.raises(ConfigError, match="GRASPNET_ROOT is not set: the folder holding GraspNet-1B"):
        build_target("graspnet10i", {"SAM_CKPT": "s", "PMF_CKPT": "p"}, environ={})
    with pytest.raises(ConfigError, match="--set DEMO_DIRS: not a variable"):
        build_target("demo", {"DEMO_DIRS": "/x"}, environ={})
    with pytest.raises(ConfigError, match="target 'papers'"):
        build_target("papers", {}, environ={})
