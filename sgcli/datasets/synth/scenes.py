"""Scene composition: which classes each scene shows (:func:`compose_scenes`).

Train scenes hold train classes only, test scenes mix all groups, and every class
appears in ``min(2, scenes)`` scenes of its group: the coverage checks refuse a
scene count that would need more than ``object_cap`` objects in a scene.
"""

from __future__ import annotations

import numpy as np

from sgcli.datasets.synth.classes import ClassDef
from sgcli.datasets.synth.config import LAYOUT, SynthConfig
from sgcli.errors import ConfigError


def _coverage_ok(n_classes: int, n_scenes: int, cap: int) -> bool:
    return n_classes * min(2, n_scenes) <= n_scenes * cap


def _min_scenes(config: SynthConfig, n_train: int) -> int:
    for scenes in range(2, 100000):
        n_tr = (scenes + 1) // 2
        if _coverage_ok(n_train, n_tr, config.object_cap) and _coverage_ok(
            config.classes, scenes - n_tr, config.object_cap
        ):
            return scenes
    return 100000


def compose_scenes(config: SynthConfig, classes: list[ClassDef]) -> list[list[int]]:
    """Class ids (sorted) of each scene.

    Train scenes hold train classes only; test scenes mix all groups. Within each
    group of scenes every allowed class appears in ``min(2, scenes)`` of them;
    the rest is filled at random up to ``min_objects..max_objects`` objects.

    Raises:
        ConfigError: a scene would need more than ``object_cap`` objects.
    """
    rng = np.random.default_rng([config.seed, LAYOUT])
    train = [c.class_id for c in classes if c.group == "train"]
    every = [c.class_id for c in classes]
    n_tr = (config.scenes + 1) // 2
    groups = [(list(range(n_tr)), train), (list(range(n_tr, config.scenes)), every)]
    for scene_ids, allowed in groups:
        if not _coverage_ok(len(allowed), len(scene_ids), config.object_cap):
            need = _min_scenes(config, len(train))
            raise ConfigError(
                f"--classes {config.classes} with --scenes {config.scenes}: a scene would need more "
                f"than {config.object_cap} objects to show every class twice; use --scenes >= {need} "
                "or fewer classes"
            )
    contents: list[set[int]] = [set() for _ in range(config.scenes)]
    for scene_ids, allowed in groups:
        repeats = min(2, len(scene_ids))
        for cls in rng.permutation(allowed):
            load = np.array([len(contents[s]) for s in scene_ids], dtype=np.float64)
            order = np.argsort(load + rng.uniform(0.0, 0.5, len(scene_ids)), kind="stable")
            for i in order[:repeats]:
                contents[scene_ids[i]].add(int(cls))
        for s in scene_ids:
            target = int(rng.integers(config.min_objects, config.max_objects + 1))
            target = max(min(target, len(allowed)), len(contents[s]))
            spare = [c for c in allowed if c not in contents[s]]
            extra = rng.permutation(spare)[: target - len(contents[s])]
            contents[s].update(int(c) for c in extra)
    return [sorted(c) for c in contents]
