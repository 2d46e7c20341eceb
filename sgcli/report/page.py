"""The HTML report of an evaluation (``sgcli evaluate --report DIR``).

``index.html`` holds the configuration, the metrics table of every run of a
results JSON (``sgcli.report.tables``), per-class bar charts and pictures of a
seeded sample of episodes and of the worst failures (``sgcli.report.episodes``),
each with the ``sgcli show`` command that draws it again.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sgcli.datasets.base import Dataset
from sgcli.errors import ConfigError, DataError, SgcliError
from sgcli.grasp.predict import GraspPredictor
from sgcli.report.drawing import bar_chart
from sgcli.report.episodes import MASK_FAIL_IOU, episode_details, episode_row, save_image
from sgcli.report.tables import comparison_lines, metrics_table, run_name
from sgcli.store.atomic import atomic_write_text
from sgcli.store.candidates import open_candidates
from sgcli.store.episodes import read_episodes
from sgcli.store.layout import EpisodesKey, RunLayout
from sgcli.structures.progress import Progress

_CSS = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}
table{border-collapse:collapse;margin:8px 0 16px}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f0f0f0}td.l,th.l{text-align:left}code{background:#f4f4f4;padding:1px 4px}
figure{margin:12px 0 28px}figcaption{font-size:14px;margin:4px 0}img{max-width:100%;border:1px solid #ddd}
.note{color:#a33}.charts img{margin-right:12px;vertical-align:top}
"""

def _esc(value) -> str:
    return html.escape(str(value))


def _run_tag(run: Mapping, i: int) -> str:
    return str((run.get("extra") or {}).get("evaluation_tag") or f"run{i}")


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


def _merge_top(rows: list[dict], paths: RunLayout, config: Mapping, run: Mapping) -> None:
    """Number the rows and add each episode's top-5 similarities from its episodes file, when found."""
    for i, row in enumerate(rows):
        row.setdefault("episode", i)
    key = EpisodesKey(
        run["split"],
        run.get("fold"),
        int(run["shots"]),
        int(config.get("seed", 0)),
        config.get("support_mode") or "other-image",
        int(config.get("finetune_steps") or 0),
    )
    try:
        scored = read_episodes(paths.episodes(key))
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
    config: Mapping, run: Mapping, i: int, paths: RunLayout, results_dir: Path, default_mode: str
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
        ("--embedder", config.get("embedder"), "handcrafted"),
        ("--support-mode", config.get("support_mode"), default_mode),
        ("--camera", config.get("camera"), "kinect"),
    ):
        if value not in (None, default):
            parts += [option, str(value)]
    if config.get("root"):
        parts += ["--root", str(config["root"])]
    parts += ["--cache", str(paths.cache.root), "--results", str(results_dir)]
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


@dataclass
class RunPlan:
    """What the report shows of one run: its rows and the episodes it draws."""

    run: Mapping
    tag: str
    rows_path: Path | None
    rows: list[dict]
    sample: list[int]
    worst: list[int]


def load_results(results_json: Path, dataset: Dataset) -> dict:
    """The results JSON of ``evaluate``, checked against the dataset."""
    try:
        summary = json.loads(Path(results_json).read_text())
        summary["config"], summary["runs"]  # noqa: B018 (both must be there)
    except FileNotFoundError:
        raise SgcliError(f"{results_json}: no results file; run `sgcli evaluate` first") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DataError(
            f"{results_json}: not an sgcli results file ({exc}); rerun `sgcli evaluate`"
        ) from None
    if summary["config"].get("dataset") not in (None, dataset.name):
        raise ConfigError(
            f"{results_json}: results of {summary['config'].get('dataset')!r}, not {dataset.name}; pass the matching dataset"
        )
    return summary


def plan_runs(
    summary: Mapping, results_json: Path, paths: RunLayout, samples: int, failures: int, seed: int
) -> list[RunPlan]:
    """For each run: its per-episode rows (with their top-5), a seeded sample and the worst failures."""
    plans = []
    for i, run in enumerate(summary["runs"]):
        path = _rows_file(run, results_json)
        rows = _read_rows(path) if path is not None else []
        _merge_top(rows, paths, summary["config"], run)
        rng = np.random.default_rng(seed)
        sample = (
            sorted(int(j) for j in rng.choice(len(rows), min(samples, len(rows)), replace=False))
            if rows
            else []
        )
        plans.append(RunPlan(run, _run_tag(run, i), path, rows, sample, failure_order(rows)[:failures]))
    return plans


def config_section(config: Mapping) -> list[str]:
    parts = ["<h2>Configuration</h2><table>"]
    for key, value in config.items():
        if key == "candidates" or isinstance(value, dict):
            value = _config_json(value)
            parts.append(f"<tr><th class='l'>{_esc(key)}</th><td class='l'><details><summary>show</summary>"
                         f"<code>{_esc(value)}</code></details></td></tr>")  # fmt: skip
        else:
            parts.append(f"<tr><th class='l'>{_esc(key)}</th><td class='l'>{_esc(value)}</td></tr>")
    parts.append("</table>")
    return parts


def metrics_section(plans: list[RunPlan]) -> list[str]:
    table = metrics_table([p.run for p in plans], "", with_seconds=True, run_names=True)
    parts = ["<h2>Metrics</h2>", table.to_html(links={i: p.tag for i, p in enumerate(plans)})]
    compared = comparison_lines([p.run for p in plans])
    if compared:
        parts.append("<ul>" + "".join(f"<li>{_esc(line)}</li>" for line in compared) + "</ul>")
    return parts


