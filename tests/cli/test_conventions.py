"""The CLI's shared vocabulary: one option name per idea, env vars in one place, --quiet anywhere."""

from __future__ import annotations

from typer.testing import CliRunner

from sgcli.cli import app
from sgcli.cli._console import state

runner = CliRunner()


def invoke(args, env=None):
    state.quiet = state.debug = False  # the callbacks set the process-wide flags
    return runner.invoke(app, [str(a) for a in args], env=env)


def test_cache_env_var_and_quiet_after_the_command(synth_root, tmp_path):
    result = invoke(["propose", "graspnet", "--root", synth_root, "--limit", 2, "--quiet"], env={"SGCLI_CACHE": str(tmp_path)})
    assert result.exit_code == 0, result.output
    assert (tmp_path / "graspnet-kinect" / "candidates-classic.h5").is_file()
    assert "propose classic" not in result.output  # no bar with --quiet
    assert state.quiet


def test_every_command_shows_the_shared_options():
    for command in (["propose"], ["score"], ["train-heads"], ["evaluate"], ["show"], ["data", "info"], ["cache", "ls"]):
        result = invoke([*command, "--help"], env={"COLUMNS": "200"})
        assert result.exit_code == 0, result.output
        assert "SGCLI_CACHE" in result.output, command
        assert "--quiet" in result.output and "--debug" in result.output, command
    for command in (["score"], ["train-heads"], ["evaluate"], ["show"], ["grasp"]):
        text = invoke([*command, "--help"], env={"COLUMNS": "200"}).output
        assert "--embedder" in text, command
        assert "--out" in text or command == ["score"], command  # score writes into the cache only
    grasp_help = invoke(["grasp", "--help"], env={"COLUMNS": "200"}).output
    assert "--supports-dir" in grasp_help and "SGCLI_SUPPORTS" in grasp_help
    add_help = invoke(["support", "add", "--help"], env={"COLUMNS": "200"}).output
    assert "--supports-dir" in add_help


def test_an_option_of_another_backend_is_refused(synth_root, tmp_path):
    result = invoke(["propose", "graspnet", "--root", synth_root, "--cache", tmp_path, "--points-per-side", 16])
    assert result.exit_code == 2
    assert "--points-per-side: an option of sam, not of classic" in " ".join(result.output.split())
    result = invoke(["score", "graspnet", "--root", synth_root, "--cache", tmp_path, "--split", "seen", "--arch", "vit_small_patch16"])
    assert result.exit_code == 2 and "--arch: an option of pmf / dino" in " ".join(result.output.split())
    assert not (tmp_path / "graspnet-kinect").exists()  # refused before any work


def test_old_option_names_still_work(synth_root, tmp_path):
    common = ["--root", synth_root, "--cache", tmp_path]
    assert invoke(["--quiet", "propose", "graspnet", *common]).exit_code == 0
    result = invoke(["--quiet", "score", "graspnet", *common, "--split", "seen", "-n", 3, "--scorer", "handcrafted"])
    assert result.exit_code == 0, result.output
    out = tmp_path / "results"
    result = invoke(["--quiet", "evaluate", "graspnet", *common, "--split", "seen", "--scorer", "handcrafted", "--output", out])
    assert result.exit_code == 0, result.output
    assert (out / "results-seen-s0.json").is_file()  # --output is --out
    result = invoke(["--quiet", "score", "graspnet", *common, "--split", "seen", "--limit-frames", 3])
    assert result.exit_code == 2  # an unknown option is still an error
