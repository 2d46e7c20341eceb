"""The ``evaluate`` stage: every metric of the paper from the cached stages.

For each (fold, shots) it reads the episodes file of ``score``, and per episode:

- the chosen candidate's mask against the class's ground-truth mask (mIoU,
  FB-IoU with per-class accumulation; COCO AP/AP50/AR1 with one detection per
  episode scored by its similarity);
- with heads: the heads run on the query's depth and the chosen candidate's
  heatmap, the decoded grasp is tested against the ground-truth grasps of the
  class's instances (A_sem, A_semGR);
- the (query, class) pairs an enumerated protocol skipped for a grasp-less
  instance (OCID's test splits, ``skipped_pairs``) enter the COCO ground truth
  with no detection, GSMR-CNN's misses (``skipped_pairs="miss"``, the default;
  ``"drop"`` leaves them out); mIoU, FB-IoU and A_sem / A_semGR stay over the
  scored episodes;
- with a multi-instance threshold: "target present" precision and recall,
  against negative episodes (the same supports, a query without the class).

Every figure can be recomputed from the per-episode file it writes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sgcli.datasets.base import IMAGE_FILES, SUPPORT_FILES, Dataset
from sgcli.datasets.episodes import negative_episodes, skipped_pairs
from sgcli.datasets.index import build_index
from sgcli.errors import ConfigError, SgcliError, check_number, warn
from sgcli.fewshot.calibrate import best_similarity
from sgcli.grasp.checkpoint import HeadsCheckpoint
from sgcli.grasp.decode import mask_axis_grasp
from sgcli.grasp.predict import GraspPredictor
from sgcli.metrics.coco import CocoCollector
from sgcli.metrics.grasping import GraspAccumulator, grasp_hits, paired_comparison, patch_hit
from sgcli.metrics.segmentation import IoUAccumulator
from sgcli.report.tables import markdown_report, mean_over_folds, run_name
from sgcli.store.atomic import atomic_text_lines, atomic_write_text, check_writable
from sgcli.store.candidates import open_candidates
from sgcli.store.embeddings import EmbeddingStore
from sgcli.store.episodes import check_episodes_request, check_episodes_sources, read_episodes
from sgcli.store.layout import CacheLayout, EpisodesKey, EvaluationKey, RunLayout
from sgcli.structures import rle as rle_utils
from sgcli.structures.episodes import EpisodeResults
from sgcli.structures.progress import Progress
from sgcli.structures.proposals import soft_heatmap

#: what ``evaluate`` does with the pairs an enumerated protocol skipped for a grasp-less instance
SKIPPED_PAIRS = ("miss", "drop")
#: mIoU over every class of the split (PFENet) or over the classes seen in episodes
MIOU_CLASSES = ("all", "seen")


@dataclass(frozen=True)
class EvaluateRequest:
    """One ``evaluate`` call: every (fold, shots) of a split's episodes files."""

    dataset: Dataset
    cache: Path
    split: str
    folds: tuple[int | None, ...] = (None,)
    shots: tuple[int, ...] = (1,)
    seed: int = 0
    segmentator: str = "classic"
    embedder: str = "handcrafted"
    heads: Path | None = None  # a heads checkpoint: adds A_sem and A_semGR
    out: Path | None = None  # results folder (None: the layout's)
    iou_mode: str = "exact"
    device: str = "cpu"
    support_mode: str | None = None  # None: the split's protocol
    finetune_steps: int = 0  # evaluate the episodes `score --finetune-steps N` wrote
    miou_classes: str = "all"  # mIoU over every class of the fold (PFENet) or the classes seen
    # pairs the enumeration skipped for a grasp-less instance: COCO misses (GSMR-CNN) or left out
    skipped_pairs: str = "miss"
    #: the checkpoint ``heads`` names, read once when the request is checked
    heads_checkpoint: HeadsCheckpoint | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for k in self.shots:
            check_number("--shots", k, minimum=1, integer=True)
        check_number("--finetune-steps", self.finetune_steps, minimum=0, integer=True)
        if self.out is not None:
            check_writable(self.out, "--out")
        if self.heads is not None:
            heads = HeadsCheckpoint.load(self.heads)
            object.__setattr__(self, "heads_checkpoint", heads)  # frozen: set once, here
            if heads.dataset and heads.dataset != self.dataset.name:
                raise ConfigError(
                    f"{self.heads}: heads trained on {heads.dataset}, not {self.dataset.name}; pass heads "
                    f"trained on {self.dataset.name} (`sgcli train-heads {self.dataset.name}`)"
                )
            other = heads.other_data(self.heads, self.dataset.name, self.dataset.sources(IMAGE_FILES))
            if other is not None:
                warn(other)

    def for_split(self, split: str, folds: tuple[int | None, ...]) -> EvaluateRequest:
        """The same request on another split, with the heads read and checked once (a warning
        about them is not repeated): ``evaluate --split similar,novel``."""
        other = replace(self, split=split, folds=folds, heads=None)
        object.__setattr__(other, "heads", self.heads)  # frozen: as __post_init__ sets it
        object.__setattr__(other, "heads_checkpoint", self.heads_checkpoint)
        return other

    @property
    def run(self) -> RunLayout:
        return CacheLayout.of(self.cache, self.dataset).run(self.segmentator, self.embedder)

    @property
    def mode(self) -> str:
        return self.support_mode or self.dataset.episode_protocol(self.split).support_mode

    def episodes_key(self, fold: int | None, shots: int) -> EpisodesKey:
        return EpisodesKey(self.split, fold, shots, self.seed, self.mode, self.finetune_steps)

    def evaluation_key(self, fold: int | None, shots: int) -> EvaluationKey:
        heads = None if self.heads is None else Path(self.heads).stem
        return EvaluationKey(self.episodes_key(fold, shots), heads, self.iou_mode)

    def results_paths(self) -> tuple[Path, Path]:
        heads = None if self.heads is None else Path(self.heads).stem
        return self.run.results(
            self.split, self.seed, self.mode, self.finetune_steps, heads, self.iou_mode, self.out,
            self.miou_classes, self.skipped_pairs,
        )


