"""OCID fidelity to the reference protocols (issue 12, items 2 and 3).

- A_semGR's IoU against the annotated quadrilateral (grasp_det_seg_cnn computes
  it with shapely against the raw polygon), not against its refit rectangle.
- Grasp-to-instance assignment: GSMR-CNN's instance boxes (``bbox``, the
  default) or the centre pixel on the mask (``mask``); the instance index is
  keyed by the choice.
"""

from __future__ import annotations

import json
import shutil

import h5py
import numpy as np
import pytest

from sgcli.datasets.index import build_index
from sgcli.datasets.ocid import DEFAULT_GRASP_ASSIGNMENT, OcidDataset
from sgcli.datasets.registry import open_dataset
from sgcli.errors import ConfigError
from sgcli.geometry.exact_iou import quads_simple, rect_iou, rect_polygon_iou
from sgcli.geometry.matching import grasp_matches
from sgcli.metrics.grasping import grasp_hits
from sgcli.stages.evaluate import _check_labels
from sgcli.store.layout import CacheLayout
from sgcli.structures.frame import Grasps
from sgcli.structures.rectangles import format_ocid_text, from_corners, to_corners

from . import ocid_fixture as fx

if not fx.real_frame_available():
    raise RuntimeError(f"real OCID frame not found in {fx.real_ocid_dir()}: the tests need ../shared")

KEY_A1 = f"{fx.SEQ_A}/{fx.NAME_A1}"
STEM_A1 = fx.NAME_A1.removesuffix(".png")

#: A hand-clicked grasp: a 40 x 20 rectangle whose corners are off by about a
#: pixel (relative to its first corner), p0-p1 the opening edge.
JITTERED_QUAD = np.array([[0.0, 0.0], [40.0, 1.0], [41.0, 21.0], [-1.0, 19.0]])
#: A 40 x 20 prediction at the quad's refit angle, 23.75 px right of its centre:
#: IoU 0.2507 with the quad (a hit for the reference), 0.2457 with the refit
#: rectangle (a miss today).
PRED_SHIFT = 23.75


def _prediction(quad: np.ndarray) -> np.ndarray:
    refit = from_corners(quad[None])[0]
    return np.array([refit[0] + PRED_SHIFT, refit[1], refit[2], 40.0, 20.0])


def _annotation(root, class_id: int):
    return root / fx.SEQ_A / "Annotations_per_class" / STEM_A1 / str(class_id) / f"{STEM_A1}.txt"


def _append(path, corners: np.ndarray) -> None:
    path.write_text(path.read_text() + format_ocid_text(corners))


# ---- item 2: the annotated quadrilateral --------------------------------------------------


def test_polygon_iou_equals_shapely_on_convex_and_concave_quads() -> None:
    shapely = pytest.importorskip("shapely.geometry")
    rng = np.random.default_rng(12)
    checked = 0
    for trial in range(400):
        pred = np.array([*rng.uniform(0, 40, 2), rng.uniform(-1.5, 1.5), *rng.uniform(5, 40, 2)])
        base = np.array([*rng.uniform(0, 40, 2), rng.uniform(-1.5, 1.5), *rng.uniform(5, 40, 2)])
        quad = to_corners(base)[0] + rng.normal(0.0, 2.0, (4, 2))
        if trial % 3 == 0:  # pull a corner towards the centre: concave quads too
            quad[1] = quad.mean(axis=0) + 0.1 * (quad[1] - quad.mean(axis=0))
        polygon = shapely.Polygon(quad)
        assert bool(quads_simple(quad[None])[0]) == polygon.is_valid
        if not polygon.is_valid:
            continue
        rect = shapely.Polygon(to_corners(pred)[0])
        expected = polygon.intersection(rect).area / polygon.union(rect).area
        assert rect_polygon_iou(pred, quad[None])[0] == pytest.approx(expected, abs=1e-9)
        checked += 1
    assert checked > 300


def test_polygon_iou_of_an_exact_rectangle_is_the_rectangle_iou() -> None:
    rects = np.array([[50.0, 40.0, 0.4, 30.0, 12.0], [55.0, 42.0, -0.2, 20.0, 15.0]])
    pred = np.array([52.0, 41.0, 0.1, 25.0, 14.0])
    np.testing.assert_allclose(rect_polygon_iou(pred, to_corners(rects)), rect_iou(pred, rects), atol=1e-12)


def test_bow_tie_quad_falls_back_to_its_refit_rectangle() -> None:
    bow = np.array([[[0.0, 0.0], [20.0, 10.0], [20.0, 0.0], [0.0, 10.0]]])
    assert not quads_simple(bow)[0]
    gt = from_corners(bow)
    pred = gt[0].copy()
    assert grasp_matches(pred, gt, polygons=bow)[0] == grasp_matches(pred, gt)[0]


