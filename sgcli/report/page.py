"""The HTML report of an evaluation (``sgcli evaluate --report DIR``).

``index.html`` holds the configuration, the metrics table of every run of a
results JSON (``sgcli.report.tables``), per-class bar charts (a table where a
chart would have fewer than ``MIN_BARS`` bars) and pictures of a seeded sample
of episodes and of the worst failures (``sgcli.report.episodes``), each with the
``sgcli show`` command that draws it again.

Size: the worst failures are drawn at full size, the sampled episodes as
thumbnails at half that scale, both as WebP (lossy, quality ``WEBP_QUALITY``: a
320x240 frame's picture is about 70 KB at full size and 45 KB as a thumbnail,
against 280-450 KB as PNG); the charts stay PNG. The demo's report (4 runs of 8
sampled and 8 worst episodes) is then under 5 MB: ``EPISODE_BYTES`` a picture.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sgcli.datasets.base import Dataset
from sgcli.errors import ConfigError, DataError, SgcliError
from sgcli.grasp.predict import GraspPredictor
from sgcli.report.drawing import bar_chart, display_scale
from sgcli.report.episodes import MASK_FAIL_IOU, episode_details, episode_row, save_image
from sgcli.report.tables import comparison_lines, metrics_table, pct, run_name
from sgcli.store.atomic import atomic_write_bytes, atomic_write_text
from sgcli.store.candidates import open_candidates
from sgcli.store.episodes import read_episodes
from sgcli.store.layout import EpisodesKey, RunLayout
from sgcli.structures.progress import Progress

_CSS = """
body{font-family:system-ui,sans-serif;margin:24px;color:#222;max-width:1400px}
table{border-collapse:collapse;margin:8px 0 16px}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f0f0f0}td.l,th.l{text-align:left}code{background:#f4f4f4;padding:1px 4px}
figure{margin:12px 0 28px}figcaption{font-size:14px;margin:4px 0}img{max-width:100%;border:1px solid #ddd}
.note{color:#a33}.charts img,.charts table{margin-right:12px;vertical-align:top;display:inline-table}
.thumbs{display:flex;flex-wrap:wrap;gap:0 16px}.thumbs figure{margin:8px 0 20px;width:min-content}.caption{font-size:14px;color:#444}
"""

#: the fewest bars a per-class chart is drawn with; fewer are a table
MIN_BARS = 3
#: WebP quality of the episode pictures (lossy; 80 keeps the text and the 1-px lines sharp)
WEBP_QUALITY = 80
#: the bytes an episode picture may take on average (what keeps the demo's report under 5 MB:
#: 4 runs x 16 pictures x 75 KB; tests/test_viz.py holds a report to it)
EPISODE_BYTES = 75_000
#: the bytes a run's charts may take beside its pictures
CHART_BYTES = 60_000
#: the page that explains the pictures, beside the package in a checkout (absent from an install without docs/)
_DOCS_PAGE = Path(__file__).resolve().parents[2] / "docs" / "visualize.md"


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


@dataclass
class Chart:
    """A run's bar chart, or the table shown instead of a chart of fewer than ``MIN_BARS`` bars."""

    name: str  # the picture's file name
    title: str
    labels: list[str]
    values: np.ndarray  # (n, m) fractions
    legend: list[str] | None = None
    mean_line: bool = True

    @property
    def as_table(self) -> bool:
        return len(self.labels) < MIN_BARS

    def image(self) -> np.ndarray:
        return bar_chart(self.labels, self.values, self.title, legend=self.legend, mean_line=self.mean_line)

    def html(self) -> str:
        """The values as a table (%), with the chart's title as its caption."""
        series = self.legend or ["%"]
        head = "<tr><th class='l'></th>" + "".join(f"<th>{_esc(c)}</th>" for c in series) + "</tr>"
        rows = "".join(
            f"<tr><td class='l'>{_esc(label)}</td>" + "".join(f"<td>{pct(v)}</td>" for v in row) + "</tr>"
            for label, row in zip(self.labels, np.asarray(self.values, np.float64).reshape(len(self.labels), -1))
        )
        note = f"{len(self.labels)} {'class' if len(self.labels) == 1 else 'classes'}: a table, not a chart"
        return f"<table><caption>{_esc(self.title)} ({note})</caption>{head}{rows}</table>"


def _run_charts(run: Mapping, rows: list[dict], tag: str, names: dict) -> list[Chart]:
    """A run's bar charts: class IoU, the mask IoU histogram and, when the rows have grasps,
    A_sem / A_semGR per class."""
    charts = []
    class_iou = run.get("class_iou") or {}
    if class_iou:
        ids = sorted(class_iou, key=int)
        labels = [_class_label(c, names) for c in ids]
        values = np.array([[class_iou[c]] for c in ids], np.float64)
        charts.append(Chart(f"{tag}-class-iou.png", f"{run_name(run)}: class IoU (%)", labels, values))
    if rows:
        counts = np.histogram([r["mask_iou"] for r in rows], bins=10, range=(0.0, 1.0))[0]
        title = f"{run_name(run)}: mask IoU of the {len(rows)} episodes (% per bin, bin start)"
        labels = [f"{b / 10:.1f}" for b in range(10)]
        values = (counts / len(rows))[:, None]
        charts.append(Chart(f"{tag}-iou-histogram.png", title, labels, values, mean_line=False))
    graded = [r for r in rows if r.get("a_sem") is not None]
    if graded:
        ids = sorted({int(r["class_id"]) for r in graded})
        values = np.array(
            [
                [
                    float(np.mean([bool(r[m]) for r in graded if int(r["class_id"]) == c]))
                    for m in ("a_sem", "a_sem_gr")
                ]
                for c in ids
            ]
        )
        title = f"{run_name(run)}: A_sem and A_semGR per class (%)"
        labels = [_class_label(c, names) for c in ids]
        charts.append(Chart(f"{tag}-class-grasp.png", title, labels, values, legend=["A_sem", "A_semGR"]))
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


#: what a configuration field set to None means, where that is worth a line (others are hidden)
_NONE_MEANS = {"heads": "none (grasps: the mask-axis rule's only)"}


def _applies(value) -> bool:
    """False for a field that does not apply to the run: None, or a list of Nones (``folds`` of a split without folds)."""
    if isinstance(value, (list, tuple)):
        return any(v is not None for v in value)
    return value is not None


def config_section(config: Mapping) -> list[str]:
    """The configuration table; fields that do not apply (None, e.g. ``grasp_assignment`` of a
    dataset without the option) are left out, but for ``heads``, which says there were none."""
    parts = ["<h2>Configuration</h2><table>"]
    for key, value in config.items():
        if not _applies(value):
            if key not in _NONE_MEANS:
                continue
            value = _NONE_MEANS[key]
        if key == "candidates" or isinstance(value, dict):
            value = _config_json(value)
            parts.append(f"<tr><th class='l'>{_esc(key)}</th><td class='l'><details><summary>show</summary>"
                         f"<code>{_esc(value)}</code></details></td></tr>")  # fmt: skip
        else:
            parts.append(f"<tr><th class='l'>{_esc(key)}</th><td class='l'>{_esc(value)}</td></tr>")
    parts.append("</table>")
    return parts


def same_hits(plans: list[RunPlan], first: str, second: str) -> int | None:
    """The number of episodes graded by both ``first`` and ``second`` (per-episode keys), when
    the two agree on every one of them in every run, else None."""
    both = [(r.get(first), r.get(second)) for p in plans for r in p.rows]
    both = [(a, b) for a, b in both if a is not None and b is not None]
    return len(both) if both and all(bool(a) == bool(b) for a, b in both) else None


def docs_link(page: Path | None = _DOCS_PAGE) -> str:
    """A link to docs/visualize.md: the page in this checkout when there is one, else its name."""
    if page is not None and page.is_file():
        return f"<a href='{_esc(page.as_uri())}'>docs/visualize.md</a>"
    return "docs/visualize.md (in sgcli's repository)"


def legend_section() -> str:
    """What the episode pictures show, in short (the whole of it: docs/visualize.md)."""
    return (
        "<p class='caption'>Episode pictures, left: the query, every candidate outlined in its own colour "
        "and labelled <code>#i similarity</code> (the chosen, the top 5 and the best against the ground "
        "truth), the <b>chosen</b> outlined white on black, the ground-truth mask dashed yellow, the "
        "predicted grasp green (its two jaw plates thick). Right: the chosen candidate's heatmap (blue 0, "
        "red 1) with the best-scored ground-truth grasps (thin yellow) and the predicted grasp. Below: the "
        f"supports (masked crops) and the numbers. What each part means: {docs_link()}.</p>"
    )


def metrics_section(plans: list[RunPlan]) -> list[str]:
    table = metrics_table([p.run for p in plans], "", with_seconds=True, run_names=True)
    parts = ["<h2>Metrics</h2>", table.to_html(links={i: p.tag for i, p in enumerate(plans)})]
    same = same_hits(plans, "a_sem", "a_sem_rule")
    if same:
        parts.append(
            f"<p class='caption'>A_sem and A_sem rule agree in all {same} episodes: both grasps lie on the "
            "same chosen mask, and A_sem asks only that the grasp's centre lie inside one of the target's "
            "ground-truth rectangles. Where those cover the whole object (the synthetic default labels "
            "grasps all over each object), any grasp on the chosen mask hits exactly when the chosen mask "
            "is the target, so A_sem measures the segmentation; A_semGR (rectangle IoU and angle) is where "
            "the heads and the rule differ.</p>"
        )
    compared = comparison_lines([p.run for p in plans])
    if compared:
        parts.append("<ul>" + "".join(f"<li>{_esc(line)}</li>" for line in compared) + "</ul>")
    return parts


def write_picture(path: Path, rgb: np.ndarray, quality: int = WEBP_QUALITY) -> int:
    """Write an RGB picture as WebP (lossy, ``quality`` 1-100) through a temporary file; its bytes."""
    ok, encoded = cv2.imencode(".webp", cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_WEBP_QUALITY, int(quality)])  # fmt: skip
    if not ok:
        raise SgcliError(f"{path}: OpenCV cannot encode WebP here; pick another --report folder")
    atomic_write_bytes(path, encoded.tobytes(), "--report")
    return len(encoded)


def thumbnail_scale(height: int, width: int) -> float:
    """The scale of a sampled episode's picture: half the full picture's (:func:`display_scale`),
    so a 320x240 frame is drawn at its own size and a 160x120 one at 2x."""
    return display_scale(height, width) / 2


class _EpisodePictures:
    """Draws each episode once (a sampled episode can also be among the worst): the worst at full
    size, the others as thumbnails."""

    def __init__(self, dataset, paths, candidates, predictor, device, iou_mode, seed, images, total, progress):
        self.dataset, self.paths, self.candidates = dataset, paths, candidates
        self.predictor, self.device, self.iou_mode, self.seed = predictor, device, iou_mode, seed
        self.images, self.total, self.progress = images, total, progress
        self.drawn: dict[tuple[str, int], tuple[str, str, bool]] = {}  # (tag, j) -> summary, file, full size

    def picture(self, plan: RunPlan, j: int) -> tuple[str, str, bool]:
        """Episode ``j``'s one-line summary, picture file name and whether it is at full size."""
        if (plan.tag, j) not in self.drawn:
            details = episode_details(
                self.dataset, self.paths, plan.rows[j], self.predictor, self.device,
                candidates=self.candidates, iou_mode=self.iou_mode, seed=self.seed,
            )  # fmt: skip
            full = j in plan.worst
            frame = details.frame
            scale = None if full else thumbnail_scale(frame.height, frame.width)
            name = f"{plan.tag}-ep{j:04d}{'' if full else '-thumb'}.webp"
            write_picture(self.images / name, details.figure(scale=scale, seed=self.seed))
            self.drawn[plan.tag, j] = details.summary(), name, full
            if self.progress is not None:
                self.progress(len(self.drawn), self.total)
        return self.drawn[plan.tag, j]


def run_section(
    plan: RunPlan, pictures: _EpisodePictures, config: Mapping, results_json: Path, names: dict
) -> list[str]:
    """A run's heading, charts (tables where a chart would have too few bars) and episode pictures."""
    tag, run = plan.tag, plan.run
    parts = [f"<h2 id='{_esc(tag)}'>{_esc(run_name(run))}</h2>", "<div class='charts'>"]
    for chart in _run_charts(run, plan.rows, tag, names):
        if chart.as_table:
            parts.append(chart.html())
            continue
        image = chart.image()
        save_image(pictures.images / chart.name, image)
        parts.append(
            f"<img src='images/{_esc(chart.name)}' alt='{_esc(chart.title)}' width='{image.shape[1]}' height='{image.shape[0]}'>"
        )
    parts.append("</div>")
    if plan.rows_path is None:
        parts.append(
            f"<p class='note'>per-episode file {_esc(run.get('episodes_file'))} not found: no episode pictures.</p>"
        )
        return parts
    default_mode = pictures.dataset.episode_protocol(run["split"]).support_mode
    parts.append(f"<p>Per-episode rows: <code>{_esc(plan.rows_path)}</code> ({len(plan.rows)} episodes, "
                 f"{sum(_failed(r) for r in plan.rows)} failed: mask IoU &lt; {MASK_FAIL_IOU} or a grasp missed). "
                 "The worst failures are drawn at full size, the other sampled episodes as thumbnails at half "
                 "that scale; the <code>sgcli show</code> command under each draws it at full size.</p>")  # fmt: skip
    shown: set[int] = set()
    for heading, indices, css in (
        (f"Sample of {len(plan.sample)} episodes (seed {pictures.seed})", plan.sample, "thumbs"),
        (f"Worst {len(plan.worst)} failures", plan.worst, "full"),
    ):
        parts.append(f"<h3>{_esc(heading)}</h3><div class='{css}'>")
        if not indices:
            parts.append("<p>none</p>")
        for j in indices:
            summary, name, full = pictures.picture(plan, j)
            again = _show_command(config, run, j, pictures.paths, results_json.parent, default_mode)
            anchor = "" if j in shown else f" id='{_esc(tag)}-{j}'"
            shown.add(j)
            size = "" if full else " (thumbnail)"
            parts.append(
                f"<figure{anchor}><figcaption><b>episode {j}</b>{size}: "
                f"{_esc(summary)}<br><code>{_esc(again)}</code></figcaption>"
                f"<img src='images/{_esc(name)}' alt='episode {j}'></figure>"
            )
        parts.append("</div>")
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
        f"<p>From <code>{_esc(results_json)}</code>. Metrics in %.</p>",
        legend_section(),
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