class _EpisodePictures:
    """Draws each episode once (a sampled episode can also be among the worst)."""

    def __init__(self, dataset, paths, candidates, predictor, device, iou_mode, seed, images, total, progress):
        self.dataset, self.paths, self.candidates = dataset, paths, candidates
        self.predictor, self.device, self.iou_mode, self.seed = predictor, device, iou_mode, seed
        self.images, self.total, self.progress = images, total, progress
        self.summaries: dict[tuple[str, int], str] = {}

    def summary(self, plan: RunPlan, j: int) -> str:
        name = f"{plan.tag}-ep{j:04d}.png"
        if (plan.tag, j) not in self.summaries:
            details = episode_details(
                self.dataset, self.paths, plan.rows[j], self.predictor, self.device,
                candidates=self.candidates, iou_mode=self.iou_mode, seed=self.seed,
            )  # fmt: skip
            save_image(self.images / name, details.figure(seed=self.seed))
            self.summaries[plan.tag, j] = details.summary()
            if self.progress is not None:
                self.progress(len(self.summaries), self.total)
        return self.summaries[plan.tag, j]


def run_section(
    plan: RunPlan, pictures: _EpisodePictures, config: Mapping, results_json: Path, names: dict
) -> list[str]:
    """A run's heading, charts and episode pictures."""
    tag, run = plan.tag, plan.run
    parts = [f"<h2 id='{_esc(tag)}'>{_esc(run_name(run))}</h2>", "<div class='charts'>"]
    for name, chart, alt in _run_charts(run, plan.rows, tag, names):
        save_image(pictures.images / name, chart)
        parts.append(
            f"<img src='images/{_esc(name)}' alt='{_esc(alt)}' width='{chart.shape[1]}' height='{chart.shape[0]}'>"
        )
    parts.append("</div>")
    if plan.rows_path is None:
        parts.append(
            f"<p class='note'>per-episode file {_esc(run.get('episodes_file'))} not found: no episode pictures.</p>"
        )
        return parts
    default_mode = pictures.dataset.episode_protocol(run["split"]).support_mode
    parts.append(f"<p>Per-episode rows: <code>{_esc(plan.rows_path)}</code> ({len(plan.rows)} episodes, "
                 f"{sum(_failed(r) for r in plan.rows)} failed: mask IoU &lt; {MASK_FAIL_IOU} or a grasp missed).</p>")  # fmt: skip
    for heading, indices in (
        (f"Sample of {len(plan.sample)} episodes (seed {pictures.seed})", plan.sample),
        (f"Worst {len(plan.worst)} failures", plan.worst),
    ):
        parts.append(f"<h3>{_esc(heading)}</h3>")
        if not indices:
            parts.append("<p>none</p>")
        for j in indices:
            summary = pictures.summary(plan, j)
            again = _show_command(config, run, j, pictures.paths, results_json.parent, default_mode)
            parts.append(
                f"<figure id='{_esc(tag)}-{j}'><figcaption><b>episode {j}</b>: "
                f"{_esc(summary)}<br><code>{_esc(again)}</code></figcaption>"
                f"<img src='images/{_esc(tag)}-ep{j:04d}.png' alt='episode {j}'></figure>"
            )
    return parts


def write_report(
    dataset: Dataset,
    results_json: Path,
    paths: RunLayout,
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
        results_json: the results JSON of ``sgcli evaluate``; its runs' per-episode
            files are found where it says, else beside it.
        paths: the run's cache layout (``CacheLayout.of(cache, dataset).run(segmentator, embedder)``).
        samples: episodes drawn at random (seeded) per run.
        failures: the worst failed episodes per run (mask IoU < 0.5, or a grasp missed).
        heads: a checkpoint to predict grasps again; None (the default) draws the grasps of the
            per-episode files, which are the ones the metrics counted.
        progress: ``(done, total)`` callback over the episode pictures.

    Returns:
        The path of ``index.html``.
    """
    results_json, out_dir = Path(results_json), Path(out_dir)
    summary = load_results(results_json, dataset)
    config = summary["config"]
    images = out_dir / "images"
    try:
        images.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SgcliError(
            f"{out_dir}: cannot create the report folder ({exc.strerror}); pick a writable folder"
        ) from None
    plans = plan_runs(summary, results_json, paths, samples, failures, seed)
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>sgcli report: {_esc(config.get('dataset'))} {_esc(config.get('split'))}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{_esc(config.get('dataset'))} {_esc(config.get('split'))}: "
        f"{_esc(config.get('segmentator'))} + {_esc(config.get('embedder'))}</h1>",
        f"<p>From <code>{_esc(results_json)}</code>. Metrics in %. Episode pictures: see "
        "<code>docs/visualize.md</code> for what each panel shows.</p>",
        *config_section(config),
        *metrics_section(plans),
    ]
    predictor = GraspPredictor(heads, device, seed) if heads is not None else None
    total = sum(len(set(p.sample) | set(p.worst)) for p in plans)
    names = dataset.class_names()
    with open_candidates(paths.candidates) as candidates:
        pictures = _EpisodePictures(
            dataset, paths, candidates, predictor, device, config.get("iou_mode", "exact"), seed,
            images, total, progress,
        )  # fmt: skip
        for plan in plans:
            parts += run_section(plan, pictures, config, results_json, names)
    parts.append("</body></html>")
    return atomic_write_text(out_dir / "index.html", "\n".join(parts))