def test_jittered_quad_refit_and_raw_give_different_decisions() -> None:
    """The refit rectangle says miss, the annotated quad (and shapely, the reference) hit."""
    gt = from_corners(JITTERED_QUAD[None])
    pred = _prediction(JITTERED_QUAD)
    assert rect_iou(pred, gt)[0] < 0.25 < rect_polygon_iou(pred, JITTERED_QUAD[None])[0]
    shapely = pytest.importorskip("shapely.geometry")
    a, b = shapely.Polygon(JITTERED_QUAD), shapely.Polygon(to_corners(pred)[0])
    assert a.intersection(b).area / a.union(b).area > 0.25
    assert grasp_hits(pred, gt) == (False, False)  # A_sem: the centre is outside the quad
    assert grasp_hits(pred, gt, polygons=JITTERED_QUAD[None]) == (False, True)
    assert grasp_hits(pred, gt, mode="raster", polygons=JITTERED_QUAD[None]) == grasp_hits(pred, gt, mode="raster")


def test_reader_keeps_the_annotated_quads_and_evaluates_against_them(tmp_path) -> None:
    built = fx.build_ocid_fixture(tmp_path / "ocid")
    info = built["frames"][KEY_A1]
    instance = 4  # class 18, the only instance of its class
    class_id = info["classes"][instance]
    cx, cy = info["centres"][instance]
    quad = JITTERED_QUAD - JITTERED_QUAD.mean(axis=0) + (cx, cy)
    _append(_annotation(built["root"], class_id), quad[None])

    grasps = OcidDataset(built["root"]).load(KEY_A1).grasps
    assert grasps.polygons is not None and grasps.polygons.shape == (len(grasps), 4, 2)
    mine = grasps.of_instance(instance)
    np.testing.assert_allclose(mine.polygons[-1], quad, atol=1e-4)
    np.testing.assert_allclose(mine.rects[:, :2], mine.polygons.mean(axis=1), atol=1e-3)

    pred = _prediction(quad)
    # what evaluate does, on the jittered grasp alone (the fixture's others lie nearby)
    assert grasp_hits(pred, mine.rects[-1:], polygons=mine.polygons[-1:])[1] is True
    assert grasp_hits(pred, mine.rects[-1:])[1] is False


def test_grasps_polygons_follow_selection_and_concatenation() -> None:
    rects = np.array([[10, 10, 0, 4, 2], [20, 20, 0, 4, 2]], np.float32)
    polys = to_corners(rects)
    g = Grasps(rects, [1, 2], [1, 1], polys)
    assert g.of_instance(2).polygons.shape == (1, 4, 2)
    assert Grasps.concatenate([g, g]).polygons.shape == (4, 4, 2)
    assert Grasps.concatenate([g, Grasps(rects, [1, 2], [1, 1])]).polygons is None
    with pytest.raises(ValueError, match="polygons"):
        Grasps(rects, [1, 2], [1, 1], polys[:1])


# ---- item 3: grasp-to-instance assignment -------------------------------------------------


def _off_mask_in_box(instances: np.ndarray, instance_id: int, avoid: np.ndarray) -> tuple[int, int]:
    """A pixel inside the instance's box but on no pixel of ``avoid`` (bool mask)."""
    mask = instances == instance_id
    rows, cols = np.nonzero(mask)
    box = np.zeros_like(mask)
    box[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1] = True
    ys, xs = np.nonzero(box & ~avoid)
    # the candidate nearest the box centre: well inside the box
    k = np.argmin((ys - (rows.min() + rows.max()) / 2) ** 2 + (xs - (cols.min() + cols.max()) / 2) ** 2)
    return int(xs[k]), int(ys[k])


@pytest.fixture
def off_mask(tmp_path) -> dict:
    """The fixture tree plus one class-8 grasp centred in instance 1's box, off every class-8 mask."""
    built = fx.build_ocid_fixture(tmp_path / "ocid")
    frame = OcidDataset(built["root"], grasp_assignment="mask").load(KEY_A1)
    class_mask = frame.class_mask(fx.NAN_CLASS)  # class 8: instances 1 and 11
    x, y = _off_mask_in_box(frame.instances, 1, class_mask)
    rect = np.array([[x, y, 0.3, 22.0, 10.0]])
    _append(_annotation(built["root"], fx.NAN_CLASS), to_corners(rect))
    return {**built, "extra": rect[0], "frame_mask": frame}


def test_default_assignment_is_gsmr_bbox() -> None:
    assert DEFAULT_GRASP_ASSIGNMENT == "bbox"


def test_unknown_assignment_refused(tmp_path) -> None:
    built = fx.build_ocid_fixture(tmp_path / "ocid")
    with pytest.raises(ConfigError, match="bbox or mask"):
        OcidDataset(built["root"], grasp_assignment="centre")
    reader = open_dataset("ocid", built["root"], camera="kinect", grasp_assignment="mask")
    assert reader.grasp_assignment == "mask"


