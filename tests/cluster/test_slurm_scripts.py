"""Batch scripts, the submission record and what resume resubmits (no cluster: dry runs; the
real cluster runs in tests/slurm)."""

from __future__ import annotations

import json
import subprocess

import pytest
from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.cluster.env import shard_from_env, stop_on_sigterm
from sgcli.cluster.slurm import (
    Resources,
    Submission,
    array_spec,
    per_stage,
    submit_unfinished,
    write_submission,
)
from sgcli.cluster.targets import build_target
from sgcli.errors import ConfigError

runner = CliRunner()


def test_array_spec_and_per_stage_settings():
    assert array_spec(range(4)) == "0-3"
    assert array_spec([5, 2, 6, 9], max_running=2) == "2,5-6,9%2"
    assert per_stage("time", ["2:00:00", "propose=12:00:00"]) == {"": "2:00:00", "propose": "12:00:00"}
    with pytest.raises(ConfigError, match="'proposal' is not a stage"):
        per_stage("time", ["proposal=1:00:00"])
    resources = Resources({"time": {"": "1:00:00", "propose": "9:00:00"}, "gres": {"propose": "gpu:1"}})
    assert resources.for_stage("propose") == {"time": "9:00:00", "gres": "gpu:1"}
    assert resources.for_stage("score") == {"time": "1:00:00"}


def test_scripts_carry_the_settings_and_one_log_per_task(tmp_path):
    target = build_target("demo", {"DEMO_DIR": "d"}, environ={})
    resources = Resources({"partition": {"": "gpu"}, "account": {"": "lab"}, "gres": {"": "gpu:1", "synth": ""},
                           "mem": {"": "16G"}, "cpus-per-task": {"": "4"}, "time": {"propose": "12:00:00"}},
                          extra=("--constraint=a100",), max_running=3)  # fmt: skip
    sub = write_submission(target, tmp_path / "jobs", 16, resources, sgcli=["python3", "-m", "sgcli"], workdir=tmp_path)
    propose = (tmp_path / "jobs" / "propose.sbatch").read_text()
    for line in ("--array=0-15%3", "--partition=gpu", "--account=lab", "--gres=gpu:1", "--mem=16G",
                 "--cpus-per-task=4", "--time=12:00:00", "--constraint=a100", "--requeue",
                 f"--output={tmp_path}/jobs/logs/propose-%A_%a.log", f"--chdir={tmp_path}"):  # fmt: skip
        assert f"#SBATCH {line}\n" in propose, line
    assert '--shard "${SLURM_ARRAY_TASK_ID}"/16' in propose
    assert f'touch {tmp_path}/jobs/done/propose."${{SLURM_ARRAY_TASK_ID}}"' in propose
    synth = (tmp_path / "jobs" / "synth.sbatch").read_text()
    assert "--gres" not in synth and "--time" not in synth and "--array" not in synth
    assert f"--output={tmp_path}/jobs/logs/synth-%j.log" in synth
    # a valid bash script
    subprocess.run(["bash", "-n", str(tmp_path / "jobs" / "propose.sbatch")], check=True)
    loaded = Submission.load(tmp_path / "jobs")
    assert [s.name for s in loaded.steps] == [s.name for s in sub.steps] and loaded.shards == 16
    with pytest.raises(ConfigError, match="already holds a submission"):
        write_submission(target, tmp_path / "jobs", 16, resources)


def test_unfinished_tasks_and_steps_are_what_is_submitted(tmp_path):
    sub = write_submission(build_target("demo", {}, environ={}), tmp_path / "jobs", 4, Resources(), workdir=tmp_path)
    every = submit_unfinished(sub, dry_run=True)
    assert [(j["step"], j["array"], j["dependency"]) for j in every] == [
        ("synth", None, None), ("propose", "0-3", "<synth>"), ("score", None, "<propose>"),
        ("train-heads", None, "<score>"), ("evaluate", None, "<train-heads>"),
    ]  # fmt: skip
    sub.done_folder.mkdir()
    for step, task in (("synth", None), ("propose", 0), ("propose", 2), ("propose", 3)):
        sub.marker(step, task).touch()
    again = submit_unfinished(sub, dry_run=True)
    # synth finished: propose task 1 alone, without a dependency; the rest after it
    assert [(j["step"], j["array"], j["dependency"]) for j in again] == [
        ("propose", "1", None), ("score", None, "<propose>"), ("train-heads", None, "<score>"), ("evaluate", None, "<train-heads>"),
    ]  # fmt: skip
    assert "--array=1" in again[0]["command"]


