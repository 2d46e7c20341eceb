"""Why an episode went the way it did: episode pictures and the HTML report of an evaluation.

- :func:`episode_details` gathers what one episode needs from the cached
  stages (the query frame, its candidates, the chosen candidate's heatmap, the
  supports, the target's ground truth) and the grasp: from the heads when a
  checkpoint is given, else from the per-episode row ``sgcli evaluate`` wrote.
- :func:`render_episode` draws it (``sgcli.viz.episode_figure``).
- :func:`write_report` writes ``index.html`` with the configuration, the
  metrics of every run of a ``results-<split>.json``, per-class bar charts and
  pictures of a seeded sample of episodes and of the worst failures.

Episodes are given as rows shaped like the per-episode JSONL of ``evaluate``
(``query``, ``class_id``, ``supports`` as ``"frame#instance"``,
``chosen_row``, ``similarity``, optionally ``mask_iou``, ``grasp``,
``a_sem``, ``a_sem_gr``) or as ``(EpisodeResults, index)``; :func:`episode_row`
turns the latter into the former.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sgcli.datasets.base import Dataset
from sgcli.errors import ConfigError, DataError, SgcliError
from sgcli.fewshot.score import ScorePaths, open_candidates
from sgcli.grasp.predict import GraspPredictor
from sgcli.store.candidates import CandidateStore
from sgcli.store.episodes import episodes_name, read_episodes
from sgcli.structures import rle as rle_utils
from sgcli.structures.episodes import EpisodeResults
from sgcli.structures.frame import Frame
from sgcli.viz import bar_chart, episode_figure

Progress = Callable[[int, int], None]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
#: an episode whose chosen mask has a lower IoU with the target's counts as a segmentation failure
MASK_FAIL_IOU = 0.5


# ---- files ------------------------------------------------------------------------------------


def save_image(path: Path, rgb: np.ndarray) -> Path:
    """Write an RGB image (PNG or JPEG by the suffix), creating the folder.

    Raises:
        ConfigError: another suffix.
        SgcliError: the file cannot be written.
    """
    path = Path(path)
    if path.suffix.lower() not in IMAGE_SUFFIXES:
        raise ConfigError(f"{path}: write a .png or .jpg file (got suffix {path.suffix!r})")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        params = (
            [cv2.IMWRITE_PNG_COMPRESSION, 9]
            if path.suffix.lower() == ".png"
            else [cv2.IMWRITE_JPEG_QUALITY, 92]
        )
        ok = cv2.imwrite(
            str(path), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), params
        )
    except (OSError, cv2.error) as exc:
        reason = getattr(exc, "strerror", None) or str(exc).strip().splitlines()[-1]
        raise SgcliError(
            f"{path}: cannot write the image ({reason}); pick a writable --out"
        ) from None
    if not ok:
        raise SgcliError(
            f"{path}: cannot write the image; check that its folder is writable or pick another --out"
        )
    return path


# ---- one episode -----------------------------------------------------------------------------


def episode_row(results: EpisodeResults, i: int) -> dict:
    """Episode ``i`` of an episodes file as a row like those of ``evaluate``'s JSONL (no metrics)."""
    episode = results.episodes[i]
    row = int(results.chosen_row[i])
    top = [
        (int(r), float(s))
        for r, s in zip(results.top_rows[i], results.top_similarity[i])
        if r >= 0 and math.isfinite(float(s))
    ]
    return {
        "episode": i,
        "query": episode.query,
        "class_id": int(episode.class_id),
        "supports": [f"{s.key}#{s.instance_id}" for s in episode.supports],
        "chosen_row": row,
        "similarity": None if row < 0 else float(results.similarity[i]),
        "top": top,
    }


def _parse_support(text: str) -> tuple[str, int]:
    key, _, inst = str(text).rpartition("#")
    if not key:
        raise DataError(f"support {text!r}: expected 'frame_key#instance_id'")
    return key, int(inst)


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = int(np.logical_or(a, b).sum())
    return int(np.logical_and(a, b).sum()) / union if union else 1.0


