"""A target as SLURM batch scripts: written, submitted, watched and resumed.

A *submission* is a folder (``--out``, default ``slurm/<target>-<UTC time>``)::

    submission.json          the target, its variables, shards, steps and every job id submitted
    <step>.sbatch            one batch script per step (``propose.sbatch`` is a job array)
    logs/<step>-%A_%a.log    one log per array task (``<step>-%j.log`` for the other steps)
    done/<step>[.<K>]        written by a step (a task K) after all its commands succeeded

The scripts carry every ``#SBATCH`` setting, so a user can also ``sbatch``
one by hand. Each step is submitted with ``--dependency=afterok:`` on the
jobs of the steps it follows; all are ``--requeue`` (a preempted task or one
on a failed node runs again) with ``--open-mode=append`` (a requeued task
adds to its log). What finished is read from ``done/``, never from the
accounting database (many clusters keep ``sacct`` off or slow): a task
cancelled, failed or timed out leaves no marker, and :func:`submit_unfinished`
submits exactly the tasks and steps without one, chained the same way. The
``propose`` tasks resume from the partial cache their killed run left
(``sgcli.store.ragged``), so a rerun task segments only what it had not
written.

Every array task passes ``--shard ${SLURM_ARRAY_TASK_ID}/N`` explicitly:
a resubmission of tasks 2 and 5 is an array of two, whose
``SLURM_ARRAY_TASK_COUNT`` is not the number of shards.
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from sgcli.cluster.targets import STAGES, Step, Target
from sgcli.errors import ConfigError, SgcliError

MANIFEST = "submission.json"
SCHEMA = "sgcli.slurm-submission/1"
#: the resource settings passed through to ``#SBATCH``, by their ``sbatch`` option
RESOURCES = ("partition", "account", "time", "cpus-per-task", "mem", "gres", "qos")
#: squeue states of a job that will still run (or is running)
ACTIVE = {"PENDING", "RUNNING", "CONFIGURING", "COMPLETING", "REQUEUED", "RESIZING", "SUSPENDED", "REQUEUE_HOLD", "REQUEUE_FED"}
#: pending reasons of a job waiting for another: it runs only if that one finishes well
WAITING = ("Dependency", "DependencyNeverSatisfied")


def per_stage(option: str, values: Sequence[str]) -> dict[str, str]:
    """``--time 2:00:00 --time propose=12:00:00`` -> ``{"": "2:00:00", "propose": "12:00:00"}``.

    A value ``STAGE=VALUE`` applies to one stage, a plain value to every stage.
    """
    out: dict[str, str] = {}
    for value in values:
        stage, sep, rest = value.partition("=")
        if sep and stage in STAGES:
            out[stage] = rest
        elif sep and re.fullmatch(r"[a-z-]+", stage):
            raise ConfigError(f"--{option} {value}: {stage!r} is not a stage; use one of {', '.join(STAGES)}, or no prefix")
        else:
            out[""] = value
    return out


@dataclass(frozen=True)
class Resources:
    """What each step asks the scheduler for.

    Attributes:
        settings: ``sbatch`` option -> {stage or "" for every stage -> value}.
        extra: more ``sbatch`` arguments, verbatim, for every step (``--constraint=a100``).
        max_running: the array's ``%`` throttle (tasks running at once), or None.
        requeue: ``--requeue`` (else ``--no-requeue``).
    """

    settings: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    extra: tuple[str, ...] = ()
    max_running: int | None = None
    requeue: bool = True

    def __post_init__(self) -> None:
        unknown = sorted(set(self.settings) - set(RESOURCES))
        if unknown:
            raise ConfigError(f"--{unknown[0]}: not a resource setting ({', '.join(RESOURCES)})")
        if self.max_running is not None and self.max_running < 1:
            raise ConfigError(f"--max-running {self.max_running}: give at least 1")

    def for_stage(self, stage: str) -> dict[str, str]:
        out = {}
        for option, values in self.settings.items():
            value = values.get(stage, values.get(""))
            if value:
                out[option] = value
        return out

    def to_json(self) -> dict:
        return {"settings": {k: dict(v) for k, v in self.settings.items()}, "extra": list(self.extra),
                "max_running": self.max_running, "requeue": self.requeue}  # fmt: skip


def array_spec(tasks: Sequence[int], max_running: int | None = None) -> str:
    """``[0, 1, 2, 3]`` -> ``0-3``; ``[2, 5, 6]`` -> ``2,5-6``; with ``%M`` when throttled."""
    parts, tasks = [], sorted(set(tasks))
    i = 0
    while i < len(tasks):
        j = i
        while j + 1 < len(tasks) and tasks[j + 1] == tasks[j] + 1:
            j += 1
        parts.append(str(tasks[i]) if i == j else f"{tasks[i]}-{tasks[j]}")
        i = j + 1
    return ",".join(parts) + (f"%{max_running}" if max_running else "")


@dataclass
class StepRecord:
    """A step of a submission: its script and every job submitted for it."""

    name: str
    stage: str
    after: list[str]
    script: str
    tasks: list[int] | None  # a sharded step's task ids (0..N-1), None for a single job
    jobs: list[dict] = field(default_factory=list)  # {"id": "1234", "array": "0-3" | None, "at": time}


@dataclass
class Submission:
    """The bookkeeping of one target's jobs (``submission.json``)."""

    folder: Path
    target: str
    variables: dict[str, str]
    shards: int
    workdir: str
    sgcli: list[str]
    resources: dict
    steps: list[StepRecord]
    created: str = ""

    # ---- files ------------------------------------------------------------------
    @property
    def logs(self) -> Path:
        return self.folder / "logs"

    @property
    def done_folder(self) -> Path:
        return self.folder / "done"

    def marker(self, step: str, task: int | None = None) -> Path:
        return self.done_folder / (step if task is None else f"{step}.{task}")

    def save(self) -> None:
        data = {"schema": SCHEMA, **{k: v for k, v in asdict(self).items() if k != "folder"}}
        tmp = self.folder / (MANIFEST + ".tmp")
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        tmp.replace(self.folder / MANIFEST)

    @classmethod
    def load(cls, folder: Path) -> Submission:
        folder = Path(folder)
        path = folder / MANIFEST
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise SgcliError(f"{path}: not found; pass the folder `sgcli slurm submit` wrote (its --out)") from None
        except ValueError as exc:
            raise SgcliError(f"{path}: not JSON ({exc}); submit the target again with another --out") from None
        if data.pop("schema", None) != SCHEMA:
            raise SgcliError(f"{path}: not a submission of this sgcli ({SCHEMA})")
        data["steps"] = [StepRecord(**s) for s in data["steps"]]
        return cls(folder=folder, **data)

    # ---- what is finished -------------------------------------------------------
    def unfinished(self, step: StepRecord) -> list[int] | bool:
        """A sharded step's tasks without their marker; for a single job, whether it lacks one."""
        if step.tasks is None:
            return not self.marker(step.name).exists()
        return [k for k in step.tasks if not self.marker(step.name, k).exists()]

    def finished(self) -> bool:
        return not any(self.unfinished(s) for s in self.steps)

    def latest_jobs(self) -> list[str]:
        return [s.jobs[-1]["id"] for s in self.steps if s.jobs]