def test_box_and_mask_assignment_differ(off_mask) -> None:
    root, extra = off_mask["root"], off_mask["extra"]
    by_box = OcidDataset(root).load(KEY_A1).grasps
    by_mask = OcidDataset(root, grasp_assignment="mask").load(KEY_A1).grasps
    base = off_mask["frames"][KEY_A1]["n_grasps"]
    # mask: the off-mask grasp is dropped, the counts are the fixture's
    assert len(by_mask.of_instance(1)) == base[1]
    # bbox: instance 1 gets it as well
    assert len(by_box.of_instance(1)) == base[1] + 1
    np.testing.assert_allclose(by_box.of_instance(1).rects[-1], extra, atol=1e-4)
    # read_instances agrees with load, per rule
    for reader, grasps in ((OcidDataset(root), by_box), (OcidDataset(root, grasp_assignment="mask"), by_mask)):
        for item in reader.read_instances(KEY_A1).instances:
            assert item.n_grasps == len(grasps.of_instance(item.instance_id))


def test_assignment_changes_an_episode_decision(off_mask) -> None:
    """A prediction on the extra grasp hits A_semGR under bbox and misses under mask."""
    root, pred = off_mask["root"], off_mask["extra"].astype(np.float64)
    decisions = {}
    for rule in ("bbox", "mask"):
        frame = OcidDataset(root, grasp_assignment=rule).load(KEY_A1)
        ids = [i for i, c in frame.instance_classes.items() if c == fx.NAN_CLASS]
        target = frame.grasps.select(np.isin(frame.grasps.instance_ids, ids))
        decisions[rule] = grasp_hits(pred, target.rects, polygons=target.polygons)
    assert decisions == {"bbox": (True, True), "mask": (False, False)}


def test_bbox_boundary_is_gsmr_inclusive_box(tmp_path) -> None:
    """x1 <= cx <= x2 with x2 = last column + 1 (pycocotools' toBbox as GSMR-CNN reads it)."""
    built = fx.build_ocid_fixture(tmp_path / "ocid")
    frame = OcidDataset(built["root"]).load(KEY_A1)
    instance = 4
    cols = np.flatnonzero((frame.instances == instance).any(axis=0))
    rows = np.flatnonzero((frame.instances == instance).any(axis=1))
    cy = float(np.median(rows))
    rects = np.array([
        [cols[-1] + 1.0, cy, 0.0, 10.0, 6.0],  # on the box's right edge: in
        [cols[-1] + 1.01, cy, 0.0, 10.0, 6.0],  # just outside: out
        [cols[0] - 0.01, cy, 0.0, 10.0, 6.0],  # just left of the first column: out
    ])  # fmt: skip
    _append(_annotation(built["root"], frame.instance_classes[instance]), to_corners(rects))
    grasps = OcidDataset(built["root"]).load(KEY_A1).grasps.of_instance(instance)
    assert len(grasps) == built["frames"][KEY_A1]["n_grasps"][instance] + 1
    np.testing.assert_allclose(grasps.rects[-1, 0], cols[-1] + 1.0, atol=1e-4)


def test_index_is_keyed_by_the_assignment(off_mask, tmp_path) -> None:
    root, cache = off_mask["root"], tmp_path / "cache"
    by_box, by_mask = OcidDataset(root), OcidDataset(root, grasp_assignment="mask")
    refs = [r for r in by_box.frame_refs() if r.key == KEY_A1]

    def n_grasps(index) -> int:
        return int(index.n_grasps[(index.instance_id == 1)][0])

    base = off_mask["frames"][KEY_A1]["n_grasps"][1]
    assert n_grasps(build_index(by_mask, refs, cache)) == base
    assert n_grasps(build_index(by_box, refs, cache)) == base + 1  # not the cached mask counts
    assert n_grasps(build_index(by_mask, refs, cache)) == base
    box_path, mask_path = CacheLayout.of(cache, by_box).index(), CacheLayout.of(cache, by_mask).index()
    assert box_path.name == "ocid.h5" and mask_path.name == "ocid+grasps_mask.h5"
    with h5py.File(mask_path, "r") as f:
        assert json.loads(f.attrs["labels"]) == {"grasp_assignment": "mask"}

    # an index from before the option (mask counts, no labels attr) at the default's name: rebuilt
    shutil.copy(mask_path, box_path)
    with h5py.File(box_path, "a") as f:
        del f.attrs["labels"]
    assert n_grasps(build_index(by_box, refs, cache)) == base + 1


def test_evaluate_refuses_episodes_of_another_assignment(off_mask) -> None:
    root = off_mask["root"]
    by_box, by_mask = OcidDataset(root), OcidDataset(root, grasp_assignment="mask")
    stored = {"labels": json.dumps(by_mask.labels_config())}
    _check_labels(by_mask, stored, root)
    with pytest.raises(ConfigError, match="grasp_assignment=mask.*grasp_assignment=bbox"):
        _check_labels(by_box, stored, root)
    # episodes from before the option: the mask rule
    _check_labels(by_mask, {}, root)
    with pytest.raises(ConfigError, match="re-run score"):
        _check_labels(by_box, {}, root)