@dataclass
class EpisodeDetails:
    """Everything one episode's picture shows, loaded from the caches and the dataset."""

    row: dict  # the input row, with mask_iou, grasp, a_sem and a_sem_gr filled in where known
    frame: Frame
    candidate_masks: list[np.ndarray]
    first_row: int  # candidates-file row of candidate 0 of the query
    chosen: int  # index into candidate_masks, -1 = none
    heatmap: np.ndarray | None
    supports: list[tuple[np.ndarray, np.ndarray]]
    support_keys: list[str]
    gt_mask: np.ndarray
    gt_grasps: np.ndarray
    candidate_ious: np.ndarray  # IoU of each candidate with gt_mask
    grasp_source: str = ""  # "heads", "results" or "" (no grasp)
    grasp_quality: float | None = None
    class_name: str = ""

    @property
    def grasp(self) -> np.ndarray | None:
        g = self.row.get("grasp")
        return None if g is None else np.asarray(g, np.float64)

    @property
    def best(self) -> int:
        """The candidate that best matches the ground truth (-1 when there is none)."""
        return int(np.argmax(self.candidate_ious)) if len(self.candidate_ious) else -1

    def diagnosis(self) -> str:
        """What went wrong, in a few words: segmentator, classifier or grasp."""
        iou = float(self.row["mask_iou"])
        best = self.best
        best_iou = float(self.candidate_ious[best]) if best >= 0 else 0.0
        if self.chosen < 0:
            seg = "no candidate was chosen" + (
                " (the query has none)" if not self.candidate_masks else ""
            )
        elif iou >= MASK_FAIL_IOU:
            seg = "segmentation ok"
        elif best_iou >= MASK_FAIL_IOU:
            seg = f"classifier error: candidate #{best} (IoU {best_iou:.2f}) was there but #{self.chosen} was chosen"
        elif best_iou > 0:
            seg = f"segmentator miss: no candidate covers the target (best #{best}, IoU {best_iou:.2f})"
        else:
            seg = "segmentator miss: no candidate overlaps the target"
        sem, sem_gr = self.row.get("a_sem"), self.row.get("a_sem_gr")
        if sem is None:
            grasp = (
                "no grasp (pass --heads, or a results folder with grasps)"
                if self.chosen >= 0
                else ""
            )
        elif not len(self.gt_grasps):
            grasp = "the target has no ground-truth grasps"
        elif sem_gr:
            grasp = "grasp ok"
        elif sem:
            grasp = (
                "grasp centre on a ground-truth rectangle, but no rectangle matches (IoU / angle)"
            )
        else:
            grasp = "grasp missed the target's ground-truth rectangles"
            if self.chosen >= 0 and iou < MASK_FAIL_IOU:
                grasp += " (it follows the wrongly chosen candidate's heatmap)"
        return "; ".join(p for p in (seg, grasp) if p)

    def title(self) -> str:
        name = f" ({self.class_name})" if self.class_name else ""
        k = len(self.supports)
        episode = "" if self.row.get("episode") is None else f"episode {self.row['episode']}: "
        return f"{episode}{self.row['query']}  class {self.row['class_id']}{name}  {k}-shot"

    def lines(self) -> list[str]:
        r = self.row
        hit = lambda v: "-" if v is None else ("hit" if v else "miss")  # noqa: E731
        sim = "-" if r.get("similarity") is None else f"{r['similarity']:.3f}"
        chosen = (
            "none" if self.chosen < 0 else f"#{self.chosen} (row {self.first_row + self.chosen})"
        )
        best = self.best
        out = [
            f"similarity {sim} | mask IoU {r['mask_iou']:.3f} | A_sem {hit(r.get('a_sem'))} | "
            f"A_semGR {hit(r.get('a_sem_gr'))}",
            f"{len(self.candidate_masks)} candidates, chosen {chosen}"
            + (
                ", none overlaps the ground truth"
                if best < 0 or self.candidate_ious[best] == 0
                else f", best against the ground truth #{best} (IoU {self.candidate_ious[best]:.3f})"
            ),
        ]
        top = r.get("top")
        if top:
            out.append(
                "top similarities: "
                + ", ".join(f"#{row - self.first_row} {s:.3f}" for row, s in top)
            )
        if self.grasp is not None:
            g = self.grasp
            q = "" if self.grasp_quality is None else f", Q_f {self.grasp_quality:.2f}"
            out.append(
                f"grasp ({self.grasp_source}) x {g[0]:.0f} y {g[1]:.0f} theta {math.degrees(g[2]):.0f} deg "
                f"w {g[3]:.1f} h {g[4]:.1f} px{q}; {len(self.gt_grasps)} ground-truth grasps on the target"
            )
        out.append(f"diagnosis: {self.diagnosis()}")
        out.append("supports: " + ", ".join(self.support_keys))
        out.append(
            "legend: outlines = candidates, magenta fill = chosen, dashed white = ground-truth mask, "
            "green = predicted grasp (thick jaw plates), yellow = ground-truth grasps"
        )
        return out

    def summary(self) -> str:
        """One line: the episode's numbers and diagnosis."""
        r = self.row
        sim = "-" if r.get("similarity") is None else f"{r['similarity']:.3f}"
        hit = lambda v: "-" if v is None else ("hit" if v else "miss")  # noqa: E731
        chosen = "none" if self.chosen < 0 else f"#{self.chosen}"
        return (
            f"{r['query']} class {r['class_id']}: chosen {chosen} of {len(self.candidate_masks)} "
            f"(similarity {sim}), mask IoU {r['mask_iou']:.3f}, A_sem {hit(r.get('a_sem'))}, "
            f"A_semGR {hit(r.get('a_sem_gr'))}; {self.diagnosis()}"
        )

    def figure(self, scale: float | None = None, seed: int = 0) -> np.ndarray:
        """The picture (``sgcli.viz.episode_figure``): the chosen, the top-5 and the best candidate labelled."""
        top = {row - self.first_row: s for row, s in self.row.get("top") or []}
        keep = set(top) | {self.chosen, self.best}
        labels = [
            (f"#{i} {top[i]:.2f}" if i in top else f"#{i}") if i in keep else ""
            for i in range(len(self.candidate_masks))
        ]
        return episode_figure(
            self.frame.rgb,
            self.candidate_masks,
            self.chosen,
            self.heatmap,
            self.supports,
            self.grasp,
            self.gt_grasps,
            self.gt_mask,
            self.title(),
            self.lines(),
            candidate_labels=labels,
            support_labels=self.support_keys,
            scale=scale,
            seed=seed,
        )