# ---- writing --------------------------------------------------------------------
def _directives(step: Step, submission: Submission, resources: Resources) -> list[str]:
    log = submission.logs / (f"{step.name}-%A_%a.log" if step.sharded else f"{step.name}-%j.log")
    lines = [
        f"--job-name=sgcli-{submission.target}-{step.name}",
        f"--output={log}",
        "--open-mode=append",
        "--requeue" if resources.requeue else "--no-requeue",
        f"--chdir={submission.workdir}",
    ]
    if step.sharded:
        lines.append(f"--array={array_spec(range(submission.shards), resources.max_running)}")
    lines += [f"--{option}={value}" for option, value in resources.for_stage(step.stage).items()]
    lines += list(resources.extra)
    return [f"#SBATCH {shlex.quote(line)}" for line in lines]


def batch_script(step: Step, submission: Submission, resources: Resources) -> str:
    """The bash script of one step: its ``#SBATCH`` settings, its commands, then its marker."""
    task = '"${SLURM_ARRAY_TASK_ID}"'
    marker = submission.marker(step.name)
    lines = [
        "#!/bin/bash",
        f"# sgcli slurm: step {step.name} of target {submission.target} ({submission.folder / MANIFEST})",
        *_directives(step, submission, resources),
        "set -euo pipefail",
        "# plain log lines, written as they happen, one line each (not folded at 80 columns)",
        "export PYTHONUNBUFFERED=1 TERM=dumb NO_COLOR=1 COLUMNS=${COLUMNS:-200}",
        'if [ -z "${OMP_NUM_THREADS:-}" ] && [ -n "${SLURM_CPUS_PER_TASK:-}" ]; then export OMP_NUM_THREADS="$SLURM_CPUS_PER_TASK"; fi',
        f"SGCLI=({shlex.join(submission.sgcli)})",
        f'echo "sgcli slurm: {step.name}{" task ${SLURM_ARRAY_TASK_ID}" if step.sharded else ""}'
        ' job ${SLURM_JOB_ID} on $(hostname) at $(date -u +%FT%TZ) (restart ${SLURM_RESTART_COUNT:-0})"',
    ]
    for command in step.commands:
        args = shlex.join(command)
        if step.sharded:
            args += f' --shard {task}/{submission.shards}'
        lines.append(f'"${{SGCLI[@]}}" {args}')
    done = f"{shlex.quote(str(marker))}.{task}" if step.sharded else shlex.quote(str(marker))
    lines += [f"mkdir -p {shlex.quote(str(submission.done_folder))}", f"touch {done}",
              'echo "sgcli slurm: done at $(date -u +%FT%TZ)"']  # fmt: skip
    return "\n".join(lines) + "\n"


