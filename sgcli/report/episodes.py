"""One episode, loaded and diagnosed: what ``sgcli show`` and the report's pictures draw.

- :func:`episode_details` gathers what one episode needs from the cached
  stages (the query frame, its candidates, the chosen candidate's heatmap, the
  supports, the target's ground truth) and the grasp: from the heads when a
  checkpoint is given, else from the per-episode row ``sgcli evaluate`` wrote.
- :meth:`EpisodeDetails.diagnosis` says which stage failed; :func:`render_episode`
  draws it (``sgcli.report.drawing.episode_figure``).

Episodes are given as rows shaped like the per-episode JSONL of ``evaluate``
(``query``, ``class_id``, ``supports`` as ``"frame#instance"``,
``chosen_row``, ``similarity``, optionally ``mask_iou``, ``grasp``,
``a_sem``, ``a_sem_gr``) or as ``(EpisodeResults, index)``; :func:`episode_row`
turns the latter into the former.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from sgcli.datasets.base import IMAGE_FILES, Dataset
from sgcli.errors import ConfigError, DataError, SgcliError
from sgcli.grasp.predict import GraspPredictor
from sgcli.metrics.segmentation import mask_iou
from sgcli.report.drawing import episode_figure
from sgcli.store.atomic import atomic_write_bytes
from sgcli.store.candidates import CandidateStore, open_candidates
from sgcli.store.layout import RunLayout
from sgcli.structures import rle as rle_utils
from sgcli.structures.episodes import EpisodeResults
from sgcli.structures.frame import Frame
from sgcli.structures.supports import SupportRef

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
    params = [cv2.IMWRITE_PNG_COMPRESSION, 9] if path.suffix.lower() == ".png" else [cv2.IMWRITE_JPEG_QUALITY, 92]
    ok, encoded = cv2.imencode(path.suffix.lower(), cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR), params)
    if not ok:
        raise SgcliError(f"{path}: OpenCV cannot encode the image; pick a .png --out")
    # written by Python, not by libpng: a full disk is one line that says so, no partial picture
    atomic_write_bytes(path, encoded.tobytes(), "--out")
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
        "supports": [str(s) for s in episode.supports],
        "chosen_row": row,
        "similarity": None if row < 0 else float(results.similarity[i]),
        "top": top,
    }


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
    gt_scores: np.ndarray | None = None  # (N,) of gt_grasps: the picture draws the best few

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
            "legend: outlines = candidates, white on black = chosen, dashed yellow = ground-truth mask, "
            "green = predicted grasp (thick jaw plates), yellow = the best ground-truth grasps"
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
        """The picture (``sgcli.report.drawing.episode_figure``): the chosen, the top-5 and the best candidate labelled."""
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
            gt_scores=self.gt_scores,
        )


def episode_details(
    dataset: Dataset,
    paths: RunLayout,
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
        candidates: an open candidates file (default: open ``paths.candidates`` for this call, refusing
            a query frame whose files changed since `propose`, ``sgcli.store.sources``).
        iou_mode: A_semGR's rectangle IoU, ``exact`` or ``raster`` (as ``evaluate --iou-mode``).
    """
    from sgcli.metrics.grasping import grasp_hits

    if isinstance(row, tuple):
        row = episode_row(*row)
    row = dict(row)
    if candidates is None:
        with open_candidates(paths.candidates, dataset.sources(IMAGE_FILES), [row["query"]]) as store:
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
    on_target = np.isin(frame.grasps.instance_ids, instance_ids)
    gt_grasps = frame.grasps.rects[on_target].astype(np.float64)
    supports, support_keys = [], []
    for text in row.get("supports", []):
        ref = SupportRef.parse(text)
        support = dataset.load(ref.key)
        supports.append((support.rgb, support.instance_mask(ref.instance_id)))
        support_keys.append(str(ref))
    ious = np.array([mask_iou(m, gt_mask) for m in masks])
    if row.get("mask_iou") is None:
        row["mask_iou"] = (
            float(ious[chosen]) if chosen >= 0 else mask_iou(np.zeros_like(gt_mask), gt_mask)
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
        gt_scores=frame.grasps.scores[on_target].astype(np.float64),
    )


def render_episode(
    dataset: Dataset,
    paths: RunLayout,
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
