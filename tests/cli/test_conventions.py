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


def fixed_choices():
    """(command, option, names) of every option with a fixed set of values, from their owners."""
    from sgcli.datasets.graspnet import CAMERAS
    from sgcli.datasets.ocid import GRASP_ASSIGNMENTS
    from sgcli.datasets.registry import DATASETS
    from sgcli.fewshot.registry import EMBEDDERS
    from sgcli.geometry.matching import IOU_MODES
    from sgcli.grasp.heads import PRESETS
    from sgcli.grasp.train import HEATMAP_SOURCES, KEEP, LOSS_REGIONS
    from sgcli.segment.candidate_filter import PLANE_FILLS
    from sgcli.segment.registry import SAM_ENCODER_AUTOCAST, SAM_MODELS, SEGMENTATORS
    from sgcli.stages.evaluate import MIOU_CLASSES, SKIPPED_PAIRS
    from sgcli.structures.episodes import SUPPORT_MODES

    dataset_commands = (["propose"], ["score"], ["train-heads"], ["evaluate"], ["show"], ["data", "info"], ["data", "episodes"])
    rows = []
    for command in dataset_commands:
        rows += [(command, "dataset", DATASETS), (command, "--camera", CAMERAS), (command, "--grasp-assignment", GRASP_ASSIGNMENTS)]
    for command in (["propose"], ["score"], ["train-heads"], ["evaluate"], ["show"], ["grasp"]):
        rows.append((command, "--segmentator", SEGMENTATORS))
    for command in (["score"], ["train-heads"], ["evaluate"], ["show"], ["grasp"]):
        rows.append((command, "--embedder", EMBEDDERS))
    for command in (["score"], ["evaluate"], ["show"], ["data", "episodes"]):
        rows.append((command, "--support-mode", SUPPORT_MODES))
    for command in (["propose"], ["grasp"], ["support", "add"]):
        rows.append((command, "--sam-model", SAM_MODELS))
    rows += [
        (["propose"], "--plane-fill", PLANE_FILLS),
        (["propose"], "--sam-encoder-autocast", SAM_ENCODER_AUTOCAST),
        (["train-heads"], "--preset", PRESETS),
        (["train-heads"], "--heatmap", HEATMAP_SOURCES),
        (["train-heads"], "--keep", KEEP),
        (["train-heads"], "--loss-region", LOSS_REGIONS),
        (["evaluate"], "--iou-mode", IOU_MODES),
        (["evaluate"], "--miou-classes", MIOU_CLASSES),
        (["evaluate"], "--skipped-pairs", SKIPPED_PAIRS),
    ]
    return rows


def test_help_lists_the_choices_their_owners_define():
    for command, option, names in fixed_choices():
        text = invoke([*command, "--help"], env={"COLUMNS": "250"}).output
        row = next((line for line in text.splitlines() if f" {option} " in line or f" {option}," in line), "")
        assert f"<{'|'.join(names)}>" in row, (command, option, row)


def test_completion_offers_the_choices_and_can_be_installed():
    for command, option, names in fixed_choices():
        if option == "dataset":
            words, offered = ["sgcli", *command, ""], list(names)
        else:
            words, offered = ["sgcli", *command, "graspnet", option, ""], list(names)
            if command in (["grasp"], ["support", "add"]):
                words.remove("graspnet")
        env = {"_SGCLI_COMPLETE": "complete_bash", "COMP_WORDS": " ".join(words), "COMP_CWORD": str(len(words) - 1)}
        state.quiet = state.debug = False
        result = runner.invoke(app, [], prog_name="sgcli", env=env)
        assert result.output.split() == offered, (command, option, result.output)
    assert "--install-completion" in invoke(["--help"], env={"COLUMNS": "200"}).output


def test_a_value_outside_the_choices_is_a_usage_error(synth_root, tmp_path):
    for args in (["--iou-mode", "polygon"], ["--miou-classes", "some"], ["--skipped-pairs", "keep"], ["--embedder", "clip"]):
        result = invoke(["evaluate", "graspnet", "--root", synth_root, "--cache", tmp_path, "--split", "seen", *args])
        assert result.exit_code == 2 and f"'{args[1]}' is not one of" in " ".join(result.output.replace("│", " ").split()), args
    assert not (tmp_path / "graspnet-kinect").exists()


def test_sam_model_names_match_sams_own_table():
    from sgcli.segment.registry import SAM_ENCODER_AUTOCAST, SAM_MODELS
    from sgcli.segment.sam import ENCODER_AUTOCAST, MODELS

    assert SAM_MODELS == tuple(MODELS)
    assert SAM_ENCODER_AUTOCAST == tuple(ENCODER_AUTOCAST)
