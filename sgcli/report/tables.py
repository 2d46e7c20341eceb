"""The results tables: one model, rendered for the terminal (rich), Markdown and HTML.

``evaluate`` prints :func:`metrics_table` in the terminal and writes
:func:`markdown_report` beside its results JSON; the HTML report shows the same
tables. Runs are the dicts of a results JSON's ``runs`` (``RunMetrics.to_json()``).
Metrics are shown in %, ``-`` where a run has no value; columns that no run fills
are left out, so the table stays narrow. With heads, the grasp columns come in
threes: the heads, the ``rule`` (the mask-axis grasp on the same chosen mask,
what a user gets without heads) and the ``oracle`` (the heads on the
ground-truth mask's heatmap, what segmentation costs), and the ``rule oracle``
(the rule on the ground-truth mask: heads and rule on the same masks). Without
heads the rule's columns are shown alone, where the frames have grasp labels.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

#: (key in a run, column title) of every metric, in the paper's order
METRICS: tuple[tuple[str, str], ...] = (
    ("miou", "mIoU"),
    ("fb_iou", "FB-IoU"),
    ("ap", "AP"),
    ("ap50", "AP50"),
    ("ar1", "AR1"),
    ("a_sem", "A_sem"),
    ("a_sem_gr", "A_semGR"),
    ("a_sem_rule", "A_sem rule"),
    ("a_sem_gr_rule", "A_semGR rule"),
    ("a_sem_oracle", "A_sem oracle"),
    ("a_sem_gr_oracle", "A_semGR oracle"),
    ("a_sem_rule_oracle", "A_sem rule oracle"),
    ("a_sem_gr_rule_oracle", "A_semGR rule oracle"),
    ("present_precision", "present P"),
    ("present_recall", "present R"),
)

# The paper's numbers (METHOD.md section 4), shown beside ours.
PAPER = {
    ("graspnet", "10i"): "SAM + PMF: 1-shot 58.9 / 47.3 / 47.4 / 44.2 (mean 49.6); 5-shot 65.1 / 56.5 / 55.0 / 53.0 (mean 57.4)",
    ("graspnet", "similar"): "1-shot A_sem 59.7, A_semGR 61.5; 5-shot A_sem 66.5, A_semGR 66.8",
    ("graspnet", "novel"): "1-shot A_sem 56.8, A_semGR 58.3; 5-shot A_sem 63.6, A_semGR 63.1",
    ("ocid", "object"): "1-shot AP 4.5, AP50 8.1, AR1 14.6, mIoU 33.3, A_sem 46.9, A_semGR 39.1",
}


def pct(value) -> str:
    """A fraction as a percentage with one decimal, ``-`` for none or NaN."""
    if value is None:
        return "-"
    value = float(value)
    return "-" if not math.isfinite(value) else f"{100 * value:.1f}"


@dataclass
class Table:
    """Cells as text; ``emphasis`` marks rows (means) drawn bold."""

    title: str
    columns: list[str]
    rows: list[list[str]] = field(default_factory=list)
    emphasis: set[int] = field(default_factory=set)
    left: int = 1  # the first `left` columns are labels (left-aligned)

    def add(self, cells: Sequence[str], emphasis: bool = False) -> None:
        if len(cells) != len(self.columns):
            raise ValueError(f"{len(cells)} cells for {len(self.columns)} columns")
        if emphasis:
            self.emphasis.add(len(self.rows))
        self.rows.append([str(c) for c in cells])

    def to_markdown(self) -> str:
        lines = ["| " + " | ".join(self.columns) + " |", "|" + "---|" * len(self.columns)]
        for i, row in enumerate(self.rows):
            cells = [f"**{c}**" if i in self.emphasis and c else c for c in row]
            lines.append("| " + " | ".join(cells) + " |")
        return "\n".join(lines)

    def to_html(self, links: Mapping[int, str] | None = None) -> str:
        """An HTML table; ``links`` maps a row to an anchor its first cell points to."""
        esc = html.escape
        head = "".join(
            f"<th class='l'>{esc(c)}</th>" if j < self.left else f"<th>{esc(c)}</th>"
            for j, c in enumerate(self.columns)
        )
        body = []
        for i, row in enumerate(self.rows):
            cells = []
            for j, c in enumerate(row):
                text = esc(c)
                if j == 0 and links and i in links:
                    text = f"<a href='#{esc(links[i])}'>{text}</a>"
                if i in self.emphasis:
                    text = f"<b>{text}</b>"
                cells.append(f"<td class='l'>{text}</td>" if j < self.left else f"<td>{text}</td>")
            body.append("<tr>" + "".join(cells) + "</tr>")
        return f"<table><tr>{head}</tr>" + "".join(body) + "</table>"

    def to_rich(self, width: int | None = None):
        """A ``rich.table.Table`` that fits ``width`` columns (80: a terminal's default): a column
        no row fills (``fold`` of an unfolded split) is left out, and when the table is wider
        than ``width`` a header of two words takes two lines (``A_semGR`` over ``rule``) rather
        than being cut; a cell folds only when even that is too wide."""
        from rich.table import Table as RichTable

        kept = [j for j in range(len(self.columns)) if any(row[j] for row in self.rows) or not self.rows]
        natural = sum(max([len(self.columns[j])] + [len(r[j]) for r in self.rows]) + 3 for j in kept) + 1
        two_lines = width is not None and natural > width
        table = RichTable(title=self.title)
        for j in kept:
            header = self.columns[j].replace(" ", "\n", 1) if two_lines else self.columns[j]
            table.add_column(header, justify="left" if j < self.left else "right", overflow="fold")
        for i, row in enumerate(self.rows):
            table.add_row(*(row[j] for j in kept), style="bold" if i in self.emphasis else None)
        return table


def _shown(runs: Sequence[Mapping], means: Mapping[str, Mapping] | None) -> list[tuple[str, str]]:
    filled = lambda k: any(r.get(k) is not None for r in runs) or any(  # noqa: E731
        k in m for m in (means or {}).values()
    )
    return [(k, label) for k, label in METRICS if filled(k)]


def mean_over_folds(runs: Sequence[Mapping]) -> dict[str, dict[str, float]]:
    """shots -> metric -> mean over the folds evaluated (metrics every run of that shot count has)."""
    out: dict[str, dict[str, float]] = {}
    for k in sorted({int(r["shots"]) for r in runs}):
        group = [r for r in runs if int(r["shots"]) == k]
        out[str(k)] = {
            m: float(np.mean([r[m] for r in group]))
            for m, _ in METRICS[:11]
            if all(r.get(m) is not None for r in group)
        }
    return out


def run_name(run: Mapping) -> str:
    """``10i fold 0, 1-shot``: how a run is named in the report."""
    fold = "" if run.get("fold") is None else f" fold {run['fold']}"
    return f"{run['split']}{fold}, {run['shots']}-shot"


GRASP_KEYS = frozenset(k for k, _ in METRICS if k.startswith("a_sem"))


def terminal_tables(runs: Sequence[Mapping], title: str) -> list[Table]:
    """The metrics as they fit a terminal: segmentation and grasping in two tables when there
    are grasps (each narrow enough for 80 columns: the grasp table leaves out the episode
    counts, the same as in the one above it), else one."""
    segmentation = metrics_table(runs, title, only=lambda k: k not in GRASP_KEYS)
    if not any(r.get("a_sem") is not None or r.get("a_sem_gr_rule") is not None for r in runs):
        return [segmentation]
    who = "heads, mask-axis rule, oracle" if any(r.get("a_sem") is not None for r in runs) else "mask-axis rule"
    grasping = metrics_table(runs, f"{title}: grasps ({who})", only=GRASP_KEYS.__contains__, episodes=False)
    return [segmentation, grasping]


def metrics_table(
    runs: Sequence[Mapping],
    title: str,
    with_seconds: bool = False,
    run_names: bool = False,
    only=None,
    episodes: bool = True,
) -> Table:
    """One row per run (fold, shots, episodes, metrics), then the mean over folds per shot count
    when several folds were evaluated. ``run_names``: one ``run`` column (:func:`run_name`)
    instead of fold and shots; ``only``: a test on the metric keys to show; ``episodes``: an
    episodes column."""
    folds = {r.get("fold") for r in runs}
    means = mean_over_folds(runs) if len(folds) > 1 else {}
    shown = [(k, label) for k, label in _shown(runs, means) if only is None or only(k)]
    labels = ["run"] if run_names else ["fold", "shots"]
    columns = labels + (["episodes"] if episodes else []) + [label for _, label in shown]
    table = Table(title, columns + (["seconds"] if with_seconds else []), left=1)
    for r in runs:
        if run_names:
            cells = [run_name(r)]
        else:
            cells = ["" if r.get("fold") is None else str(r["fold"]), str(r["shots"])]
        cells += ([str(r["episodes"])] if episodes else []) + [pct(r.get(k)) for k, _ in shown]
        table.add(cells + ([f"{float(r.get('seconds', 0)):.1f}"] if with_seconds else []))
    for k, m in means.items():
        count = sum(int(r["episodes"]) for r in runs if str(r["shots"]) == k)
        cells = [f"mean, {k}-shot"] if run_names else ["mean", k]
        cells += ([str(count)] if episodes else []) + [pct(m.get(key)) for key, _ in shown]
        table.add(cells + ([""] if with_seconds else []), emphasis=True)
    return table


def fold_table(runs: Sequence[Mapping]) -> Table:
    """The paper's Table I layout: mIoU per fold, one row per shot count, with the means."""
    folds = sorted({r["fold"] for r in runs}, key=lambda f: -1 if f is None else f)
    columns = ["shots"] + [f"fold {f}" for f in folds] + ["mean", "FB-IoU mean"]
    table = Table("mIoU (%), Table I layout", columns)
    for k in sorted({int(r["shots"]) for r in runs}):
        group = {r["fold"]: r for r in runs if int(r["shots"]) == k}
        cells = [f"{k}-shot"] + [pct(group[f]["miou"]) if f in group else "-" for f in folds]
        cells += [
            pct(np.mean([r["miou"] for r in group.values()])),
            pct(np.mean([r["fb_iou"] for r in group.values()])),
        ]
        table.add(cells)
    return table


def split_table(runs: Sequence[Mapping]) -> Table:
    """The paper's Table II / III layout: one row per run, every metric (the heads' baselines
    when there are heads)."""
    shown = list(METRICS[:7]) + [m for m in METRICS[7:11] if any(r.get(m[0]) is not None for r in runs)]
    columns = ["split", "shots", "episodes"] + [label for _, label in shown]
    table = Table("", columns)
    for r in runs:
        cells = [str(r["split"]) + ("" if r.get("fold") is None else f" f{r['fold']}"), str(r["shots"]), str(r["episodes"])]
        table.add(cells + [pct(r.get(k)) for k, _ in shown])
    return table


def comparison_lines(runs: Sequence[Mapping]) -> list[str]:
    """Per run with heads, the heads against the mask-axis rule on the same episodes
    (``sgcli.metrics.grasping.paired_comparison`` of their A_semGR hits)."""
    lines = []
    for r in runs:
        c = r.get("extra", {}).get("a_sem_gr_heads_vs_rule")
        if c is not None:
            lines.append(
                f"{run_name(r)}: A_semGR heads vs rule, episode by episode: {c['first_only']} only the heads "
                f"grasp, {c['second_only']} only the rule, {c['both']} both, {c['neither']} neither "
                f"(exact McNemar p = {c['p_value']:.2g})"
            )
    return lines


def markdown_report(dataset: str, split: str, runs: Sequence[Mapping], config: Mapping) -> str:
    """``results-*.md``: the table shaped like the paper's (Table I for 10i, else II / III)."""
    lines = [f"# {dataset} {split}: {config['segmentator']} + {config['embedder']}", ""]
    if split == "10i":
        table = fold_table(runs)
        lines += [table.title, "", table.to_markdown()]
    else:
        lines += [split_table(runs).to_markdown()]
    compared = comparison_lines(runs)
    if compared:
        lines += [""] + [f"- {line}" for line in compared]
    paper = PAPER.get((dataset, split))
    if paper:
        lines += ["", f"Paper (on the real dataset): {paper}."]
    lines += ["", f"Support mode: {config['support_mode']}; IoU mode: {config['iou_mode']}; seed {config['seed']}."]
    return "\n".join(lines) + "\n"