@dataclass
class RunMetrics:
    """The metrics of one episodes file (one split, fold and shot count)."""

    split: str
    fold: int | None
    shots: int
    episodes: int
    miou: float
    fb_iou: float
    class_iou: dict[int, float]
    ap: float
    ap50: float
    ar1: float
    a_sem: float | None = None
    a_sem_gr: float | None = None
    # beside the heads, on the same episodes: the mask-axis rule on the chosen mask (the grasp
    # without heads) and the heads on the ground-truth mask's heatmap (what segmentation costs)
    a_sem_rule: float | None = None
    a_sem_gr_rule: float | None = None
    a_sem_oracle: float | None = None
    a_sem_gr_oracle: float | None = None
    # the mask-axis rule on the ground-truth mask: with the heads' oracle, heads and rule on the
    # same masks (the rule columns are filled without heads too, where the frames have grasps)
    a_sem_rule_oracle: float | None = None
    a_sem_gr_rule_oracle: float | None = None
    # A_sem under FSG-Net's compact-patch rule (``sgcli.metrics.grasping``), heads / rule / oracle
    a_sem_patch: float | None = None
    a_sem_patch_rule: float | None = None
    a_sem_patch_oracle: float | None = None
    present_precision: float | None = None
    present_recall: float | None = None
    episodes_file: str = ""
    seconds: float = 0.0
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        out = dict(self.__dict__)
        out["class_iou"] = {str(k): v for k, v in self.class_iou.items()}
        return out


def _heatmap(candidates, row: int) -> np.ndarray:
    return candidates.table.read("heatmaps", slice(row, row + 1))[0]