def write_submission(
    target: Target,
    folder: Path,
    shards: int,
    resources: Resources,
    sgcli: Sequence[str] | None = None,
    workdir: Path | None = None,
) -> Submission:
    """Write the batch scripts and ``submission.json`` of a target (nothing is submitted).

    Raises:
        ConfigError: bad shard count, or ``folder`` already holds a submission.
    """
    if shards < 1:
        raise ConfigError(f"--shards {shards}: give at least 1")
    folder = Path(folder).absolute()
    if (folder / MANIFEST).exists():
        raise ConfigError(f"{folder}: already holds a submission; `sgcli slurm resume {folder}` continues it, or pass another --out")
    try:
        (folder / "logs").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SgcliError(f"{folder}: cannot create the submission folder ({exc}); pass a writable --out") from None
    submission = Submission(
        folder=folder,
        target=target.name,
        variables=dict(target.variables),
        shards=shards,
        workdir=str(Path(workdir or Path.cwd()).absolute()),
        sgcli=list(sgcli or default_sgcli()),
        resources=resources.to_json(),
        steps=[],
        created=_now(),
    )
    for step in target.steps:
        script = folder / f"{step.name}.sbatch"
        script.write_text(batch_script(step, submission, resources))
        script.chmod(0o755)
        tasks = list(range(shards)) if step.sharded else None
        submission.steps.append(StepRecord(step.name, step.stage, list(step.after), script.name, tasks))
    submission.save()
    return submission


def default_sgcli() -> list[str]:
    """This interpreter running sgcli: the jobs use the installation that wrote them."""
    return [sys.executable, "-m", "sgcli"]


def _now() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


# ---- the scheduler ----------------------------------------------------------------
def _slurm(argv: Sequence[str]) -> str:
    """Run a SLURM client command; its stdout.

    Raises:
        SgcliError: the command is not installed or fails (with its message).
    """
    if shutil.which(argv[0]) is None:
        raise SgcliError(f"{argv[0]}: not found; run sgcli slurm on a machine with the SLURM client commands (a login node)")
    result = subprocess.run(list(argv), capture_output=True, text=True)
    if result.returncode != 0:
        message = (result.stderr or result.stdout).strip().splitlines()
        raise SgcliError(f"{shlex.join(argv)} failed: {message[-1] if message else f'exit {result.returncode}'}")
    return result.stdout