def episode_details(
    dataset: Dataset,
    paths: ScorePaths,
    row: Mapping | tuple[EpisodeResults, int],
    heads=None,
    device: str = "cpu",
    *,
    candidates: CandidateStore | None = None,
    iou_mode: str = "exact",
    seed: int = 0,
) -> EpisodeDetails:
    """Load one episode (see the module docstring for ``row``).

    Args:
        heads: a heads checkpoint path, a ``HeadsCheckpoint``, a :class:`~sgcli.grasp.predict.GraspPredictor` or None
            (use the row's ``grasp`` if it has one).
        candidates: an open candidates file (default: open ``paths.candidates`` for this call).
        iou_mode: A_semGR's rectangle IoU, ``exact`` or ``raster`` (as ``evaluate --iou-mode``).
    """
    from sgcli.metrics.grasping import grasp_hits

    if isinstance(row, tuple):
        row = episode_row(*row)
    row = dict(row)
    if candidates is None:
        with open_candidates(paths.candidates) as store:
            return episode_details(
                dataset, paths, row, heads, device, candidates=store, iou_mode=iou_mode, seed=seed
            )
    query = row["query"]
    frame = dataset.load(query)
    if query not in candidates.table.position:
        raise DataError(
            f"{paths.candidates}: no candidates for {query}; run `sgcli propose` on its split"
        )
    rows = candidates.rows_of(query)
    rles = candidates.rles(query)
    masks = list(rle_utils.decode(rles)) if rles else []
    chosen_row = int(row.get("chosen_row", -1))
    chosen = -1
    heatmap = None
    if chosen_row >= 0:
        if not rows.start <= chosen_row < rows.stop:
            raise DataError(
                f"{paths.candidates}: row {chosen_row} is not a candidate of {query} (rows {rows.start}..{rows.stop - 1}); "
                "the episodes were scored on other candidates: rerun `sgcli score`"
            )
        chosen = chosen_row - rows.start
        heatmap = candidates.table.read("heatmaps", slice(chosen_row, chosen_row + 1))[0]
    class_id = int(row["class_id"])
    gt_mask = frame.class_mask(class_id)
    instance_ids = [j for j, c in frame.instance_classes.items() if c == class_id]
    gt_grasps = frame.grasps.rects[np.isin(frame.grasps.instance_ids, instance_ids)].astype(
        np.float64
    )
    supports, support_keys = [], []
    for text in row.get("supports", []):
        key, inst = _parse_support(text)
        support = dataset.load(key)
        supports.append((support.rgb, support.instance_mask(inst)))
        support_keys.append(f"{key}#{inst}")
    ious = np.array([_iou(m, gt_mask) for m in masks])
    if row.get("mask_iou") is None:
        row["mask_iou"] = (
            float(ious[chosen]) if chosen >= 0 else _iou(np.zeros_like(gt_mask), gt_mask)
        )
    source, quality = ("results" if row.get("grasp") is not None else ""), None
    if heads is not None:
        predictor = heads if isinstance(heads, GraspPredictor) else GraspPredictor(heads, device, seed)
        rect = None
        if chosen >= 0 and frame.depth is not None:
            fx = float(frame.intrinsics[0, 0]) if frame.intrinsics is not None else None
            decoded = predictor.grasp(frame.depth, heatmap, fx)
            rect, quality = decoded.rect, decoded.quality
        sem, sem_gr = grasp_hits(rect, gt_grasps, iou_mode, (frame.height, frame.width))
        row.update(
            {
                "grasp": None if rect is None else [float(v) for v in rect],
                "a_sem": sem,
                "a_sem_gr": sem_gr,
            }
        )
        source = "heads" if rect is not None else ""
    elif row.get("grasp") is not None and row.get("a_sem") is None:
        sem, sem_gr = grasp_hits(
            np.asarray(row["grasp"], np.float64), gt_grasps, iou_mode, (frame.height, frame.width)
        )
        row.update({"a_sem": sem, "a_sem_gr": sem_gr})
    return EpisodeDetails(
        row=row,
        frame=frame,
        candidate_masks=masks,
        first_row=rows.start,
        chosen=chosen,
        heatmap=heatmap,
        supports=supports,
        support_keys=support_keys,
        gt_mask=gt_mask,
        gt_grasps=gt_grasps,
        candidate_ious=ious,
        grasp_source=source,
        grasp_quality=quality,
        class_name=dataset.class_names().get(class_id, ""),
    )