def evaluate_run(
    dataset: Dataset,
    results: EpisodeResults,
    candidates,
    heads: HeadsCheckpoint | None,
    coco_folder: Path,
    iou_mode: str = "exact",
    device: str = "cpu",
    seed: int = 0,
    embeddings: EmbeddingStore | None = None,
    index=None,
    progress: Progress | None = None,
    miou_classes: str = "all",
    skipped: list[tuple[str, int]] = (),
    skipped_mode: str = "miss",
    write_row: Callable[[dict], None] | None = None,
) -> tuple[RunMetrics, list[dict]]:
    """Metrics and per-episode rows of one episodes file.

    ``write_row``: where each episode's row goes as soon as it is made (then the returned list
    is empty: a large run does not hold its rows); None: the rows are returned.
    ``skipped``: the (query, class) pairs the enumeration skipped (``skipped_pairs``); with
    ``skipped_mode="miss"`` each is a COCO image with its ground truth and no detection.
    """
    if skipped_mode not in SKIPPED_PAIRS:
        raise ValueError(f"skipped_mode must be one of {SKIPPED_PAIRS}, got {skipped_mode!r}")
    start = time.perf_counter()
    ious = IoUAccumulator()
    grasps, rule, oracle, rule_oracle = GraspAccumulator(), GraspAccumulator(), GraspAccumulator(), GraspAccumulator()
    labelled = 0  # episodes whose target has grasp labels: without any, no grasp figure
    oracle_rng = np.random.default_rng([seed, 3])
    coco = CocoCollector(dataset.class_names())
    predictor = GraspPredictor(heads, device, seed) if heads is not None else None
    rows = []
    for i, (episode, row) in enumerate(zip(results.episodes, results.chosen_row)):
        frame = dataset.load(episode.query)
        gt = frame.class_mask(episode.class_id)
        pred_rle = None
        if row >= 0:
            rles = candidates.rles(episode.query)
            pred_rle = rles[int(row) - candidates.rows_of(episode.query).start]
            pred = rle_utils.decode_one(pred_rle)
        else:
            pred = np.zeros_like(gt)
        counts = ious.add(episode.class_id, pred, gt)
        instance_ids = [j for j, c in frame.instance_classes.items() if c == episode.class_id]
        coco.add(episode.query, episode.class_id, [frame.instance_mask(j) for j in instance_ids], pred_rle, float(results.similarity[i]) if row >= 0 else 0.0)
        record = {
            "query": episode.query,
            "class_id": episode.class_id,
            "supports": [str(s) for s in episode.supports],
            "chosen_row": int(row),
            "similarity": None if row < 0 else float(results.similarity[i]),
            "mask_iou": counts["intersection"] / counts["union"] if counts["union"] else 1.0,
            **counts,
        }
        target_grasps = frame.grasps.select(np.isin(frame.grasps.instance_ids, instance_ids))
        target, polygons = target_grasps.rects, target_grasps.polygons
        shape = (frame.height, frame.width)
        labelled += bool(len(target))
        # a target without grasp labels is a miss for every grasper: no rule grasp to compute
        rule_rect = mask_axis_grasp(pred) if len(target) and row >= 0 and pred.any() else None
        rule_hits = grasp_hits(rule_rect, target, iou_mode, shape, polygons)
        rule_patch = patch_hit(rule_rect, target)
        rule.add(*rule_hits, rule_patch)
        rule_oracle_rect = mask_axis_grasp(gt) if len(target) and gt.any() else None
        rule_oracle_hits = grasp_hits(rule_oracle_rect, target, iou_mode, shape, polygons)
        rule_oracle.add(*rule_oracle_hits)
        record.update({
            "a_sem_rule": rule_hits[0], "a_sem_gr_rule": rule_hits[1], "a_sem_patch_rule": rule_patch,
            "a_sem_rule_oracle": rule_oracle_hits[0], "a_sem_gr_rule_oracle": rule_oracle_hits[1],
        })  # fmt: skip
        if heads is not None:
            rect = None
            if row >= 0 and frame.depth is not None:
                fx = float(frame.intrinsics[0, 0]) if frame.intrinsics is not None else None
                rect = predictor.grasp(frame.depth, _heatmap(candidates, int(row)), fx).rect
            sem, sem_gr = grasp_hits(rect, target, iou_mode, shape, polygons)
            sem_patch = patch_hit(rect, target)
            grasps.add(sem, sem_gr, sem_patch)
            oracle_rect = None
            if gt.any() and frame.depth is not None:
                fx = float(frame.intrinsics[0, 0]) if frame.intrinsics is not None else None
                # its own generator: the heads' own tie-breaks stay those of a run without it
                oracle_rect = predictor.grasp(frame.depth, soft_heatmap(gt), fx, oracle_rng).rect
            oracle_hits = grasp_hits(oracle_rect, target, iou_mode, shape, polygons)
            oracle_patch = patch_hit(oracle_rect, target)
            oracle.add(*oracle_hits, oracle_patch)
            record.update({
                "grasp": None if rect is None else [float(v) for v in rect], "a_sem": sem, "a_sem_gr": sem_gr,
                "a_sem_oracle": oracle_hits[0], "a_sem_gr_oracle": oracle_hits[1],
                "a_sem_patch": sem_patch, "a_sem_patch_oracle": oracle_patch,
            })  # fmt: skip
        if write_row is not None:
            write_row(record)
        else:
            rows.append(record)
        if progress is not None:
            progress(i + 1, len(results.episodes))
    if skipped_mode == "miss":
        for query, class_id in skipped:
            frame = dataset.load(query)
            masks = [frame.instance_mask(j) for j, c in frame.instance_classes.items() if c == class_id]
            coco.add_missed(query, class_id, masks)
    gt_path, dt_path = coco.write(coco_folder)
    ap = coco.metrics()  # chunk by chunk: what coco_metrics gives on the files, in less memory
    coco.close()
    fold = int(results.attrs.get("fold", -1))
    if miou_classes not in MIOU_CLASSES:
        raise ValueError(f"miou_classes must be one of {MIOU_CLASSES}, got {miou_classes!r}")
    classes = None  # "all": the fold's classes, an absent one scoring 0 (PFENet); "seen": those seen
    if miou_classes == "all":
        classes = dataset.split_spec(str(results.attrs.get("split")), None if fold < 0 else fold).classes
    absent = ious.absent(classes or ())
    metrics = RunMetrics(
        split=str(results.attrs.get("split")),
        fold=None if fold < 0 else fold,
        shots=int(results.attrs.get("shots")),
        episodes=len(results.episodes),
        miou=ious.miou(classes),
        fb_iou=ious.fb_iou(),
        class_iou=ious.class_iou(),
        ap=ap["AP"],
        ap50=ap["AP50"],
        ar1=ap["AR1"],
        a_sem=grasps.a_sem() if heads is not None else None,
        a_sem_gr=grasps.a_sem_gr() if heads is not None else None,
        a_sem_rule=rule.a_sem() if heads is not None or labelled else None,
        a_sem_gr_rule=rule.a_sem_gr() if heads is not None or labelled else None,
        a_sem_oracle=oracle.a_sem() if heads is not None else None,
        a_sem_gr_oracle=oracle.a_sem_gr() if heads is not None else None,
        a_sem_rule_oracle=rule_oracle.a_sem() if heads is not None or labelled else None,
        a_sem_gr_rule_oracle=rule_oracle.a_sem_gr() if heads is not None or labelled else None,
        a_sem_patch=grasps.a_sem_patch() if heads is not None else None,
        a_sem_patch_rule=rule.a_sem_patch() if heads is not None or labelled else None,
        a_sem_patch_oracle=oracle.a_sem_patch() if heads is not None else None,
        extra={"support_mode": str(results.attrs.get("support_mode", "")), "coco_gt": str(gt_path), "coco_results": str(dt_path)},
    )
    metrics.extra["skipped_pairs"] = skipped_mode
    metrics.extra["skipped_pair_count"] = len(skipped)
    metrics.extra["absent_classes"] = absent
    metrics.extra["warnings"] = [_absent_warning(dataset, absent)] if absent else []
    if heads is not None:  # A_semGR episode by episode: what the heads add to the rule, beyond chance
        metrics.extra["a_sem_gr_heads_vs_rule"] = paired_comparison(grasps.sem_gr, rule.sem_gr)
    threshold = float(results.attrs.get("threshold", math.nan))
    if math.isfinite(threshold) and embeddings is not None and index is not None:
        negatives = negative_episodes(results.episodes, index, seed)
        positive_scores = best_similarity(results.episodes, embeddings)
        negative_scores = best_similarity(negatives, embeddings)
        tp = int((positive_scores >= threshold).sum())
        fp = int((negative_scores >= threshold).sum())
        # Without a frame lacking the class there is no false alarm to count: precision unknown.
        metrics.present_precision = tp / (tp + fp) if negatives and tp + fp else float("nan")
        metrics.extra["negative_episodes"] = len(negatives)
        metrics.present_recall = tp / len(positive_scores) if len(positive_scores) else float("nan")
        metrics.extra["threshold"] = threshold
    metrics.seconds = time.perf_counter() - start
    return metrics, rows


