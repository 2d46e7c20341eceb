"""The weight-free default (classic + handcrafted) on the real frames of ../shared/realdata (issue 13).

The frames, their ground truth and the measures are in ``tests/realdata/frames.py``;
``benchmarks/bench_realframes.py`` prints every figure. The floors sit between
the figures of the code before issue 13 (measured with this yardstick: OCID
recall 7/13 at IoU 0.5, selection 6, 5, 5, 6, 6, 6 hits of 13 over the
transforms; Kinect 7/9 objects covered, the cup only its rim; 3/9 right with
the box taken as the support mask) and the figures after it (11/13; 8 hits under
every transform; 8/9; 6/9 with GrabCut box masks; 9/9 and 7/9 with the flat-object
rules: GrabCut in a small object's region, the filter's flat-object floor; 8/9 with
no union across a depth edge; OCID 9/13 at IoU 0.75 and 53 hits with the unions of
two faces of a box), so that a regression fails them.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from sgcli.fewshot.handcrafted import HandcraftedEmbedder
from sgcli.fewshot.ranking import rank
from sgcli.segment.classic import ClassicSegmentator
from tests.realdata import frames as F


@pytest.fixture(scope="module")
def ocid(realdata):
    frame = F.ocid_frame(realdata)
    return frame, F.kept_masks(ClassicSegmentator().propose(frame), frame)


@pytest.fixture(scope="module")
def kinect(realdata):
    kinect = F.kinect_frame(realdata)
    return kinect, F.kept_masks(ClassicSegmentator().propose(kinect.frame), kinect.frame)


@pytest.fixture(scope="module")
def embedder():
    return HandcraftedEmbedder()


def test_ocid_recall(ocid):
    frame, masks = ocid
    ious = F.ocid_best_ious(frame, masks)
    print(f"\nOCID recall: {(ious >= 0.5).sum()}/13 at 0.5, {(ious >= 0.75).sum()}/13 at 0.75")
    assert (ious >= 0.5).sum() >= 10  # before issue 13: 7
    assert (ious >= 0.75).sum() >= 9  # before: 6; 7 before the unions of faces (4 and 12, two boxes)


def test_ocid_selection_under_support_transforms(ocid, embedder):
    frame, masks = ocid
    hits = {t: int(F.ocid_selection(frame, masks, embedder, t).sum()) for t in F.TRANSFORMS}
    print(f"\nOCID selection hits /13: {hits}")
    assert min(hits.values()) >= 8  # before: 5 (darker, white balance); 7 before the unions of faces
    assert sum(hits.values()) >= 52  # before: 34 of 78; 48 before the unions of faces


def test_ocid_selection_with_true_masks(ocid, embedder):
    """The embedder alone: with the ground-truth masks as the candidates every transform finds all 13."""
    frame, _ = ocid
    truth = np.stack([frame.instances == i for i in range(1, 14)])
    for t in F.TRANSFORMS:
        assert F.ocid_selection(frame, truth, embedder, t).sum() >= 12, t


def test_kinect_objects_covered(kinect):
    k, masks = kinect
    covered = F.kinect_cover_matrix(k, masks).any(axis=0)
    print(f"\nKinect covered: {dict(zip(F.KINECT_NAMES, covered.tolist()))}")
    assert covered.sum() >= 9  # before: 7; 8 before the flat-object rules
    assert covered[F.KINECT_NAMES.index("cup")]  # before: only its rim, its centre on no candidate
    assert covered[F.KINECT_NAMES.index("plug")]  # before: 2,104 px beside its centre, under 0.3 %


def test_kinect_plug_is_kept_by_the_flat_object_rule(realdata):
    """The plug's candidate is under the paper's 0.3 % area: the paper's filter alone drops it."""
    from sgcli.segment.candidate_filter import filter_candidates

    k = F.kinect_frame(realdata)
    proposals = ClassicSegmentator().propose(k.frame)
    paper = filter_candidates(proposals).keep
    masks = np.stack([m for m in F.kept_masks(proposals, k.frame)])
    plug = F.KINECT_NAMES.index("plug")
    covering = np.flatnonzero(F.kinect_cover_matrix(k, masks)[:, plug])
    assert len(covering) >= 1
    assert all(masks[i].sum() < 0.003 * k.frame.height * k.frame.width for i in covering)
    assert not F.kinect_cover_matrix(k, F.rle_utils.decode([proposals.rles[i] for i in paper]))[:, plug].any()