def render_episode(
    dataset: Dataset,
    paths: ScorePaths,
    row: Mapping | tuple[EpisodeResults, int],
    heads=None,
    device: str = "cpu",
    *,
    candidates: CandidateStore | None = None,
    iou_mode: str = "exact",
    scale: float | None = None,
    seed: int = 0,
) -> np.ndarray:
    """The picture of one episode, (H', W', 3) uint8 RGB (arguments as :func:`episode_details`)."""
    details = episode_details(
        dataset, paths, row, heads, device, candidates=candidates, iou_mode=iou_mode, seed=seed
    )
    return details.figure(scale, seed)


# ---- the report ------------------------------------------------------------------------------

_CSS = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}
table{border-collapse:collapse;margin:8px 0 16px}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f0f0f0}td.l,th.l{text-align:left}code{background:#f4f4f4;padding:1px 4px}
figure{margin:12px 0 28px}figcaption{font-size:14px;margin:4px 0}img{max-width:100%;border:1px solid #ddd}
.note{color:#a33}.charts img{margin-right:12px;vertical-align:top}
"""
_METRICS = (
    ("miou", "mIoU"),
    ("fb_iou", "FB-IoU"),
    ("ap", "AP"),
    ("ap50", "AP50"),
    ("ar1", "AR1"),
    ("a_sem", "A_sem"),
    ("a_sem_gr", "A_semGR"),
    ("present_precision", "present P"),
    ("present_recall", "present R"),
)


def _pct(value) -> str:
    return "-" if value is None or not math.isfinite(float(value)) else f"{100 * float(value):.1f}"


def _esc(value) -> str:
    return html.escape(str(value))


def run_name(run: Mapping) -> str:
    """``10i fold 0, 1-shot``: how a run is named in the report."""
    fold = "" if run.get("fold") is None else f" fold {run['fold']}"
    return f"{run['split']}{fold}, {run['shots']}-shot"


def _run_tag(run: Mapping, i: int) -> str:
    stem = Path(str(run.get("episodes_file") or "")).stem
    return stem.removeprefix("episodes-") if stem else f"run{i}"


def _rows_file(run: Mapping, results_json: Path) -> Path | None:
    name = run.get("episodes_file")
    if not name:
        return None
    for path in (Path(name), results_json.parent / Path(name).name):
        if path.is_file():
            return path
    return None


def _read_rows(path: Path) -> list[dict]:
    try:
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except (OSError, ValueError) as exc:
        raise DataError(
            f"{path}: not a readable per-episode file ({exc}); rerun `sgcli evaluate`"
        ) from None


def _merge_top(rows: list[dict], paths: ScorePaths, config: Mapping, run: Mapping) -> None:
    """Number the rows and add each episode's top-5 similarities from its episodes file, when found."""
    for i, row in enumerate(rows):
        row.setdefault("episode", i)
    name = episodes_name(
        run["split"],
        run.get("fold"),
        int(run["shots"]),
        int(config.get("seed", 0)),
        config.get("support_mode"),
    )
    try:
        scored = read_episodes(paths.folder / name)
    except SgcliError:
        return  # the pictures just lack the other candidates' similarities
    if len(scored.episodes) != len(rows):
        return
    for i, row in enumerate(rows):
        if (
            scored.episodes[i].query == row["query"]
            and scored.episodes[i].class_id == row["class_id"]
        ):
            row.setdefault("top", episode_row(scored, i)["top"])


def _failed(row: Mapping) -> bool:
    return (
        row["mask_iou"] < MASK_FAIL_IOU or row.get("a_sem") is False or row.get("a_sem_gr") is False
    )


def failure_order(rows: list[dict]) -> list[int]:
    """Failed episodes, worst first: lowest mask IoU, then A_sem missed, then A_semGR missed."""
    failed = [i for i, r in enumerate(rows) if _failed(r)]
    return sorted(
        failed,
        key=lambda i: (
            rows[i]["mask_iou"],
            bool(rows[i].get("a_sem")),
            bool(rows[i].get("a_sem_gr")),
            i,
        ),
    )


def _class_label(class_id, names: dict) -> str:
    name = names.get(int(class_id))
    return f"{class_id} {name}" if name else str(class_id)


def _show_command(
    config: Mapping, run: Mapping, i: int, paths: ScorePaths, results_dir: Path, default_mode: str
) -> str:
    """The ``sgcli show`` command line that draws episode ``i`` of ``run`` again."""
    parts = ["sgcli show", str(config.get("dataset", "")), "--split", str(run["split"])]
    if run.get("fold") is not None:
        parts += ["--fold", str(run["fold"])]
    parts += [
        "--shots",
        str(run["shots"]),
        "--seed",
        str(config.get("seed", 0)),
        "--episode",
        str(i),
    ]
    for option, value, default in (
        ("--segmentator", config.get("segmentator"), "classic"),
        ("--scorer", config.get("scorer"), "handcrafted"),
        ("--support-mode", config.get("support_mode"), default_mode),
        ("--camera", config.get("camera"), "kinect"),
    ):
        if value not in (None, default):
            parts += [option, str(value)]
    if config.get("root"):
        parts += ["--root", str(config["root"])]
    parts += ["--cache", str(paths.folder.parent.parent), "--results", str(results_dir)]
    parts += ["--out", f"episode-{i}.png"]
    return " ".join(parts)


def _config_json(value) -> str:
    if isinstance(value, str):
        try:
            value = json.loads(value)
        except ValueError:
            return value
    return json.dumps(value)


def _run_charts(
    run: Mapping, rows: list[dict], tag: str, names: dict
) -> list[tuple[str, np.ndarray, str]]:
    """(file name, image, alt text) of a run's bar charts: class IoU, the mask IoU histogram and,
    when the rows have grasps, A_sem / A_semGR per class."""
    charts = []
    class_iou = run.get("class_iou") or {}
    if class_iou:
        ids = sorted(class_iou, key=int)
        labels = [_class_label(c, names) for c in ids]
        chart = bar_chart(labels, [class_iou[c] for c in ids], f"{run_name(run)}: class IoU (%)")
        charts.append((f"{tag}-class-iou.png", chart, "class IoU"))
    if rows:
        counts = np.histogram([r["mask_iou"] for r in rows], bins=10, range=(0.0, 1.0))[0]
        title = f"{run_name(run)}: mask IoU of the {len(rows)} episodes (% per bin, bin start)"
        labels = [f"{b / 10:.1f}" for b in range(10)]
        chart = bar_chart(labels, counts / len(rows), title, mean_line=False)
        charts.append((f"{tag}-iou-histogram.png", chart, "mask IoU histogram"))
    graded = [r for r in rows if r.get("a_sem") is not None]
    if graded:
        ids = sorted({int(r["class_id"]) for r in graded})
        values = [
            [
                float(np.mean([bool(r[m]) for r in graded if int(r["class_id"]) == c]))
                for m in ("a_sem", "a_sem_gr")
            ]
            for c in ids
        ]
        title = f"{run_name(run)}: A_sem and A_semGR per class (%)"
        labels = [_class_label(c, names) for c in ids]
        chart = bar_chart(labels, values, title, legend=["A_sem", "A_semGR"])
        charts.append((f"{tag}-class-grasp.png", chart, "A_sem / A_semGR per class"))
    return charts


def write_report(
    dataset: Dataset,
    results_json: Path,
    paths: ScorePaths,
    out_dir: Path,
    samples: int = 8,
    failures: int = 8,
    seed: int = 0,
    heads=None,
    device: str = "cpu",
    progress: Progress | None = None,
) -> Path:
    """Write ``out_dir/index.html`` (and its pictures under ``out_dir/images``) for one evaluation.

    Args:
        results_json: the ``results-<split>.json`` of ``sgcli evaluate``; its runs'
            per-episode files are found where it says, else beside it.
        paths: where the candidates are (``ScorePaths.of(cache, dataset, segmentator, scorer)``).
        samples: episodes drawn at random (seeded) per run.
        failures: the worst failed episodes per run (mask IoU < 0.5, or a grasp missed).
        heads: a checkpoint to predict grasps again; None (the default) draws the grasps of the
            per-episode files, which are the ones the metrics counted.
        progress: ``(done, total)`` callback over the episode pictures.

    Returns:
        The path of ``index.html``.
    """
    results_json = Path(results_json)
    out_dir = Path(out_dir)
    try:
        summary = json.loads(results_json.read_text())
        config, runs = summary["config"], summary["runs"]
    except FileNotFoundError:
        raise SgcliError(f"{results_json}: no results file; run `sgcli evaluate` first") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DataError(
            f"{results_json}: not an sgcli results file ({exc}); rerun `sgcli evaluate`"
        ) from None
    if config.get("dataset") not in (None, dataset.name):
        raise ConfigError(
            f"{results_json}: results of {config.get('dataset')!r}, not {dataset.name}; pass the matching dataset"
        )
    images = out_dir / "images"
    try:
        images.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SgcliError(
            f"{out_dir}: cannot create the report folder ({exc.strerror}); pick a writable folder"
        ) from None
    names = dataset.class_names()
    iou_mode = config.get("iou_mode", "exact")
    predictor = GraspPredictor(heads, device, seed) if heads is not None else None

    plans = []  # (run, tag, rows file, rows, sample indices, failure indices)
    for i, run in enumerate(runs):
        tag = _run_tag(run, i)
        path = _rows_file(run, results_json)
        rows = _read_rows(path) if path is not None else []
        _merge_top(rows, paths, config, run)
        rng = np.random.default_rng(seed)
        sample = (
            sorted(int(j) for j in rng.choice(len(rows), min(samples, len(rows)), replace=False))
            if rows
            else []
        )
        plans.append((run, tag, path, rows, sample, failure_order(rows)[:failures]))
    total = sum(len(set(p[4]) | set(p[5])) for p in plans)
    summaries: dict[tuple[str, int], str] = {}

    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>sgcli report: {_esc(config.get('dataset'))} {_esc(config.get('split'))}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{_esc(config.get('dataset'))} {_esc(config.get('split'))}: "
        f"{_esc(config.get('segmentator'))} + {_esc(config.get('scorer'))}</h1>",
        f"<p>From <code>{_esc(results_json)}</code>. Metrics in %. Episode pictures: see "
        "<code>docs/visualize.md</code> for what each panel shows.</p>",
        "<h2>Configuration</h2><table>",
    ]
    for key, value in config.items():
        if key == "candidates" or isinstance(value, dict):
            value = _config_json(value)
            parts.append(f"<tr><th class='l'>{_esc(key)}</th><td class='l'><details><summary>show</summary>"
                         f"<code>{_esc(value)}</code></details></td></tr>")  # fmt: skip
        else:
            parts.append(f"<tr><th class='l'>{_esc(key)}</th><td class='l'>{_esc(value)}</td></tr>")
    parts.append("</table>")

    shown = [(k, label) for k, label in _METRICS if any(r.get(k) is not None for r in runs)]
    parts.append("<h2>Metrics</h2><table><tr><th class='l'>run</th><th>episodes</th>")
    parts += [f"<th>{label}</th>" for _, label in shown] + ["<th>seconds</th></tr>"]
    for run in runs:
        cells = "".join(f"<td>{_pct(run.get(k))}</td>" for k, _ in shown)
        parts.append(f"<tr><td class='l'><a href='#{_esc(_run_tag(run, runs.index(run)))}'>{_esc(run_name(run))}</a></td>"
                     f"<td>{run.get('episodes')}</td>{cells}<td>{float(run.get('seconds', 0)):.1f}</td></tr>")  # fmt: skip
    parts.append("</table>")
    means = summary.get("mean_over_folds") or {}
    if len({r.get("fold") for r in runs}) > 1 and means:
        parts.append("<h3>Mean over folds</h3><table><tr><th>shots</th>")
        keys = [(k, label) for k, label in _METRICS if any(k in m for m in means.values())]
        parts += [f"<th>{label}</th>" for _, label in keys] + ["</tr>"]
        for k, m in means.items():
            parts.append(
                f"<tr><td>{_esc(k)}</td>"
                + "".join(f"<td>{_pct(m.get(key))}</td>" for key, _ in keys)
                + "</tr>"
            )
        parts.append("</table>")

    with open_candidates(paths.candidates) as candidates:
        for run, tag, path, rows, sample, worst in plans:
            parts.append(f"<h2 id='{_esc(tag)}'>{_esc(run_name(run))}</h2>")
            charts = _run_charts(run, rows, tag, names)
            parts.append("<div class='charts'>")
            for name, chart, alt in charts:
                save_image(images / name, chart)
                parts.append(
                    f"<img src='images/{_esc(name)}' alt='{_esc(alt)}' width='{chart.shape[1]}' height='{chart.shape[0]}'>"
                )
            parts.append("</div>")
            if path is None:
                parts.append(
                    f"<p class='note'>per-episode file {_esc(run.get('episodes_file'))} not found: no episode pictures.</p>"
                )
                continue
            default_mode = dataset.episode_protocol(run["split"]).support_mode
            parts.append(f"<p>Per-episode rows: <code>{_esc(path)}</code> ({len(rows)} episodes, "
                         f"{sum(_failed(r) for r in rows)} failed: mask IoU &lt; {MASK_FAIL_IOU} or a grasp missed).</p>")  # fmt: skip
            for heading, indices in (
                (f"Sample of {len(sample)} episodes (seed {seed})", sample),
                (f"Worst {len(worst)} failures", worst),
            ):
                parts.append(f"<h3>{_esc(heading)}</h3>")
                if not indices:
                    parts.append("<p>none</p>")
                for j in indices:
                    name = f"{tag}-ep{j:04d}.png"
                    if (tag, j) not in summaries:
                        details = episode_details(
                            dataset,
                            paths,
                            rows[j],
                            predictor,
                            device,
                            candidates=candidates,
                            iou_mode=iou_mode,
                            seed=seed,
                        )
                        save_image(images / name, details.figure(seed=seed))
                        summaries[tag, j] = details.summary()
                        if progress is not None:
                            progress(len(summaries), total)
                    again = _show_command(config, run, j, paths, results_json.parent, default_mode)
                    parts.append(
                        f"<figure id='{_esc(tag)}-{j}'><figcaption><b>episode {j}</b>: "
                        f"{_esc(summaries[tag, j])}<br><code>{_esc(again)}</code></figcaption>"
                        f"<img src='images/{_esc(name)}' alt='episode {j}'></figure>"
                    )
    parts.append("</body></html>")
    page = out_dir / "index.html"
    try:
        page.write_text("\n".join(parts))
    except OSError as exc:
        raise SgcliError(
            f"{page}: cannot write the report ({exc.strerror}); pick a writable folder"
        ) from None
    return page