def queue(job_ids: Sequence[str]) -> dict[str, tuple[str, str]]:
    """Jobs the scheduler still holds: ``id`` or ``id_task`` -> (state, reason)."""
    if not job_ids:
        return {}
    # the user's jobs, filtered here: ``--jobs`` fails outright once one of them is purged (MinJobAge)
    out = _slurm(["squeue", "--me", "--noheader", "--array", "--states=all", "--format=%i|%T|%r"])
    wanted = set(job_ids)
    jobs = {}
    for line in out.splitlines():
        if line.count("|") == 2:
            job, state, reason = line.strip().split("|")
            if job.split("_")[0] in wanted:
                jobs[job] = (state, reason)
    return jobs


def accounting(job_ids: Sequence[str]) -> dict[str, str]:
    """Final states from ``sacct`` (``FAILED``, ``CANCELLED``, ``TIMEOUT`` ...), or {} without accounting."""
    if not job_ids or shutil.which("sacct") is None:
        return {}
    result = subprocess.run(
        ["sacct", "--noheader", "--parsable2", "--allocations", "--jobs", ",".join(job_ids), "--format=JobID,State"],
        capture_output=True, text=True,
    )  # fmt: skip
    if result.returncode != 0:
        return {}
    return dict(line.split("|", 1) for line in result.stdout.splitlines() if "|" in line)


def _working(state: tuple[str, str]) -> bool:
    """Running, or pending for a reason of its own (resources, priority, the requeue delay)."""
    return state[0] in ACTIVE and not (state[0] == "PENDING" and state[1] in WAITING)


def _active(submission: Submission) -> tuple[dict[str, tuple[str, str]], dict[str, tuple[str, str]]]:
    """The submission's jobs the scheduler holds: (working, waiting on another of its jobs).

    The steps wait only on each other, so when none is working the waiting ones never start
    (SLURM marks the first ``DependencyNeverSatisfied``, the later ones stay ``Dependency``).
    """
    held = {j: s for j, s in queue(submission.latest_jobs()).items() if s[0] in ACTIVE}
    working = {j: s for j, s in held.items() if _working(s)}
    return working, {j: s for j, s in held.items() if j not in working}


def submit_unfinished(submission: Submission, dry_run: bool = False) -> list[dict]:
    """Submit every step (task) without its marker, each after the unfinished steps it follows.

    A step whose predecessors all finished gets no dependency. Job ids are
    recorded in ``submission.json`` as they come, so an error part-way leaves
    an accurate record. Returns what was submitted: ``{"step", "id", "array",
    "dependency", "command"}`` (``id`` None in a dry run).

    Raises:
        SgcliError: ``sbatch`` is missing or refuses a script.
    """
    submitted: dict[str, str] = {}
    out = []
    for step in submission.steps:
        todo = submission.unfinished(step)
        if not todo:
            continue
        argv = ["sbatch", "--parsable"]
        waits = [submitted[a] for a in step.after if a in submitted]
        if waits:
            argv.append(f"--dependency=afterok:{':'.join(waits)}")
        array = None
        if step.tasks is not None:
            max_running = submission.resources.get("max_running")
            array = array_spec(todo, max_running)
            argv.append(f"--array={array}")
        argv.append(str(submission.folder / step.script))
        job = None if dry_run else _slurm(argv).strip().split(";")[0]
        submitted[step.name] = job or f"<{step.name}>"
        if job is not None:
            step.jobs.append({"id": job, "array": array, "at": _now()})
            submission.save()
        out.append({"step": step.name, "id": job, "array": array, "dependency": ",".join(waits) or None,
                    "command": shlex.join(argv)})  # fmt: skip
    return out


