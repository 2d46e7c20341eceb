"""Objects with parts and grasp labels by analysis in the synthetic generator (issue 26, 1-2).

Also that neither changes a default dataset by one byte.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from sgcli.datasets.synth import (
    FAMILY_SETS,
    FRANKA,
    NOVEL_FAMILIES,
    TRAIN_FAMILIES,
    Shape,
    SynthConfig,
    analyse,
    generate_synthetic,
)
from sgcli.datasets.synth.analytic import (
    HeightMap,
    agreement,
    neighbour_collision,
    scene_height_map,
)
from sgcli.datasets.synth.objects import Placed
from sgcli.datasets.synth.shapes import PART_FAMILIES, random_shape
from sgcli.errors import ConfigError
from sgcli.structures import rectangles

#: sha256 of every file of ``generate_synthetic(root, SynthConfig(scenes=2, frames=1,
#: width=96, height=72, seed=3))``, recorded from the generator before ``families`` and
#: ``grasp_labels`` existed (this venv's numpy and OpenCV): a default dataset must not change.
DEFAULT_SHA256 = {
    "SYNTH.json": "e54a2a11f2f752322df83ed64c19ccf105434a5c820d3f99b3afed2e7fb5482d",
    "scenes/scene_0000/kinect/cam0_wrt_table.npy": "ac268427e043d055d68729d46413fd0b8f9e8b25059d96444d7edd70344e369f",
    "scenes/scene_0000/kinect/camK.npy": "8d2bc149bb565a0513c117471484bb0e469e02475896b49383bacb38758d0e09",
    "scenes/scene_0000/kinect/camera_poses.npy": "78188c30eaa834fc5413fd19c613b84b77aed121c1af4dd8a0c2b7943cef9d62",
    "scenes/scene_0000/kinect/depth/0000.png": "8b98c60fba5178112c36dd8906c40ba25566f0a6feb09fc02bb5bd3a78f0e159",
    "scenes/scene_0000/kinect/label/0000.png": "01e58645a95caecf6d90b3c5e6162641ca536663205aa8cb60ddc486713a3795",
    "scenes/scene_0000/kinect/meta/0000.mat": "f31a3d5e9f8ccb18967bc0c133ada7e17e02dc609cf2e28fd60b0e5e005c068c",
    "scenes/scene_0000/kinect/rect/0000.npy": "91a51b537f3000984050dba96b219eef5c1695598499a138806678566f39a051",
    "scenes/scene_0000/kinect/rgb/0000.png": "1383a6eb3ec4b0bbc2ca1a4abba873d7a77c227e2dfb327d90c4194c0e3321ba",
    "scenes/scene_0000/object_id_list.txt": "e169bdf59fac30d230f7d21be511d04dc8cc61e5edb1d8255758bc220ba3d4c7",
    "scenes/scene_0001/kinect/cam0_wrt_table.npy": "46e3468f92aaf644b90b8280a4594d15706eb1e795930948f339bdbdfc26e847",
    "scenes/scene_0001/kinect/camK.npy": "8d2bc149bb565a0513c117471484bb0e469e02475896b49383bacb38758d0e09",
    "scenes/scene_0001/kinect/camera_poses.npy": "78188c30eaa834fc5413fd19c613b84b77aed121c1af4dd8a0c2b7943cef9d62",
    "scenes/scene_0001/kinect/depth/0000.png": "99a1fabcd574f5d72c54ffb2aacd5a5070ce03c270bb51cfa28041c11c9994e7",
    "scenes/scene_0001/kinect/label/0000.png": "92973d2c433c10754913a272f291b5df3b3fadfad066ac3a8bae5079035ef246",
    "scenes/scene_0001/kinect/meta/0000.mat": "fdcfc4be53716fdcf9cd06a00766e849aeba01ca554ffa87dc3d296d146d62f9",
    "scenes/scene_0001/kinect/rect/0000.npy": "287b59070bef9428e8d10a750a732f0c78159ca5a18b143af78d5f02e898a5e4",
    "scenes/scene_0001/kinect/rgb/0000.png": "7bb7dbe6100c39710ae2fa54304445f219a3b9827952abb9a036ec86d10ee105",
    "scenes/scene_0001/object_id_list.txt": "d59784813bbf8e9a47929bbd4195498a43979c690f9e799cfe2e14522217c48d",
    "splits.json": "2e9058c1fe4c2e030ca824b093965c93623258ffbc123dc2fbd68c509a476da2",
}
TINY = dict(scenes=2, frames=1, width=96, height=72, seed=3)
DEG = math.pi / 180


def sha256_of_files(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def test_default_synth_bit_identical(tmp_path):
    """The defaults (and naming them) write byte for byte what the generator wrote before."""
    root = generate_synthetic(tmp_path / "default", SynthConfig(**TINY)).root
    assert sha256_of_files(Path(root)) == DEFAULT_SHA256
    named = SynthConfig(**TINY, families="basic", grasp_labels="family")
    assert sha256_of_files(Path(generate_synthetic(tmp_path / "named", named).root)) == (
        DEFAULT_SHA256
    )


def angle_deg(grasps) -> np.ndarray:
    return np.rint(np.degrees(grasps.angle)).astype(int) % 180


def test_box_labels_are_its_two_face_pairs_at_mu_01():
    box = Shape("box", (0.06, 0.04, 0.05))  # both face pairs fit the 8 cm stroke with 1 cm spare
    g = analyse(box)
    best = g.select(g.mu < 0.15)
    assert set(angle_deg(best)) == {0, 90}  # closing along x (across the ends) and along y
    along_x = best.select(angle_deg(best) == 0)
    along_y = best.select(angle_deg(best) == 90)
    np.testing.assert_allclose(along_x.width, 0.06, atol=2e-4)
    np.testing.assert_allclose(along_y.width, 0.04, atol=2e-4)
    np.testing.assert_allclose(along_x.centre[:, 0], 0.0, atol=2e-4)  # midway between the faces
    np.testing.assert_allclose(along_y.centre[:, 1], 0.0, atol=2e-4)
    # every other grasp leans at least 15 degrees off the face normals (tan 15 deg = 0.27:
    # mu 0.3), and no grasp is rated better than its lean allows
    others = g.select(g.mu > 0.15)
    assert len(others) and np.all(others.mu >= 0.3 - 1e-9)
    lean = np.minimum(g.angle % (math.pi / 2), math.pi / 2 - g.angle % (math.pi / 2))
    assert np.all(g.mu >= np.tan(lean) - 0.01)
    # fingertips 2 cm below the 5 cm top (up to the 3 mm bevel lower beside the top's edges)
    assert np.all(np.abs(g.z - (0.05 - FRANKA.insertion)) <= 0.003 + 1e-9)
    assert np.mean(np.isclose(g.z, 0.05 - FRANKA.insertion)) > 0.5


def test_cylinder_labels_go_through_its_centre():
    r = 0.03
    g = analyse(Shape("cylinder", (r, 0.08)))
    e_perp = np.stack([-np.sin(g.angle), np.cos(g.angle)], axis=1)
    offset = np.abs(np.sum(g.centre * e_perp, axis=1))  # the closing line's distance to the axis
    best = g.select(g.mu < 0.15)
    assert set(angle_deg(best)) == set(range(0, 180, 15))  # through the centre at every angle
    assert np.all(offset[g.mu < 0.15] <= r * math.sin(math.atan(0.1)) + 1e-4)
    np.testing.assert_allclose(best.width, 2 * r, atol=2e-4)
    # off-centre lines need more friction: the contact normal leans asin(offset / r)
    need = np.tan(np.arcsin(np.minimum(offset / r, 1.0)))
    assert np.all(g.mu >= need - 0.01) and np.all(g.mu < need + 0.1 + 0.01)


def test_mug_handle_gives_narrow_grasps():
    r, wall, handle, thick = 0.038, 0.004, 0.03, 0.01
    mug = Shape("mug", (r, 0.08, wall, handle, thick))
    g = analyse(mug)
    body_x = mug.parts[0].x
    on_handle = g.centre[:, 0] > body_x + r + 0.002
    assert on_handle.sum() >= 3
    handle_grasps = g.select(on_handle)
    # across the handle (closing within 30 degrees of it): narrow, as real GraspNet handle
    # and rim grasps are (1-3 cm openings)
    across = handle_grasps.select(np.abs(np.cos(handle_grasps.angle)) <= 0.5 + 1e-9)
    assert len(across) >= 3 and np.all(across.width + FRANKA.clearance <= 0.025)
    square = handle_grasps.select(angle_deg(handle_grasps) == 90)
    assert len(square) >= 2 and np.all(square.mu < 0.15)
    np.testing.assert_allclose(square.width, thick, atol=2e-4)
    # the rim: grasps across the wall, all round it
    rho = np.hypot(g.centre[:, 0] - body_x, g.centre[:, 1])
    rim = g.select(np.abs(rho - (r - wall / 2)) < 0.002)
    assert len(rim) >= 12 and np.all(rim.width < 0.006)
    assert len(set(angle_deg(rim))) == 12


def placed_at(index: int, u: float, v: float, phi: float = 0.0) -> Placed:
    return Placed(index, u, v, phi, render=None, area=0)


@pytest.mark.parametrize(
    "neighbour_height, fingers_hit, palm_hits",
    [(0.01, False, False), (0.05, True, False), (0.12, True, True)],
)
def test_grasp_beside_a_taller_neighbour_is_rejected(neighbour_height, fingers_hit, palm_hits):
    """A box (6 x 4 x 5 cm, fingertips at 3 cm, palm underside at 7.5 cm) and a cylinder 8 mm beside its +y face."""
    box = Shape("box", (0.06, 0.04, 0.05))
    g = analyse(box)
    g = g.select(g.mu < 0.15)
    cylinder = Shape("cylinder", (0.02, neighbour_height))
    instances = [SimpleNamespace(shape=box), SimpleNamespace(shape=cylinder)]
    placed = [placed_at(0, 0.3, 0.2, 0.0), placed_at(1, 0.3, 0.2 + 0.02 + 0.008 + 0.02)]
    heights = scene_height_map(instances, placed)
    hit = neighbour_collision(g, placed[0], heights)
    # closing along y through the middle (a finger beside the cylinder), and along x (the
    # fingers at the box's ends, the cylinder only under the palm)
    centre_y = (angle_deg(g) == 90) & (np.abs(g.centre[:, 0]) < 1e-3)
    centre_x = (angle_deg(g) == 0) & (np.abs(g.centre[:, 1]) < 1e-3)
    assert centre_y.sum() == 1 and centre_x.sum() == 1
    assert bool(hit[centre_y][0]) == (fingers_hit or palm_hits)
    assert bool(hit[centre_x][0]) == palm_hits
    if fingers_hit and not palm_hits:  # only grasps whose +y finger reaches the cylinder
        assert np.all(angle_deg(g)[hit] == 90) and np.all(np.abs(g.centre[hit, 0]) < 0.03)
    # the same scene with the cylinder 1 m away rejects nothing
    far = [placed[0], placed_at(1, 1.3, 0.2)]
    assert not neighbour_collision(g, far[0], scene_height_map(instances, far)).any()


def test_height_map_of_the_others():
    box, cyl = Shape("box", (0.06, 0.04, 0.05)), Shape("cylinder", (0.02, 0.1))
    placed = [placed_at(0, 0.0, 0.0), placed_at(1, 0.1, 0.0)]
    hm = HeightMap.of_scene([SimpleNamespace(shape=box), SimpleNamespace(shape=cyl)], placed, 0.05)
    u, v = np.array([0.0, 0.1, 0.3]), np.array([0.0, 0.0, 0.0])
    np.testing.assert_allclose(hm.others(0, u, v), [0.0, 0.1, 0.0], atol=1e-6)  # own box unseen
    np.testing.assert_allclose(hm.others(1, u, v), [0.05, 0.0, 0.0], atol=1e-6)


@pytest.fixture(scope="module")
def analytic_parts(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("synth") / "parts"
    config = SynthConfig(
        scenes=4, frames=2, width=160, height=120, seed=1, families="parts", grasp_labels="analytic"
    )
    return Path(generate_synthetic(root, config).root)


def test_analytic_rows_are_graspnet_rows(analytic_parts):
    marker = json.loads((analytic_parts / "SYNTH.json").read_text())
    config = marker["config"]
    assert config["grasp_labels"] == "analytic" and config["families"] == "parts"
    assert marker["gripper"]["stroke"] == 0.08
    total = 0
    for cam in sorted(analytic_parts.glob("scenes/scene_*/kinect")):
        for rect in sorted(cam.glob("rect/*.npy")):
            rows = np.load(rect)
            assert rows.dtype == np.float32 and rows.shape[1] == 7
            rects, scores, ids = rectangles.from_graspnet(rows)
            mu = np.round(1.1 - scores.astype(np.float64), 3)  # scores are 1.1 - mu exactly
            assert set(mu.tolist()) <= set(np.round(np.arange(1, 11) * 0.1, 3).tolist())
            label = cv2.imread(str(cam / "label" / rect.name.replace(".npy", ".png")), -1)
            ix, iy = np.rint(rects[:, 0]).astype(int), np.rint(rects[:, 1]).astype(int)
            assert np.all(label[iy, ix] == ids + 1)  # each centre on its object's visible label
            total += len(rows)
    assert total > 0


def test_analytic_labels_keep_the_scenes(tmp_path):
    """Only rect differs between family and analytic labels of one seed."""
    a = Path(generate_synthetic(tmp_path / "a", SynthConfig(**TINY, families="mixed")).root)
    b = Path(
        generate_synthetic(
            tmp_path / "b", SynthConfig(**TINY, families="mixed", grasp_labels="analytic")
        ).root
    )
    ha, hb = sha256_of_files(a), sha256_of_files(b)
    assert ha.keys() == hb.keys()
    differ = {k for k in ha if ha[k] != hb[k]}
    assert differ and all("/rect/" in k for k in differ - {"SYNTH.json"})


@pytest.mark.parametrize("families", ["parts", "mixed"])
def test_part_families_in_classes(tmp_path, families):
    config = SynthConfig(scenes=6, frames=1, classes=12, width=96, height=72, families=families)
    root = Path(generate_synthetic(tmp_path / families, config).root)
    classes = json.loads((root / "SYNTH.json").read_text())["classes"]
    train_families, novel_families = FAMILY_SETS[families]
    train = {c["family"] for c in classes if c["group"] == "train"}
    novel = {c["family"] for c in classes if c["group"] == "novel"}
    assert train <= set(train_families) and novel <= set(novel_families) and not train & novel
    assert (train | novel) & set(PART_FAMILIES)
    assert set(TRAIN_FAMILIES) <= set(FAMILY_SETS["mixed"][0])
    assert set(NOVEL_FAMILIES) <= set(FAMILY_SETS["mixed"][1])


@pytest.mark.parametrize("family", PART_FAMILIES)
def test_part_shapes_are_height_fields_of_their_parts(family):
    shape = random_shape(family, np.random.default_rng(0), SynthConfig())
    r = shape.radius
    x, y = np.meshgrid(np.linspace(-1.2 * r, 1.2 * r, 121), np.linspace(-1.2 * r, 1.2 * r, 121))
    h = shape.height(x, y)
    assert np.isclose(h.max(), shape.h_max, atol=2e-3) and h.max() <= shape.h_max + 1e-9
    assert np.all(np.hypot(x, y)[h >= 0] <= r + 1e-9)  # the radius holds the footprint
    if shape.parts:
        np.testing.assert_array_equal(h, np.max([q.height(x, y) for q in shape.parts], axis=0))
    assert len(analyse(shape)) > 0  # every family with parts has a grasp a Franka can take


def test_agreement_counts():
    (row,) = agreement(("box",), shapes_per_family=2, seed=0)
    assert row["family"] == "box" and 0 < row["kept"] <= row["family_labels"]
    assert 0 <= row["added"] <= row["analytic"] and row["mu_0.1"] <= row["analytic"]


@pytest.mark.parametrize(
    "changes, match", [({"families": "shapes"}, "--families"), ({"grasp_labels": "x"}, "--grasp")]
)
def test_bad_options(tmp_path, changes, match):
    with pytest.raises(ConfigError, match=match):
        generate_synthetic(tmp_path / "out", SynthConfig(**TINY, **changes))


def test_cli_options(tmp_path):
    from sgcli.cli import app

    runner = CliRunner()
    args = ["--quiet", "synth", str(tmp_path / "ds"), "--scenes", "2", "--frames", "1"]
    args += ["--size", "96x72", "--families", "parts", "--grasp-labels", "analytic"]
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    config = json.loads((tmp_path / "ds" / "SYNTH.json").read_text())["config"]
    assert config["families"] == "parts" and config["grasp_labels"] == "analytic"
    bad = runner.invoke(app, ["synth", str(tmp_path / "x"), "--grasp-labels", "mask"])
    assert bad.exit_code == 2