def check_evaluate(request: EvaluateRequest) -> None:
    """What ``run_evaluate`` needs, checked before any work (``evaluate`` checks every split of
    a call first): valid names; the candidates, from the frames' current files (a missing file
    names ``propose``, the first stage missing); every episodes file, there, sampled under the
    reader's labels and from these candidates."""
    for fold in request.folds:
        for k in request.shots:
            request.evaluation_key(fold, k)
    if request.skipped_pairs not in SKIPPED_PAIRS:
        raise ConfigError(f"--skipped-pairs {request.skipped_pairs!r}: choose {' or '.join(SKIPPED_PAIRS)}")
    dataset, run = request.dataset, request.run
    with open_candidates(run.candidates, dataset.sources(IMAGE_FILES), _frame_keys(request)) as candidates:
        for fold in request.folds:
            for k in request.shots:
                key = request.evaluation_key(fold, k).episodes
                path = run.episodes(key)
                results = read_episodes(path)
                check_episodes_request(path, results, key, dataset.split_definition(request.split, fold))
                _check_labels(dataset, results.attrs, path)
                check_episodes_sources(path, results, candidates.table)


def _frame_keys(request: EvaluateRequest) -> list[str]:
    return sorted({r.key for fold in request.folds for r in request.dataset.frame_refs(request.split, fold)})