def resume(submission: Submission, dry_run: bool = False) -> list[dict]:
    """Resubmit what did not finish (cancelled, failed, timed-out tasks and the steps after them).

    The submission's jobs that can never start (pending on a dependency that
    failed) are cancelled first, so that no step runs twice.

    Raises:
        SgcliError: one of its jobs still runs or will run (resubmitting it
            would run two writers of one file): wait, or scancel it first.
    """
    if submission.finished():
        return []
    running, blocked = _active(submission)
    if running:
        job, (state, reason) = next(iter(sorted(running.items())))
        raise SgcliError(
            f"{submission.folder}: job {job} is still {state} ({reason}); wait for it (sgcli slurm status), "
            "or scancel it, then resume"
        )
    if blocked and not dry_run:
        _slurm(["scancel", *sorted({j.split("_")[0] for j in blocked})])
    return submit_unfinished(submission, dry_run)


@dataclass
class StepStatus:
    name: str
    stage: str
    state: str  # done | active | stopped | not submitted
    tasks_done: int | None
    tasks: int | None
    unfinished: list[int]
    jobs: list[str]
    detail: str  # the scheduler's states of its latest job


def job_state(jobs: list[tuple[str, str]], working: bool, before: list[str]) -> str:
    """``active`` or ``stopped``: a submitted, unfinished step from its jobs' (state, reason).

    Active when one of its jobs runs (or pends for a reason of its own), when it waits while
    another job of the submission runs, or when it pends on a dependency whose steps all
    finished or still run (``before``: their states): SLURM releases a dependent job at its
    next scheduling pass, so just after a step completes the next one still reads
    ``PENDING(Dependency)``. Stopped otherwise: failed, cancelled, or waiting on a step that
    stopped.
    """
    if any(_working(s) or (working and s[0] in ACTIVE) for s in jobs):
        return "active"
    released = all(b in ("done", "active") for b in before)
    if released and any(s == ("PENDING", "Dependency") for s in jobs):
        return "active"
    return "stopped"


def status(submission: Submission) -> list[StepStatus]:
    """Each step: ``done`` (its marker), ``active`` (running, or waiting on a step that runs),
    ``stopped`` (failed, cancelled, or waiting on a step that stopped) or ``not submitted``."""
    held = queue(submission.latest_jobs())
    final = accounting(submission.latest_jobs())
    working = any(_working(s) for s in held.values())
    out = []
    state_of: dict[str, str] = {}
    for step in submission.steps:
        todo = submission.unfinished(step)
        latest = step.jobs[-1]["id"] if step.jobs else None
        mine = {j: s for j, s in held.items() if latest and (j == latest or j.startswith(f"{latest}_"))}
        states = sorted({f"{s[0]}({s[1]})" if s[1] not in ("None", "") else s[0] for s in mine.values()})
        if latest and latest in final and not mine:
            states = [final[latest]]
        if not todo:
            state = "done"
        elif not step.jobs:
            state = "not submitted"
        else:
            state = job_state(list(mine.values()), working, [state_of.get(a, "done") for a in step.after])
        state_of[step.name] = state
        unfinished = list(todo) if isinstance(todo, list) else []
        n = len(step.tasks) if step.tasks is not None else None
        out.append(StepStatus(step.name, step.stage, state, None if n is None else n - len(unfinished), n,
                              unfinished, [j["id"] for j in step.jobs], ", ".join(states)))  # fmt: skip
    return out


def wait(submission: Submission, timeout: float | None = None, poll: float = 5.0) -> list[StepStatus]:
    """Poll until every step is done, or nothing of the submission can run any more.

    Returns the last status; the caller reads from it whether all is done.
    Raises:
        SgcliError: ``timeout`` seconds passed first.
    """
    start = time.monotonic()
    while True:
        steps = status(submission)
        if all(s.state == "done" for s in steps) or not any(s.state == "active" for s in steps):
            return steps
        if timeout is not None and time.monotonic() - start > timeout:
            raise SgcliError(f"{submission.folder}: not finished after {timeout:.0f} s; `sgcli slurm status` shows where it is")
        time.sleep(poll)