def test_kinect_right_object_with_box_supports(kinect, embedder):
    from sgcli.support import grabcut_box_mask

    k, masks = kinect
    right = F.kinect_selection(k, masks, embedder, grabcut_box_mask)
    print(f"\nKinect right object with GrabCut box supports: {right.sum()}/9 {right.astype(int)}")
    assert right.sum() >= 8  # before (the box as the mask): 3; 6 before the flat-object rules, 7 before
    # the depth-edge rule (the cup + glue region before its split won the glue)
    assert right[F.KINECT_NAMES.index("glue")] and right[F.KINECT_NAMES.index("plug")]


def test_grabcut_box_masks_are_the_objects(kinect):
    """Each box's GrabCut mask holds the object's centre, is tighter than the box and repeats."""
    from sgcli.support import grabcut_box_mask

    k, _ = kinect
    rgb = k.frame.rgb
    for j, box in enumerate(k.boxes):
        mask = grabcut_box_mask(rgb, tuple(box))
        rect = F.rectangle_mask(rgb, tuple(box))
        x, y = k.centres[j]
        assert mask[y, x], F.KINECT_NAMES[j]
        assert not (mask & ~rect).any()
        assert mask.sum() < 0.95 * rect.sum(), F.KINECT_NAMES[j]
        if j == 0:
            np.testing.assert_array_equal(mask, grabcut_box_mask(rgb, tuple(box)))


def test_support_add_box_records_grabcut(realdata, tmp_path):
    from sgcli.support import add_support, load_supports

    k = F.kinect_frame(realdata)
    box = tuple(float(v) for v in k.boxes[F.KINECT_NAMES.index("cup")])
    folder = add_support(tmp_path, "cup", realdata / "graspnet-kinect" / "color.png", box=box)
    index = json.loads((folder / "support.json").read_text())
    assert index["pictures"][0]["source"].startswith("GrabCut in box")
    mask = load_supports("cup", tmp_path)[0].mask
    assert 0.3 * box[2] * box[3] < mask.sum() < 0.95 * box[2] * box[3]


def test_hubness_centring_discounts_an_average_candidate():
    """Features that share a common part (histograms do): the candidate that is little more than that
    common part beats the target's own candidate on the plain cosine for a support seen under other
    conditions; centring on the query's candidates (and CSLS) gives the target back. "none" is the cosine."""
    rng = np.random.default_rng(0)
    basis = np.linalg.qr(rng.normal(size=(16, 8)))[0].T  # orthonormal: common part, 6 objects, a nuisance
    common, objects, nuisance = basis[0], basis[1:7], basis[7]
    candidates = np.vstack([common + 0.5 * objects, common + 0.05 * objects.sum(axis=0)])
    candidates /= np.linalg.norm(candidates, axis=1, keepdims=True)
    proto = common + 0.2 * objects[0] + 0.3 * nuisance  # the target under another light
    proto /= np.linalg.norm(proto)
    hub = len(candidates) - 1
    assert rank(candidates, proto).chosen == hub
    sims = candidates @ proto
    np.testing.assert_allclose(rank(candidates, proto, hubness="none").top_similarity, np.sort(sims)[::-1][:5], rtol=1e-6)
    assert rank(candidates, proto, hubness="centre").chosen == 0
    assert rank(candidates, proto, hubness="csls").chosen == 0


def test_hubness_is_validated():
    from sgcli.errors import ConfigError

    with pytest.raises(ConfigError, match="hubness"):
        rank(np.eye(3), np.ones(3) / np.sqrt(3), hubness="mean")