def run_evaluate(request: EvaluateRequest, progress: Progress | None = None) -> tuple[list[RunMetrics], Path]:
    """Evaluate every (fold, shots) and write the results JSON and Markdown and the per-episode files.

    Returns:
        The metrics of each run, and the results JSON's path.
    """
    check_evaluate(request)
    dataset, run = request.dataset, request.run
    embeddings_config = _stored_config(run.embeddings)  # before any file is written: it may be unreadable
    heads = request.heads_checkpoint
    runs = []
    with open_candidates(run.candidates, dataset.sources(IMAGE_FILES), _frame_keys(request)) as candidates:
        embeddings = None
        for fold in request.folds:
            index = build_index(dataset, dataset.frame_refs(request.split, fold), request.cache)
            for k in request.shots:
                key = request.evaluation_key(fold, k)
                episodes_path = run.episodes(key.episodes)
                results = read_episodes(episodes_path)  # its labels and sources: check_evaluate
                if math.isfinite(float(results.attrs.get("threshold", math.nan))) and embeddings is None:
                    embeddings = EmbeddingStore(
                        run.embeddings, run.support_embeddings, dataset.sources(IMAGE_FILES),
                        dataset.sources(SUPPORT_FILES),
                    )  # fmt: skip
                skipped = _skipped(dataset, request.split, fold, index, results.attrs)
                rows_path = run.episode_rows(key, request.out)
                with atomic_text_lines(rows_path) as rows_file:  # row by row: none held
                    metrics, _ = evaluate_run(
                        dataset, results, candidates, heads,
                        run.coco(key.episodes, request.out, request.skipped_pairs),
                        request.iou_mode, request.device, request.seed, embeddings, index, progress,
                        request.miou_classes, skipped, request.skipped_pairs,
                        lambda row: rows_file.write(json.dumps(row) + "\n"),
                    )  # fmt: skip
                metrics.episodes_file = str(rows_path)
                metrics.extra["episodes_h5"] = str(episodes_path)
                metrics.extra["evaluation_tag"] = key.tag
                runs.append(metrics)
    config = {
        "dataset": dataset.name,
        "root": str(dataset.root),
        "camera": dataset.camera,
        "split": request.split,
        "folds": list(request.folds),
        # the split as it was defined when evaluated, per fold (an edited split file is then visible)
        "split_definitions": [dataset.split_definition(request.split, fold) for fold in request.folds],
        "shots": list(request.shots),
        "seed": request.seed,
        "segmentator": request.segmentator,
        "embedder": request.embedder,
        "support_mode": request.mode,
        "finetune_steps": request.finetune_steps,
        "iou_mode": request.iou_mode,
        "miou_classes": request.miou_classes,
        "skipped_pairs": request.skipped_pairs,
        "skipped_pair_count": sum(r.extra["skipped_pair_count"] for r in runs),
        "grasp_assignment": dataset.labels_config().get("grasp_assignment"),
        "heads": None if request.heads is None else str(request.heads),
        "heads_preset": None if heads is None else heads.preset.to_json(),
        "heads_collapsed": None if heads is None else heads.collapsed,
        "candidates": json.loads(candidates.attrs.get("config", "{}")),
        "embeddings": embeddings_config,
        "heads_training": None
        if heads is None
        else {"dataset": heads.dataset, "heatmap": heads.heatmap, "epochs": heads.epochs, "bins": heads.bins.to_json()},
    }
    run_rows = [r.to_json() for r in runs]
    warnings = [f"{run_name(r)}: {w}" for r in run_rows for w in r["extra"]["warnings"]]
    summary = {"config": config, "runs": run_rows, "mean_over_folds": mean_over_folds(run_rows), "warnings": warnings}
    json_path, md_path = request.results_paths()
    atomic_write_text(json_path, json.dumps(summary, indent=2))
    atomic_write_text(md_path, markdown_report(dataset.name, request.split, run_rows, config))
    return runs, json_path


