"""The Makefile's targets as steps of ``sgcli`` command lines, for a scheduler to run.

A target is the same sequence of commands that ``make <target>`` runs (the
tests run ``make`` with ``SGCLI="echo sgcli"`` and compare), grouped into
steps that a scheduler runs as jobs: ``propose`` as one job array over
shards (every task runs each of the step's ``propose`` commands with its
``--shard K/N``), then ``score``, ``train-heads`` and ``evaluate`` as single
jobs, each after the one before it. Steps run one after another because
they share files (``score`` adds rows to the embeddings that ``train-heads``
reads; a second ``propose`` adds frames to the same shard files), except
where a target has independent parts: ``paper``'s OCID chain runs beside its
GraspNet chain.

Variables are the Makefile's, with its defaults; a value comes from the
caller (``--set NAME=VALUE``), else the environment, else the default, as
``make`` takes them. The ``DEMO_*`` variables size the demo (its synthetic
data, episodes and head training), so that a test can run a smaller one.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from sgcli.errors import ConfigError
from sgcli.store.layout import CacheLayout, HeadsKey

#: name -> (default or None when the user must give it, what it is)
VARIABLES: dict[str, tuple[str | None, str]] = {
    "CACHE": ("cache", "the cache folder of the paper's targets"),
    "DEVICE": ("cuda", "--device of the paper's targets"),
    "EPISODES": ("10000", "episodes of each grasping score run"),
    "SEG_EPISODES": ("1000", "episodes of each Graspnet-10i score run"),
    "HEADS_PRESET": ("paper", "train-heads --preset"),
    "HEADS_EPOCHS": ("30", "train-heads --epochs"),
    "SAM_MODEL": ("vit_h", "--sam-model"),
    "DEMO_DIR": ("demo", "the folder of the demo's data and cache"),
    "DEMO_EPISODES": ("100", "episodes of the demo's test score runs"),
    "DEMO_SCENES": ("16", "synthetic scenes of the demo"),
    "DEMO_FRAMES": ("6", "frames per synthetic scene of the demo"),
    "DEMO_CLASSES": ("16", "object classes of the demo's synthetic data"),
    "DEMO_SIZE": ("320x240", "image size of the demo's synthetic frames"),
    "DEMO_TRAIN_EPISODES": ("200", "episodes of the demo's train score run (the heads' data)"),
    "DEMO_EPOCHS": ("16", "train-heads --epochs of the demo"),
    "DEMO_AUGMENT": ("flip", "train-heads --augment of the demo"),
    "DEMO_HEADS_OPTIONS": ("", "further train-heads options of the demo"),
    "GRASPNET_ROOT": (None, "the folder holding GraspNet-1B's scenes/ (see docs/reproduce.md)"),
    "OCID_ROOT": (None, "the folder holding OCID-grasp's data_split/"),
    "SAM_CKPT": (None, "the path of sam_vit_h_4b8939.pth"),
    "PMF_CKPT": (None, "the path of PMF's md_full_128x128_dinosmall_fp16_lr5e-5/best.pth"),
}

#: the stages a step runs (resource settings can be given per stage)
STAGES = ("synth", "propose", "score", "train-heads", "evaluate")

Command = tuple[str, ...]  # the arguments of one ``sgcli`` call, without the program


@dataclass(frozen=True)
class Step:
    """One job (or, ``sharded``, one job array) of a target.

    Attributes:
        name: unique in the target (``score``, ``graspnet10i.score``); names the batch script.
        stage: which of :data:`STAGES` its commands run (per-stage resources key on it).
        commands: run in order by one job; a sharded step runs them in every task.
        sharded: ``propose`` over shards: each task adds ``--shard K/N``.
        after: the steps that must have finished without error first.
    """

    name: str
    stage: str
    commands: tuple[Command, ...]
    sharded: bool = False
    after: tuple[str, ...] = ()


@dataclass(frozen=True)
class Target:
    name: str
    steps: tuple[Step, ...]
    variables: dict[str, str] = field(default_factory=dict)

    def step(self, name: str) -> Step:
        return next(s for s in self.steps if s.name == name)

    def commands(self) -> list[Command]:
        """Every command in the order ``make`` runs them."""
        return [c for s in self.steps for c in s.commands]


def resolve_variables(
    overrides: Mapping[str, str], needed: tuple[str, ...], environ: Mapping[str, str] | None = None
) -> dict[str, str]:
    """Every variable's value: ``overrides``, else the environment, else the default.

    Raises:
        ConfigError: an unknown name, or a variable in ``needed`` that has no value.
    """
    env = os.environ if environ is None else environ
    unknown = sorted(set(overrides) - set(VARIABLES))
    if unknown:
        raise ConfigError(f"--set {unknown[0]}: not a variable of the targets; use one of {', '.join(VARIABLES)}")
    values = {}
    for name, (default, what) in VARIABLES.items():
        value = overrides.get(name, env.get(name, default))
        if value is None and name in needed:
            raise ConfigError(f"{name} is not set: {what} (--set {name}=... or the environment)")
        if value is not None:
            values[name] = value
    return values


def _steps(prefix: str, chain: list[tuple[str, list[Command]]], after: tuple[str, ...] = ()) -> list[Step]:
    """A chain of steps, each after the one before (the first after ``after``)."""
    steps: list[Step] = []
    for stage, commands in chain:
        name = f"{prefix}{stage}"
        if any(s.name == name for s in steps):  # a second score step (graspnet-grasp's test splits)
            name = f"{name}-{sum(s.stage == stage for s in steps) + 1}"
        previous = (steps[-1].name,) if steps else after
        steps.append(Step(name, stage, tuple(commands), stage == "propose", previous))
    return steps


def _demo(v: Mapping[str, str], prefix: str = "") -> list[Step]:
    root, cache = f"{v['DEMO_DIR']}/graspnet", f"{v['DEMO_DIR']}/cache"
    d = ("graspnet", "--root", root, "--cache", cache)
    episodes = v["DEMO_EPISODES"]
    score = [("score", *d, "--split", "train", "--shots", "1", "--episodes", v["DEMO_TRAIN_EPISODES"])]
    score += [("score", *d, "--split", "10i,similar,novel", "--fold", "all", "--shots", "1,5", "--episodes", episodes)]
    heads = CacheLayout(Path(cache), "graspnet", "kinect").run("classic", "handcrafted").heads(HeadsKey("cpu"))
    evaluate = [("evaluate", *d, "--split", "10i", "--fold", "all", "--shots", "1,5")]
    evaluate += [("evaluate", *d, "--split", "similar,novel", "--shots", "1,5", "--heads", str(heads))]
    synth = ("synth", root, "--scenes", v["DEMO_SCENES"], "--frames", v["DEMO_FRAMES"], "--classes", v["DEMO_CLASSES"],
             "--size", v["DEMO_SIZE"], "--seed", "0")  # fmt: skip
    return _steps(prefix, [
        ("synth", [synth]),
        ("propose", [("propose", *d)]),
        ("score", score),
        ("train-heads", [("train-heads", *d, "--preset", "cpu", "--epochs", v["DEMO_EPOCHS"], "--augment", v["DEMO_AUGMENT"], *v["DEMO_HEADS_OPTIONS"].split())]),
        ("evaluate", evaluate),
    ])  # fmt: skip


def _sam(v: Mapping[str, str]) -> tuple[str, ...]:
    return ("--segmentator", "sam", "--sam-checkpoint", v["SAM_CKPT"], "--sam-model", v["SAM_MODEL"], "--device", v["DEVICE"])


def _pmf(v: Mapping[str, str]) -> tuple[str, ...]:
    return ("--segmentator", "sam", "--embedder", "pmf", "--checkpoint", v["PMF_CKPT"], "--device", v["DEVICE"])


def _gn(v: Mapping[str, str]) -> tuple[str, ...]:
    return ("graspnet", "--root", v["GRASPNET_ROOT"], "--cache", v["CACHE"])


def _graspnet10i(v: Mapping[str, str], prefix: str = "", after: tuple[str, ...] = ()) -> list[Step]:
    gn = _gn(v)
    score = [
        ("score", *gn, "--split", "10i", "--fold", f, "--shots", k, "--episodes", v["SEG_EPISODES"], *_pmf(v))
        for k in ("1", "5") for f in "0123"
    ]  # fmt: skip
    evaluate = ("evaluate", *gn, "--split", "10i", "--fold", "all", "--shots", "1,5", "--segmentator", "sam", "--embedder", "pmf")
    return _steps(prefix, [
        ("propose", [("propose", *gn, "--split", "10i", "--fold", "0", *_sam(v))]),
        ("score", score),
        ("evaluate", [evaluate]),
    ], after)  # fmt: skip


def _graspnet_grasp(v: Mapping[str, str], prefix: str = "", after: tuple[str, ...] = ()) -> list[Step]:
    gn, pmf = _gn(v), _pmf(v)
    heads = CacheLayout(Path(v["CACHE"]), "graspnet", "kinect").run("sam", "pmf").heads(HeadsKey(v["HEADS_PRESET"]))
    return _steps(prefix, [
        ("propose", [("propose", *gn, "--split", s, *_sam(v)) for s in ("train", "similar", "novel")]),
        ("score", [("score", *gn, "--split", "train", "--shots", "1", "--episodes", v["EPISODES"], *pmf)]),
        ("train-heads", [("train-heads", *gn, "--segmentator", "sam", "--embedder", "pmf", "--preset", v["HEADS_PRESET"],
                          "--epochs", v["HEADS_EPOCHS"], "--device", v["DEVICE"])]),
        ("score", [("score", *gn, "--split", s, "--shots", k, "--episodes", v["EPISODES"], *pmf)
                   for k in ("1", "5") for s in ("similar", "novel")]),
        ("evaluate", [("evaluate", *gn, "--split", s, "--shots", "1,5", "--segmentator", "sam", "--embedder", "pmf",
                       "--device", v["DEVICE"], "--heads", str(heads)) for s in ("similar", "novel")]),
    ], after)  # fmt: skip


def _ocid(v: Mapping[str, str], prefix: str = "") -> list[Step]:
    oc = ("ocid", "--root", v["OCID_ROOT"], "--cache", v["CACHE"], "--grasp-assignment", "bbox")
    pmf = _pmf(v)
    heads = CacheLayout(Path(v["CACHE"]), "ocid").run("sam", "pmf").heads(HeadsKey(v["HEADS_PRESET"], split="object-train"))
    return _steps(prefix, [
        ("propose", [("propose", *oc, "--split", s, *_sam(v)) for s in ("object-train", "object")]),
        ("score", [("score", *oc, "--split", "object-train", "--shots", "1", "--episodes", v["EPISODES"], *pmf)]),
        ("train-heads", [("train-heads", *oc, "--split", "object-train", "--segmentator", "sam", "--embedder", "pmf",
                          "--preset", v["HEADS_PRESET"], "--epochs", v["HEADS_EPOCHS"], "--device", v["DEVICE"])]),
        ("score", [("score", *oc, "--split", "object", "--shots", "1", *pmf)]),
        ("evaluate", [("evaluate", *oc, "--split", "object", "--shots", "1", "--segmentator", "sam", "--embedder", "pmf",
                       "--device", v["DEVICE"], "--heads", str(heads))]),
    ])  # fmt: skip


def _paper(v: Mapping[str, str]) -> list[Step]:
    first = _graspnet10i(v, "graspnet10i.")
    # the second GraspNet chain adds frames to the shard files and rows to the embeddings the first reads
    second = _graspnet_grasp(v, "graspnet-grasp.", after=(first[-1].name,))
    return first + second + _ocid(v, "ocid.")


_GRASPNET = ("GRASPNET_ROOT", "SAM_CKPT", "PMF_CKPT")
_OCID = ("OCID_ROOT", "SAM_CKPT", "PMF_CKPT")

#: target -> (its steps from the variables, the variables it needs)
TARGETS: dict[str, tuple[Callable[[Mapping[str, str]], list[Step]], tuple[str, ...]]] = {
    "demo": (_demo, ()),
    "graspnet10i": (_graspnet10i, _GRASPNET),
    "graspnet-grasp": (_graspnet_grasp, _GRASPNET),
    "ocid": (_ocid, _OCID),
    "paper": (_paper, tuple(dict.fromkeys(_GRASPNET + _OCID))),
}


def build_target(name: str, overrides: Mapping[str, str] | None = None, environ: Mapping[str, str] | None = None) -> Target:
    """The steps of a Makefile target with the given variables.

    Raises:
        ConfigError: an unknown target or variable, or a needed variable without a value.
    """
    if name not in TARGETS:
        raise ConfigError(f"target {name!r}: choose one of {', '.join(TARGETS)} (the Makefile's)")
    make_steps, needed = TARGETS[name]
    values = resolve_variables(overrides or {}, needed, environ)
    return Target(name, tuple(make_steps(values)), values)
