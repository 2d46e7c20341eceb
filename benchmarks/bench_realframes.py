"""The weight-free default (classic + handcrafted) on the real frames of ``../shared/realdata``.

Figures on the labelled RGB-D frames (issue 25; the measures in
``tests/realdata/labelled.py``: GraspNet-1Billion's scene in the reader's
layout, the M2T2 lab frames, every labelled frame the folder holds), per
frame and in total: proposal recall at IoU 0.5 / 0.75, candidates kept, the
right object chosen with a support from another frame, grasp success against
the real rect labels (A_semGR's rule, exact IoU) over every labelled object
and over the right choices, the "no grasp fits" refusals split into right (no
labelled grasp narrower than the stroke) and wrong, seconds per stage; and
the grasp rules alone on the ground-truth masks (first grasp right, wrong
refusals), ``search`` beside ``axis``.

Figures on the two unlabelled-depth frames (issue 13; the measures are defined in ``tests/realdata/frames.py``):

- OCID frame (colour only): instances recalled by a kept candidate at IoU >= 0.5
  and >= 0.75; selection hits (chosen candidate IoU >= 0.5) for one-shot
  supports made from each instance's crop under each transform, with the
  paper's cosine ranking and with hubness reduction (``centre``, ``csls``);
  the same with the ground-truth masks as the candidates (the embedder alone).
- Kinect frame (RGB-D): objects covered by a kept candidate; per object the
  best box IoU of a candidate holding its projected pose centre alone; the right
  object chosen for a box support, the box taken as the mask (before issue 13)
  and GrabCut in the box (``support add --box`` without SAM since then).
- Seconds per frame of ``classic`` (median of ``--repeats``, wall and process
  CPU, OpenCV on one thread), and their ratio to the same run's time for a
  reference 1280x720 ``cv2.bilateralFilter`` pass (so that runs on other
  machines compare).

The frame measures import ``tests/realdata/frames.py`` by path, and ``sgcli``
from ``sys.path``: ``PYTHONPATH=/path/to/other/checkout python
benchmarks/bench_realframes.py`` measures another version of the code with the
same yardstick (a measure the other version lacks is printed as n/a).

Usage::

    python benchmarks/bench_realframes.py [--repeats 3] [--shared ../shared] [--pictures DIR --tag after]

``--pictures DIR`` also writes four episode figures (``sgcli.report.drawing.episode_figure``,
what ``sgcli show`` draws; ``show`` itself reads episodes of a dataset, which these
two lone frames are not): ``classic-kinect-TAG.jpg`` (the cup's box support, every
kept candidate outlined, the chosen one filled), ``classic-kinect-plug-TAG.jpg`` and
``classic-kinect-glue-TAG.jpg`` (the same for the flat plug and the glue bottle, at 0.6
of the size) and
``classic-ocid-TAG.jpg`` (the pink box under the darker support, the ground truth dashed).
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

REPO = Path(__file__).resolve().parents[1]


def load_frames_module(name: str = "frames"):
    spec = importlib.util.spec_from_file_location(f"real{name}", REPO / "tests" / "realdata" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[f"real{name}"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def labelled_report(realdata: Path) -> None:
    """The labelled RGB-D frames (module docstring)."""
    from sgcli.pipeline import Pipeline

    L = load_frames_module("labelled")
    frames = L.labelled_frames(realdata)
    print(f"Labelled RGB-D frames: {len(frames)} ({', '.join(f.key for f in frames)})")
    for rule in ("search", "axis"):
        try:
            rows = L.first_grasps_on_truth(frames, Pipeline(grasp_rule=rule))
        except TypeError:  # a version without grasp rules
            continue
        hits, refused = sum(bool(r[2]) for r in rows), sum(r[2] is None for r in rows)
        wrong = sum(r[3] for r in rows)
        print(f"  ground-truth masks, rule {rule:<6}: first grasp right {hits}/{len(rows)}, refused {refused} (wrongly {wrong})")
    results = L.run_frames(frames, Pipeline())
    header = f"  {'frame':<42} {'obj':>3} {'cand':>4} {'R@.5':>4} {'R@.75':>5} {'right':>5} {'grasp':>7} {'on right':>8} {'refused ok/wrong':>16} {'propose s':>9} {'per obj s':>9}"
    print(header)
    total = []
    for fr in results:
        total += fr.objects
        print("  " + _row(fr.key, fr.objects, fr.candidates, fr.propose_seconds))
    print("  " + _row("total", total, sum(fr.candidates for fr in results), sum(fr.propose_seconds for fr in results)))


def _row(name: str, objects, candidates: int, propose_seconds: float) -> str:
    labelled = [o for o in objects if o.labelled]
    on_right = [o for o in labelled if o.right]
    refused_ok = sum(o.refused and not o.narrowest_label_m <= 0.08 for o in labelled)
    refused_wrong = sum(o.refused and o.narrowest_label_m <= 0.08 for o in labelled)
    grasp = f"{sum(bool(o.grasp_hit) for o in labelled)}/{len(labelled)}" if labelled else "-"
    right_grasp = f"{sum(bool(o.grasp_hit) for o in on_right)}/{len(on_right)}" if labelled else "-"
    per = statistics.mean(o.seconds for o in objects) if objects else float("nan")
    return (
        f"{name:<42} {len(objects):>3} {candidates:>4} {sum(o.best_iou >= 0.5 for o in objects):>4} "
        f"{sum(o.best_iou >= 0.75 for o in objects):>5} {sum(o.right for o in objects):>5} {grasp:>7} "
        f"{right_grasp:>8} {f'{refused_ok}/{refused_wrong}':>16} {propose_seconds:>9.1f} {per:>9.2f}"
    )


def timed(fn, repeats: int) -> tuple[float, float, object]:
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        t_wall, t_cpu = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t_wall)
        cpu.append(time.process_time() - t_cpu)
    return statistics.median(wall), statistics.median(cpu), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--shared", type=Path, default=REPO.parent / "shared")
    parser.add_argument("--pictures", type=Path, default=None)
    parser.add_argument("--tag", default="after")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    from sgcli.fewshot.handcrafted import HandcraftedEmbedder
    from sgcli.segment.classic import ClassicSegmentator

    F = load_frames_module()
    realdata = args.shared / "realdata"
    if importlib.util.find_spec("sgcli.grasp.search") is not None:  # a version with the labelled yardstick
        labelled_report(realdata)
    seg, emb = ClassicSegmentator(), HandcraftedEmbedder()
    try:
        from sgcli.fewshot.ranking import HUBNESS
    except ImportError:  # a version without the hubness option
        HUBNESS = ("none",)

    reference = np.random.default_rng(0).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    ref_wall, ref_cpu, _ = timed(lambda: cv2.bilateralFilter(reference, 9, 50, 5), args.repeats)

    ocid = F.ocid_frame(realdata)
    o_wall, o_cpu, proposals = timed(lambda: seg.propose(ocid), args.repeats)
    masks = ocid_masks = F.kept_masks(proposals, ocid)
    ious = F.ocid_best_ious(ocid, masks)
    n = len(ious)
    print(f"OCID frame 640x480: {len(proposals)} proposals, {len(masks)} kept")
    print(f"  recall IoU>=0.5 {(ious >= 0.5).sum()}/{n}, IoU>=0.75 {(ious >= 0.75).sum()}/{n}")
    print(f"  best IoU per instance {np.round(ious, 2).tolist()}")
    names = list(F.TRANSFORMS)
    print("  selection hits / " + str(n) + ": " + "  ".join(f"{t:>13}" for t in names))
    for hub in HUBNESS:
        options = {} if hub == "none" else {"hubness": hub}
        hits = [int(F.ocid_selection(ocid, masks, emb, t, **options).sum()) for t in names]
        print(f"    hubness {hub:<7}" + "  ".join(f"{h:>13}" for h in hits))
    truth = np.stack([ocid.instances == i for i in range(1, n + 1)])
    oracle = [int(F.ocid_selection(ocid, truth, emb, t).sum()) for t in names]
    print("    ground-truth masks as candidates: " + " ".join(map(str, oracle)))

    kinect = F.kinect_frame(realdata)
    k_wall, k_cpu, proposals = timed(lambda: seg.propose(kinect.frame), args.repeats)
    masks = F.kept_masks(proposals, kinect.frame)
    covered = F.kinect_cover_matrix(kinect, masks).any(axis=0)
    print(f"Kinect frame 1280x720: {len(proposals)} proposals, {len(masks)} kept")
    print(f"  covered {covered.sum()}/9: " + ", ".join(
        f"{name} {'yes' if c else 'NO'}" for name, c in zip(F.KINECT_NAMES, covered)))
    print(f"  best box IoU {np.round(F.kinect_best_box_ious(kinect, masks), 2).tolist()}")
    box_masks = {"box as mask": F.rectangle_mask}
    try:
        import sgcli.support as support

        if hasattr(support, "grabcut_box_mask"):
            box_masks["GrabCut"] = F.grabcut_mask
    except ImportError:
        pass
    for label, fn in box_masks.items():
        for hub in HUBNESS:
            options = {} if hub == "none" else {"hubness": hub}
            right = F.kinect_selection(kinect, masks, emb, fn, **options)
            print(f"  right object, {label:<11} hubness {hub:<7}: {right.sum()}/9 {right.astype(int).tolist()}")

    if args.pictures is not None:
        draw_pictures(F, args.pictures, args.tag, ocid, ocid_masks, kinect, masks, emb, box_masks)
    print(
        f"classic seconds per frame (median of {args.repeats}; wall / CPU): "
        f"Kinect 1280x720 {k_wall:.2f} / {k_cpu:.2f}, OCID 640x480 {o_wall:.2f} / {o_cpu:.2f}; "
        f"reference bilateral pass {ref_wall * 1e3:.0f} ms: Kinect frame = {k_cpu / ref_cpu:.0f}x, "
        f"OCID frame = {o_cpu / ref_cpu:.0f}x the reference (CPU)"
    )


def draw_pictures(F, folder: Path, tag: str, ocid, ocid_masks, kinect, kinect_masks, emb, box_masks) -> None:
    """Two episode figures of the real frames (see the module docstring)."""

    def write(path: Path, figure: np.ndarray, scale: float = 1.0) -> None:  # JPEG: a fifth of the PNG's size
        if scale != 1.0:
            figure = cv2.resize(figure, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(path), np.ascontiguousarray(figure[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 85])
    from sgcli.fewshot.ranking import prototype, rank
    from sgcli.report.drawing import episode_figure
    from sgcli.structures.proposals import soft_heatmap

    def heat(masks, chosen):
        return soft_heatmap(masks[chosen]) if chosen >= 0 else None

    folder.mkdir(parents=True, exist_ok=True)
    label, box_mask = list(box_masks.items())[-1]
    rgb = kinect.frame.rgb
    feats = F.embed_masks(emb, rgb, kinect_masks)
    cover = F.kinect_cover_matrix(kinect, kinect_masks)
    # the cup (issue 13's interior fill); the plug and the glue (the flat-object and depth-edge rules)
    for name, suffix in (("cup", ""), ("plug", "-plug"), ("glue", "-glue")):
        j = F.KINECT_NAMES.index(name)
        support = box_mask(rgb, tuple(kinect.boxes[j]))
        chosen = rank(feats, prototype(F.embed_masks(emb, rgb, support[None]))).chosen
        right = bool(cover[chosen, j]) if chosen >= 0 else False
        found = "on a kept candidate" if cover[:, j].any() else "on no kept candidate"
        figure = episode_figure(
            rgb, list(kinect_masks), chosen, heat(kinect_masks, chosen), [(rgb, support)],
            title=f"classic + handcrafted ({tag}): Kinect frame, target the {name}",
            lines=[f"{len(kinect_masks)} kept candidates; the {name} {found}; support: its box, {label}; "
                   f"chosen #{chosen}: {'the ' + name if right else 'not the ' + name}"],
        )
        write(folder / f"classic-kinect{suffix}-{tag}.jpg", figure, 1.0 if name == "cup" else 0.6)
    instance = 12  # the pink box
    crop_rgb, crop_mask = F.TRANSFORMS["darker"](*F.instance_crop(ocid, instance))
    feats = F.embed_masks(emb, ocid.rgb, ocid_masks)
    chosen = rank(feats, prototype(F.embed_masks(emb, crop_rgb, crop_mask[None]))).chosen
    truth = ocid.instances == instance
    iou = (ocid_masks[chosen] & truth).sum() / (ocid_masks[chosen] | truth).sum() if chosen >= 0 else 0.0
    figure = episode_figure(
        ocid.rgb, list(ocid_masks), chosen, heat(ocid_masks, chosen), [(crop_rgb, crop_mask)],
        gt_mask=truth,
        title=f"classic + handcrafted ({tag}): OCID frame, target the pink box",
        lines=[f"{len(ocid_masks)} kept candidates; support: its crop, darker (x0.55); "
               f"chosen #{chosen}, IoU {iou:.2f} with the target (dashed)"],
    )
    write(folder / f"classic-ocid-{tag}.jpg", figure)


if __name__ == "__main__":
    main()
