"""The ``evaluate`` stage: every metric of the paper from the cached stages.

For each (fold, shots) it reads the episodes file of ``score``, and per episode:

- the chosen candidate's mask against the class's ground-truth mask (mIoU,
  FB-IoU with per-class accumulation; COCO AP/AP50/AR1 with one detection per
  episode scored by its similarity);
- with heads: the heads run on the query's depth and the chosen candidate's
  heatmap, the decoded grasp is tested against the ground-truth grasps of the
  class's instances (A_sem, A_semGR);
- with a multi-instance threshold: "target present" precision and recall,
  against negative episodes (the same supports, a query without the class).

Every figure can be recomputed from the per-episode file it writes.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sgcli.datasets.base import Dataset
from sgcli.datasets.index import build_index
from sgcli.fewshot.calibrate import best_similarity, negative_episodes
from sgcli.fewshot.score import ScorePaths, open_candidates
from sgcli.grasp.predict import GraspPredictor
from sgcli.grasp.train import HeadsCheckpoint
from sgcli.metrics.coco import CocoCollector, coco_metrics
from sgcli.metrics.grasping import GraspAccumulator, grasp_hits
from sgcli.metrics.segmentation import IoUAccumulator
from sgcli.store.embeddings import EmbeddingStore
from sgcli.store.episodes import episodes_name, read_episodes
from sgcli.structures import rle as rle_utils
from sgcli.structures.episodes import EpisodeResults

Progress = Callable[[int, int], None]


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
    out_dir: Path,
    tag: str,
    iou_mode: str = "exact",
    device: str = "cpu",
    seed: int = 0,
    embeddings: EmbeddingStore | None = None,
    index=None,
    progress: Progress | None = None,
) -> tuple[RunMetrics, list[dict]]:
    """Metrics and per-episode rows of one episodes file."""
    start = time.perf_counter()
    ious = IoUAccumulator()
    grasps = GraspAccumulator()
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
            "supports": [f"{s.key}#{s.instance_id}" for s in episode.supports],
            "chosen_row": int(row),
            "similarity": None if row < 0 else float(results.similarity[i]),
            "mask_iou": counts["intersection"] / counts["union"] if counts["union"] else 1.0,
            **counts,
        }
        if heads is not None:
            target = frame.grasps.rects[np.isin(frame.grasps.instance_ids, instance_ids)]
            rect = None
            if row >= 0 and frame.depth is not None:
                fx = float(frame.intrinsics[0, 0]) if frame.intrinsics is not None else None
                rect = predictor.grasp(frame.depth, _heatmap(candidates, int(row)), fx).rect
            sem, sem_gr = grasp_hits(rect, target, iou_mode, (frame.height, frame.width))
            grasps.add(sem, sem_gr)
            record.update({"grasp": None if rect is None else [float(v) for v in rect], "a_sem": sem, "a_sem_gr": sem_gr})
        rows.append(record)
        if progress is not None:
            progress(i + 1, len(results.episodes))
    gt_path, dt_path = coco.write(out_dir / f"coco-{tag}")
    ap = coco_metrics(gt_path, dt_path)
    fold = int(results.attrs.get("fold", -1))
    metrics = RunMetrics(
        split=str(results.attrs.get("split")),
        fold=None if fold < 0 else fold,
        shots=int(results.attrs.get("shots")),
        episodes=len(results.episodes),
        miou=ious.miou(),
        fb_iou=ious.fb_iou(),
        class_iou=ious.class_iou(),
        ap=ap["AP"],
        ap50=ap["AP50"],
        ar1=ap["AR1"],
        a_sem=grasps.a_sem() if heads is not None else None,
        a_sem_gr=grasps.a_sem_gr() if heads is not None else None,
        extra={"support_mode": str(results.attrs.get("support_mode", "")), "coco_gt": str(gt_path), "coco_results": str(dt_path)},
    )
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


def run_evaluate(
    dataset: Dataset,
    split: str,
    folds: list[int | None],
    shots: list[int],
    seed: int,
    cache_dir: Path,
    segmentator: str,
    scorer: str,
    heads_path: Path | None,
    out_dir: Path | None = None,
    iou_mode: str = "exact",
    device: str = "cpu",
    support_mode: str | None = None,
    progress: Progress | None = None,
) -> tuple[list[RunMetrics], Path]:
    """Evaluate every (fold, shots) and write results.json, results.md and the per-episode files."""
    paths = ScorePaths.of(cache_dir, dataset, segmentator, scorer)
    out_dir = Path(out_dir) if out_dir is not None else paths.folder / "results"
    out_dir.mkdir(parents=True, exist_ok=True)
    heads = HeadsCheckpoint.load(heads_path) if heads_path is not None else None
    mode = support_mode or dataset.episode_protocol(split).support_mode
    runs = []
    with open_candidates(paths.candidates) as candidates:
        embeddings = None
        for fold in folds:
            index = build_index(dataset, dataset.frame_refs(split, fold), cache_dir)
            for k in shots:
                results = read_episodes(paths.folder / episodes_name(split, fold, k, seed, mode))
                if math.isfinite(float(results.attrs.get("threshold", math.nan))) and embeddings is None:
                    embeddings = EmbeddingStore(paths.embeddings, paths.supports)
                tag = f"{split}{'' if fold is None else f'-f{fold}'}-{k}shot-s{seed}"
                metrics, rows = evaluate_run(
                    dataset, results, candidates, heads, out_dir, tag, iou_mode, device, seed, embeddings, index, progress
                )
                episodes_file = out_dir / f"episodes-{tag}.jsonl"
                episodes_file.write_text("".join(json.dumps(r) + "\n" for r in rows))
                metrics.episodes_file = str(episodes_file)
                runs.append(metrics)
    config = {
        "dataset": dataset.name,
        "root": str(dataset.root),
        "camera": getattr(dataset, "camera", None),
        "split": split,
        "folds": folds,
        "shots": shots,
        "seed": seed,
        "segmentator": segmentator,
        "scorer": scorer,
        "support_mode": mode,
        "iou_mode": iou_mode,
        "heads": None if heads_path is None else str(heads_path),
        "heads_preset": None if heads is None else heads.preset.to_json(),
        "candidates": json.loads(candidates.attrs.get("config", "{}")),
        "embeddings": _stored_config(paths.embeddings),
        "heads_training": None
        if heads is None
        else {"dataset": heads.dataset, "heatmap": heads.heatmap, "epochs": heads.epochs, "bins": heads.bins.to_json()},
    }
    summary = {"config": config, "runs": [r.to_json() for r in runs], "mean_over_folds": mean_over_folds(runs)}
    (out_dir / f"results-{split}.json").write_text(json.dumps(summary, indent=2))
    (out_dir / f"results-{split}.md").write_text(markdown_table(dataset.name, split, runs, config))
    return runs, out_dir


def _stored_config(path: Path) -> dict:
    """The configuration a cache file records (its ``config`` attr), without reading its data."""
    import h5py

    from sgcli.store.ragged import table_files

    with h5py.File(table_files(path)[0], "r") as f:
        return json.loads(f.attrs.get("config", "{}"))


METRIC_KEYS = ("miou", "fb_iou", "ap", "ap50", "ar1", "a_sem", "a_sem_gr")


def mean_over_folds(runs: list[RunMetrics]) -> dict[str, dict[str, float]]:
    """shots -> metric -> mean over the folds evaluated."""
    out: dict[str, dict[str, float]] = {}
    for k in sorted({r.shots for r in runs}):
        group = [r for r in runs if r.shots == k]
        out[str(k)] = {
            m: float(np.mean([getattr(r, m) for r in group])) for m in METRIC_KEYS if getattr(group[0], m) is not None
        }
    return out


# The paper's numbers (METHOD.md section 4), shown beside ours.
PAPER = {
    ("graspnet", "10i"): "SAM + PMF: 1-shot 58.9 / 47.3 / 47.4 / 44.2 (mean 49.6); 5-shot 65.1 / 56.5 / 55.0 / 53.0 (mean 57.4)",
    ("graspnet", "similar"): "1-shot A_sem 59.7, A_semGR 61.5; 5-shot A_sem 66.5, A_semGR 66.8",
    ("graspnet", "novel"): "1-shot A_sem 56.8, A_semGR 58.3; 5-shot A_sem 63.6, A_semGR 63.1",
    ("ocid", "object"): "1-shot AP 4.5, AP50 8.1, AR1 14.6, mIoU 33.3, A_sem 46.9, A_semGR 39.1",
}


def _pct(value: float | None) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{100 * value:.1f}"


def markdown_table(dataset: str, split: str, runs: list[RunMetrics], config: dict) -> str:
    """A Markdown table shaped like the paper's Table I (10i) or II / III (other splits)."""
    lines = [f"# {dataset} {split}: {config['segmentator']} + {config['scorer']}", ""]
    if split == "10i":
        folds = sorted({r.fold for r in runs})
        header = ["shots"] + [f"fold {f}" for f in folds] + ["mean", "FB-IoU mean"]
        lines += ["mIoU (%), Table I layout", "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for k in sorted({r.shots for r in runs}):
            group = {r.fold: r for r in runs if r.shots == k}
            cells = [f"{k}-shot"] + [_pct(group[f].miou) if f in group else "-" for f in folds]
            cells += [_pct(np.mean([r.miou for r in group.values()])), _pct(np.mean([r.fb_iou for r in group.values()]))]
            lines.append("| " + " | ".join(cells) + " |")
    else:
        header = ["split", "shots", "episodes", "mIoU", "FB-IoU", "AP", "AP50", "AR1", "A_sem", "A_semGR"]
        lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        for r in runs:
            cells = [r.split + ("" if r.fold is None else f" f{r.fold}"), f"{r.shots}", str(r.episodes)]
            cells += [_pct(v) for v in (r.miou, r.fb_iou, r.ap, r.ap50, r.ar1, r.a_sem, r.a_sem_gr)]
            lines.append("| " + " | ".join(cells) + " |")
    paper = PAPER.get((dataset, split))
    if paper:
        lines += ["", f"Paper (on the real dataset): {paper}."]
    lines += ["", f"Support mode: {config['support_mode']}; IoU mode: {config['iou_mode']}; seed {config['seed']}."]
    return "\n".join(lines) + "\n"
