"""``sgcli slurm``: a Makefile target as SLURM jobs (submit, status, wait, resume)."""

from __future__ import annotations

import json
import shlex
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated

import typer
from rich.table import Table

from sgcli.cli._console import console
from sgcli.cli.options import DebugOpt, JsonOpt, QuietOpt
from sgcli.cluster.slurm import (
    Resources,
    Submission,
    per_stage,
    resume,
    status,
    submit_unfinished,
    wait,
    write_submission,
)
from sgcli.cluster.targets import TARGETS, VARIABLES, build_target
from sgcli.errors import ConfigError, SgcliError

app = typer.Typer(help="Run a Makefile target (demo, graspnet10i, graspnet-grasp, ocid, paper) as SLURM jobs.",
                  no_args_is_help=True)  # fmt: skip

SLURM = "sbatch settings (VALUE for every stage, or STAGE=VALUE for one)"
FolderArg = Annotated[Path, typer.Argument(help="The submission folder `sgcli slurm submit` wrote (its --out).")]
StageOpt = Annotated[list[str] | None, typer.Option(help="As sbatch takes it.", rich_help_panel=SLURM, show_default=False)]


def _variables(values: list[str]) -> dict[str, str]:
    out = {}
    for value in values:
        name, sep, rest = value.partition("=")
        if not sep:
            raise ConfigError(f"--set {value}: expected NAME=VALUE, e.g. --set GRASPNET_ROOT=/data/graspnet")
        out[name] = rest
    return out


def _print_submitted(submission: Submission, submitted: list[dict], as_json: bool, dry_run: bool) -> None:
    if as_json:
        typer.echo(json.dumps({"folder": str(submission.folder), "target": submission.target,
                               "shards": submission.shards, "dry_run": dry_run, "jobs": submitted}, indent=2))  # fmt: skip
        return
    if not submitted:
        console.print(f"{submission.folder}: every step has finished; nothing to submit", markup=False)
        return
    table = Table(title=f"{submission.target}: {'not submitted (dry run)' if dry_run else 'submitted'}")
    for column in ("step", "job", "array", "after"):
        table.add_column(column)
    for job in submitted:
        table.add_row(job["step"], job["id"] or "-", job["array"] or "", job["dependency"] or "")
    console.print(table)
    if dry_run:
        for job in submitted:
            console.print(job["command"], markup=False, highlight=False, soft_wrap=True)
    console.print(f"scripts and logs in {submission.folder}; `sgcli slurm status {submission.folder}`",
                  markup=False, highlight=False, soft_wrap=True)  # fmt: skip


@app.command("submit")
def submit(
    target: Annotated[str, typer.Argument(help=f"A Makefile target: {', '.join(TARGETS)}.")],
    set_: Annotated[list[str] | None, typer.Option("--set", help=f"NAME=VALUE of a target variable ({', '.join(VARIABLES)}); else the environment, else the Makefile's default.", show_default=False)] = None,
    shards: Annotated[int, typer.Option(help="propose shards: tasks of the job array.")] = 16,
    out: Annotated[Path | None, typer.Option(help="Submission folder: scripts, logs, job ids (default: slurm/<target>-<UTC time>).", show_default=False)] = None,
    partition: StageOpt = None,
    account: StageOpt = None,
    time: StageOpt = None,
    cpus_per_task: StageOpt = None,
    mem: StageOpt = None,
    gres: Annotated[list[str] | None, typer.Option(help="e.g. gpu:1.", rich_help_panel=SLURM, show_default=False)] = None,
    qos: StageOpt = None,
    sbatch_arg: Annotated[list[str] | None, typer.Option(help="Another sbatch argument for every step, verbatim (--constraint=a100).", rich_help_panel=SLURM, show_default=False)] = None,
    max_running: Annotated[int | None, typer.Option(help="At most this many propose tasks at once (the array's %).", rich_help_panel=SLURM, show_default=False)] = None,
    requeue: Annotated[bool, typer.Option(help="Requeue a preempted task or one on a failed node.", rich_help_panel=SLURM)] = True,
    sgcli_command: Annotated[str | None, typer.Option("--sgcli", help="How the jobs run sgcli (default: this Python with -m sgcli).", show_default=False)] = None,
    dry_run: Annotated[bool, typer.Option(help="Write the scripts, print the sbatch commands, submit nothing.")] = False,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Write the batch scripts of a target and submit them: propose as a job array, the rest chained."""
    given = {"partition": partition, "account": account, "time": time, "cpus-per-task": cpus_per_task,
             "mem": mem, "gres": gres, "qos": qos}  # fmt: skip
    resources = Resources({k: per_stage(k, v) for k, v in given.items() if v}, tuple(sbatch_arg or ()), max_running, requeue)
    built = build_target(target, _variables(set_ or []))
    folder = out or Path("slurm") / f"{target}-{datetime.now(timezone.utc):%Y%m%d-%H%M%S}"
    submission = write_submission(built, folder, shards, resources, shlex.split(sgcli_command) if sgcli_command else None)
    _print_submitted(submission, submit_unfinished(submission, dry_run), as_json, dry_run)


@app.command("resume")
def resume_command(
    folder: FolderArg,
    dry_run: Annotated[bool, typer.Option(help="Print what would be submitted, submit nothing.")] = False,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Resubmit the tasks and steps of a submission that did not finish (cancelled, failed, timed out)."""
    submission = Submission.load(folder)
    _print_submitted(submission, resume(submission, dry_run), as_json, dry_run)


def _print_status(submission: Submission, steps, as_json: bool) -> None:
    if as_json:
        typer.echo(json.dumps({"folder": str(submission.folder), "target": submission.target,
                               "done": all(s.state == "done" for s in steps),
                               "steps": [asdict(s) for s in steps]}, indent=2))  # fmt: skip
        return
    table = Table(title=f"{submission.target} in {submission.folder}")
    for column in ("step", "state", "tasks done", "unfinished", "jobs", "scheduler"):
        table.add_column(column)
    for s in steps:
        tasks = "" if s.tasks is None else f"{s.tasks_done}/{s.tasks}"
        table.add_row(s.name, s.state, tasks, ",".join(map(str, s.unfinished)), ",".join(s.jobs), s.detail)
    console.print(table)


@app.command("status")
def status_command(folder: FolderArg, as_json: JsonOpt = False, quiet: QuietOpt = False, debug: DebugOpt = False) -> None:
    """Each step of a submission: done, active in the queue, or stopped without finishing."""
    submission = Submission.load(folder)
    _print_status(submission, status(submission), as_json)


@app.command("wait")
def wait_command(
    folder: FolderArg,
    timeout: Annotated[float | None, typer.Option(help="Give up after this many seconds.", show_default=False)] = None,
    poll: Annotated[float, typer.Option(help="Seconds between looks at the queue.")] = 5.0,
    as_json: JsonOpt = False,
    quiet: QuietOpt = False,
    debug: DebugOpt = False,
) -> None:
    """Wait until a submission has finished (exit 0) or stopped short (exit 2: resume it)."""
    submission = Submission.load(folder)
    steps = wait(submission, timeout, poll)
    _print_status(submission, steps, as_json)
    stopped = [s for s in steps if s.state != "done"]
    if stopped:
        first = stopped[0]
        what = f"tasks {','.join(map(str, first.unfinished))} of " if first.unfinished else ""
        raise SgcliError(
            f"{submission.folder}: {what}step {first.name} stopped without finishing ({first.detail or first.state}); "
            f"its log is in {submission.logs}; `sgcli slurm resume {submission.folder}` resubmits what is unfinished"
        )