def _skipped(dataset: Dataset, split: str, fold: int | None, index, attrs: dict) -> list[tuple[str, int]]:
    """The pairs the split's protocol (with the episodes' support mode and area) skips for a
    grasp-less instance: those of the full enumeration, even for a seeded ``-n`` subset."""
    protocol = dataset.episode_protocol(split)
    changes = {"support_mode": str(attrs.get("support_mode") or protocol.support_mode)}
    if math.isfinite(float(attrs.get("min_area", math.nan))):
        changes["min_area"] = float(attrs["min_area"])
    return skipped_pairs(index, dataset.split_spec(split, fold).classes, replace(protocol, **changes))


def _absent_warning(dataset: Dataset, absent: list[int]) -> str:
    names = dataset.class_names()
    listed = ", ".join(f"{c} ({names[c]})" if c in names else str(c) for c in absent)
    return f"no episode for class(es) {listed} of the split: each scores 0 in mIoU (PFENet's rule)"


def _check_labels(dataset: Dataset, attrs: dict, path: Path) -> None:
    """Refuse episodes sampled under other labels settings (OCID's grasp assignment) than the
    reader's: which instances have grasps decides the test splits' episodes. Episodes written
    before the setting was recorded count as OCID's former ``mask`` rule."""
    stored = json.loads(str(attrs.get("labels", "{}")) or "{}")
    wanted = dataset.labels_config()
    if not stored and "grasp_assignment" in wanted:
        stored = {"grasp_assignment": "mask"}  # OCID episodes from before the option: the mask rule
    if stored != wanted:
        shown = ", ".join(f"{k}={v}" for k, v in sorted(stored.items())) or "no labels settings"
        raise ConfigError(
            f"{path}: sampled with {shown}, but this reader reads "
            f"{', '.join(f'{k}={v}' for k, v in sorted(wanted.items()))}; re-run score with the "
            "same --grasp-assignment, or evaluate with the one the episodes were sampled with"
        )


def _stored_config(path: Path) -> dict:
    """The configuration a cache file records (its ``config`` attr), without reading its data."""
    import h5py

    from sgcli.store.ragged import table_files

    first = table_files(path)[0]
    try:
        with h5py.File(first, "r") as f:
            return json.loads(f.attrs.get("config", "{}"))
    except (OSError, ValueError) as exc:  # truncated or not HDF5; json's errors are ValueErrors
        raise SgcliError(
            f"{first}: not a readable embeddings cache ({' '.join(str(exc).split())[:120]}); "
            "rerun `sgcli score` with --force"
        ) from None