def test_submit_cli_dry_run_json_and_bad_input(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = runner.invoke(app, ["slurm", "submit", "demo", "--shards", "3", "--out", "j", "--dry-run", "--json",
                                 "--time", "1:00:00", "--gres", "propose=gpu:1"])  # fmt: skip
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["dry_run"] and [j["id"] for j in data["jobs"]] == [None] * 5 and data["jobs"][1]["array"] == "0-2"
    assert "#SBATCH --gres=gpu:1" in (tmp_path / "j" / "propose.sbatch").read_text()
    for args, needle in [
        (["submit", "graspnet10i", "--dry-run"], "GRASPNET_ROOT is not set"),
        (["submit", "demo", "--set", "DEMO_DIR", "--dry-run"], "--set DEMO_DIR: expected NAME=VALUE"),
        (["submit", "demo", "--shards", "0", "--out", "k", "--dry-run"], "--shards 0"),
        (["submit", "demo", "--time", "scoring=1:00:00", "--dry-run"], "'scoring' is not a stage"),
        (["status", "nowhere"], "nowhere/submission.json: not found"),
    ]:
        monkeypatch.delenv("GRASPNET_ROOT", raising=False)
        out = runner.invoke(app, ["slurm", *args])
        assert out.exit_code == 2, (args, out.output)
        assert needle in out.output.replace("\n", ""), (args, out.output)
        assert "Traceback" not in out.output


def test_shard_from_the_job_array_environment():
    assert shard_from_env({}) is None
    env = {"SLURM_ARRAY_TASK_ID": "3", "SLURM_ARRAY_TASK_COUNT": "8", "SLURM_ARRAY_TASK_MIN": "0", "SLURM_ARRAY_TASK_MAX": "7"}
    assert shard_from_env(env) == (3, 8)
    # a rerun of one task (--array=3) is an array of one: its count is not the shard count
    with pytest.raises(ConfigError, match="--shard 3/N"):
        shard_from_env({**env, "SLURM_ARRAY_TASK_COUNT": "1", "SLURM_ARRAY_TASK_MIN": "3", "SLURM_ARRAY_TASK_MAX": "3"})
    with pytest.raises(ConfigError, match="is not 0-7"):
        shard_from_env({**env, "SLURM_ARRAY_TASK_ID": "8", "SLURM_ARRAY_TASK_MIN": "1", "SLURM_ARRAY_TASK_MAX": "8"})


def test_sigterm_becomes_an_exit_143_inside_the_block():
    import os
    import signal

    with pytest.raises(SystemExit) as stopped:
        with stop_on_sigterm():
            os.kill(os.getpid(), signal.SIGTERM)  # the handler runs before the next line
            raise AssertionError("SIGTERM did not stop the block")
    assert stopped.value.code == 143
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL


def test_a_step_pending_on_finished_steps_is_active_not_stopped():
    from sgcli.cluster.slurm import job_state

    # just after `score` completes, `train-heads` still reads PENDING(Dependency): not stopped
    assert job_state([("PENDING", "Dependency")], working=False, before=["done"]) == "active"
    # the step before it stopped (failed, cancelled): it never runs
    assert job_state([("PENDING", "Dependency")], working=False, before=["stopped"]) == "stopped"
    assert job_state([("PENDING", "DependencyNeverSatisfied")], working=False, before=["done"]) == "stopped"
    assert job_state([("RUNNING", "None")], working=True, before=["done"]) == "active"
    assert job_state([("PENDING", "Priority")], working=False, before=["done"]) == "active"
    assert job_state([("PENDING", "Dependency")], working=True, before=["active"]) == "active"
