"""Every registered backend meets its interface's contract, and refuses options it does not take.

The tests iterate ``SEGMENTATORS``, ``EMBEDDERS`` and ``DATASETS`` themselves,
so a newly registered backend is tested without anyone adding it here; what a
new entry does need is a recipe in ``*_RECIPES`` (the name of a fixture giving
its tiny settings), and its test fails until it has one.

Tiny settings: a tiny randomly initialised SAM of vit_b's encoder width (one
block) saved as a checkpoint, a random SAM 2.1 hiera-tiny and MobileSAM saved in the formats
Meta and MobileSAM release, a random ViT-S/16 at 32 px saved in PMF's and
DINO's formats, a COCO results file of a synthetic frame's masks; datasets
are ``sgcli synth`` output and the OCID tree of ``tests/datasets/ocid_fixture``.
"""

from __future__ import annotations

import json
from dataclasses import fields
from functools import partial

import numpy as np
import pytest
import torch

from sgcli._registry import option_names
from sgcli.datasets.base import Dataset, FrameLabels, FrameRef, SplitSpec
from sgcli.datasets.registry import DATASETS, open_dataset
from sgcli.errors import ConfigError
from sgcli.fewshot.base import Embedder
from sgcli.fewshot.crops import masked_crops
from sgcli.fewshot.registry import EMBEDDERS, build_embedder
from sgcli.segment.base import Segmentator
from sgcli.segment.registry import SEGMENTATORS, build_segmentator
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import Proposals, heatmap_shape

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])

#: registry name -> fixture giving the tiny options it is built with (None: no options)
SEGMENTATOR_RECIPES = {
    "sam": "sam_options",
    "classic": None,
    "coco-json": "coco_json_options",
    "sam2": "sam2_options",
    "mobile-sam": "mobile_sam_options",
}
EMBEDDER_RECIPES = {"pmf": "pmf_options", "dino": "dino_options", "handcrafted": None}
#: registry name -> fixture giving ``(root, options)``
DATASET_RECIPES = {"graspnet": "graspnet_recipe", "ocid": "ocid_recipe"}

pytestmark = pytest.mark.usefixtures("one_thread")


def cases(registry: dict) -> list:
    """(name, device) for every entry: each device where it takes one, else None."""
    return [
        pytest.param(name, device, id=f"{name}-{device}" if device else name)
        for name, builder in registry.items()
        for device in (DEVICES if "device" in option_names(builder) else [None])
    ]


def recipe(request, kind: str, recipes: dict, name: str):
    if name not in recipes:
        pytest.fail(
            f"{kind} {name!r} is registered but has no tiny settings: "
            f"add it to {kind.upper()}_RECIPES in tests/test_registries.py"
        )
    fixture = recipes[name]
    return {} if fixture is None else request.getfixturevalue(fixture)


def with_device(options: dict, device: str | None) -> dict:
    return options if device is None else {**options, "device": device}


def assert_config(a: dict, b: dict) -> None:
    """JSON-serialisable, read back unchanged (as the cache stores it), and equal to ``b``."""
    assert isinstance(a, dict) and a
    assert json.loads(json.dumps(a)) == a
    assert a == b


# ---- shared data ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def synth_dataset(synth_root) -> Dataset:
    return open_dataset("graspnet", synth_root)


@pytest.fixture(scope="module")
def frame(synth_dataset) -> Frame:
    """A synthetic 160x120 RGB-D frame with four objects."""
    frame = synth_dataset.load(synth_dataset.frame_refs()[0].key)
    assert frame.depth is not None and len(frame.instance_classes) >= 2
    return frame


# ---- segmentator recipes -------------------------------------------------------------------------


def tiny_sam_b(seed: int = 0):
    """A tiny SAM whose encoder has vit_b's width (768, so a checkpoint reads as vit_b): one block."""
    from tests.segment.test_sam import tiny_sam

    return tiny_sam(
        256, 64, seed, encoder_dim=768, encoder_depth=1, mlp_ratio=0.25, global_attn_indexes=(), mask_in_chans=8
    )


@pytest.fixture(scope="module")
def sam_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("sam") / "sam_vit_b_01ec64.pth"
    torch.save(tiny_sam_b().state_dict(), path)
    return path


@pytest.fixture
def sam_options(sam_checkpoint, monkeypatch) -> dict:
    """The checkpoint read by ``load_sam`` as Meta's are, into the tiny architecture."""
    from sgcli.segment import sam as sam_module

    monkeypatch.setattr(
        sam_module, "sam_model_registry", {"vit_b": lambda checkpoint=None: tiny_sam_b(1)}
    )
    return {
        "sam_checkpoint": sam_checkpoint,
        "model": "vit_b",
        "points_per_side": 4,
        "points_per_batch": 6,
        "pred_iou_thresh": 0.0,
        "stability_score_thresh": 0.0,
    }


@pytest.fixture(scope="module")
def sam2_options(tmp_path_factory) -> dict:
    """A randomly initialised SAM 2.1 hiera-tiny (the sam2 package's config) saved as Meta releases
    checkpoints, ``{"model": state dict}``; ``load_sam2`` reads the model from its tensors."""
    pytest.importorskip("sam2", reason="the sam2 extra is not installed")
    from sam2.build_sam import build_sam2

    from sgcli.segment.sam2 import MODELS

    torch.manual_seed(0)
    model = build_sam2(MODELS["sam2.1_hiera_tiny"], None, device="cpu")
    path = tmp_path_factory.mktemp("sam2") / "sam2.1_hiera_tiny.pt"
    torch.save({"model": model.state_dict()}, path)
    return {
        "sam_checkpoint": path,
        "points_per_side": 2,
        "pred_iou_thresh": 0.0,
        "stability_score_thresh": 0.0,
    }


@pytest.fixture(scope="module")
def mobile_sam_options(tmp_path_factory) -> dict:
    """A randomly initialised MobileSAM saved as MobileSAM releases ``mobile_sam.pt`` (a state dict)."""
    pytest.importorskip("mobile_sam", reason="the mobile-sam extra is not installed")
    from sgcli.segment.mobile_sam import build_mobile_sam

    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("mobile_sam") / "mobile_sam.pt"
    torch.save(build_mobile_sam().state_dict(), path)
    return {
        "sam_checkpoint": path,
        "points_per_side": 3,
        "points_per_batch": 4,
        "pred_iou_thresh": 0.0,
        "stability_score_thresh": 0.0,
    }


@pytest.fixture(scope="module")
def coco_json_options(tmp_path_factory, frame) -> dict:
    """A COCO results file holding the frame's ground-truth masks."""
    ids = sorted(frame.instance_classes)
    rles = rle_utils.encode(np.stack([frame.instance_mask(i) for i in ids]))
    results = [
        {"image_id": frame.key, "segmentation": rle_utils.to_json(r), "score": 0.5 + 0.1 * k}
        for k, r in enumerate(rles)
    ]
    path = tmp_path_factory.mktemp("coco") / "coco_instances_results.json"
    path.write_text(json.dumps(results))
    return {"predictions": path}


# ---- embedder recipes ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def vit_state() -> dict[str, torch.Tensor]:
    """A seeded random ViT-S/16 at 32 px (a 2x2 patch grid), fp16 as PMF saves it."""
    from sgcli.fewshot.vit import build_vit

    torch.manual_seed(0)
    model = build_vit("vit_small_patch16", 32)
    with torch.no_grad():
        torch.nn.init.normal_(model.cls_token, std=0.02)
    return {k: v.detach().half() for k, v in model.state_dict().items()}


@pytest.fixture(scope="module")
def pmf_options(tmp_path_factory, vit_state) -> dict:
    path = tmp_path_factory.mktemp("pmf") / "best.pth"
    torch.save({"model": {f"backbone.{k}": v for k, v in vit_state.items()}}, path)
    return {"checkpoint": path, "input_size": 32, "batch_size": 2}


@pytest.fixture(scope="module")
def dino_options(tmp_path_factory, vit_state) -> dict:
    path = tmp_path_factory.mktemp("dino") / "dino_deitsmall16_pretrain.pth"
    torch.save(vit_state, path)
    return {"checkpoint": path, "input_size": 32, "batch_size": 2}


# ---- dataset recipes -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def graspnet_recipe(synth_root):
    return synth_root, {"camera": "kinect"}


@pytest.fixture(scope="module")
def ocid_recipe(tmp_path_factory):
    from tests.datasets import ocid_fixture as fx

    if not fx.real_frame_available():
        pytest.fail(f"real OCID frame not found in {fx.real_ocid_dir()}: the tests need ../shared")
    return fx.build_ocid_fixture(tmp_path_factory.mktemp("ocid"))["root"], {}


# ---- contracts -----------------------------------------------------------------------------------


@pytest.mark.parametrize("name,device", cases(SEGMENTATORS))
def test_segmentator_contract(request, synth_dataset, frame, name, device):
    options = recipe(request, "segmentator", SEGMENTATOR_RECIPES, name)
    segmentator = build_segmentator(name, synth_dataset, **with_device(options, device))
    assert isinstance(segmentator, Segmentator) and segmentator.name == name

    proposals = segmentator.propose(frame)
    assert isinstance(proposals, Proposals)
    assert (proposals.height, proposals.width) == (frame.height, frame.width)
    n = len(proposals)
    assert n > 0, "the tiny settings must give the backend something to propose"
    assert len(proposals.rles) == n
    assert all(list(r["size"]) == [frame.height, frame.width] for r in proposals.rles)
    masks = rle_utils.decode(proposals.rles)
    assert masks.shape == (n, frame.height, frame.width) and masks.dtype == bool
    assert proposals.scores.shape == (n,) and proposals.scores.dtype == np.float32
    assert np.isfinite(proposals.scores).all()
    assert proposals.stability.shape == (n,) and proposals.stability.dtype == np.float32
    assert proposals.points.shape == (n, 2) and proposals.points.dtype == np.float32
    if proposals.heatmaps is not None:
        shape = (n, *heatmap_shape(frame.height, frame.width))
        assert proposals.heatmaps.shape == shape and proposals.heatmaps.dtype == np.uint8

    again = build_segmentator(
        name, synth_dataset, **with_device(options, "cpu" if device else None)
    )
    assert_config(segmentator.config(), again.config())


@pytest.mark.parametrize("name,device", cases(EMBEDDERS))
def test_embedder_contract(request, frame, name, device):
    options = recipe(request, "embedder", EMBEDDER_RECIPES, name)
    embedder = build_embedder(name, **with_device(options, device))
    assert isinstance(embedder, Embedder) and embedder.name == name
    assert isinstance(embedder.finetunable, bool)
    size, dim = embedder.input_size, embedder.dim
    assert isinstance(size, int) and size > 0 and isinstance(dim, int) and dim > 0

    ids = sorted(frame.instance_classes)
    crops, masks = masked_crops(frame.rgb, np.stack([frame.instance_mask(i) for i in ids]), size)
    features = embedder.embed(crops, masks)
    assert features.shape == (len(ids), dim) and features.dtype == np.float32
    assert np.isfinite(features).all()
    np.testing.assert_allclose(np.linalg.norm(features, axis=1), 1.0, atol=1e-5)
    assert not np.allclose(features[0], features[1]), "different objects, different features"
    repeat = embedder.embed(crops, masks)
    if device in (None, "cpu"):
        np.testing.assert_array_equal(repeat, features)
    else:
        np.testing.assert_allclose(repeat, features, atol=1e-6)

    again = build_embedder(name, **with_device(options, "cpu" if device else None))
    assert_config(embedder.config(), again.config())


@pytest.mark.parametrize("name", list(DATASETS))
def test_dataset_contract(request, name):
    root, options = recipe(request, "dataset", DATASET_RECIPES, name)
    dataset = open_dataset(name, root, **options)
    assert isinstance(dataset, Dataset) and dataset.name == name

    refs = dataset.frame_refs()
    assert refs and all(isinstance(r, FrameRef) and r.key and r.scene for r in refs)
    keys = [r.key for r in refs]
    assert len(set(keys)) == len(keys)
    for split in dataset.split_names:
        fold = 0 if split in dataset.folded_splits else None
        assert isinstance(dataset.split_spec(split, fold), SplitSpec)
        assert {r.key for r in dataset.frame_refs(split, fold)} <= set(keys)

    names = dataset.class_names()
    for key in keys:
        frame = dataset.load(key)
        assert isinstance(frame, Frame) and frame.key == key
        h, w = frame.height, frame.width
        assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
        assert frame.depth is None or (
            frame.depth.shape == (h, w) and frame.depth.dtype == np.float32
        )
        assert frame.instances.shape == (h, w) and frame.instances.dtype == np.int32
        assert frame.intrinsics is None or (
            frame.intrinsics.shape == (3, 3) and frame.intrinsics.dtype == np.float64
        )
        classes = frame.instance_classes
        assert all(
            isinstance(i, int) and i > 0 and isinstance(c, int) and c >= 0
            for i, c in classes.items()
        )
        assert set(np.unique(frame.instances).tolist()) - {0} <= set(classes)
        if names:  # datasets that name their classes name every labelled one
            assert set(classes.values()) <= set(names)
        grasps = frame.grasps
        assert grasps.rects.shape == (len(grasps), 5) and grasps.rects.dtype == np.float32
        assert np.isfinite(grasps.rects).all()
        assert set(grasps.instance_ids.tolist()) <= set(classes)

        labels = dataset.read_instances(key)
        assert isinstance(labels, FrameLabels) and (labels.height, labels.width) == (h, w)
        assert {i.instance_id: i.class_id for i in labels.instances} == classes
        for info in labels.instances:
            assert info.area == int((frame.instances == info.instance_id).sum())
            assert info.n_grasps == len(grasps.of_instance(info.instance_id))
        assert dataset.rgb_path(key).is_file()


# ---- options -------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(SEGMENTATORS))
def test_segmentator_refuses_an_unknown_option(name):
    accepted = option_names(SEGMENTATORS[name])
    expected = f"segmentator {name}: unknown option 'min_aera'; it takes: {', '.join(accepted)}"
    for build in (partial(build_segmentator, name), SEGMENTATORS[name]):
        with pytest.raises(ConfigError) as info:
            build(None, min_aera=0.1, device="cpu")
        assert str(info.value) == expected


@pytest.mark.parametrize("name", list(EMBEDDERS))
def test_embedder_refuses_an_unknown_option(name):
    accepted = option_names(EMBEDDERS[name])
    expected = f"embedder {name}: unknown options 'chekpoint', 'bach_size'; it takes: {', '.join(accepted)}"
    for build in (partial(build_embedder, name), EMBEDDERS[name]):
        with pytest.raises(ConfigError) as info:
            build(chekpoint="best.pth", bach_size=8, device="cpu")
        assert str(info.value) == expected


@pytest.mark.parametrize("name", list(DATASETS))
def test_dataset_refuses_an_unknown_option(tmp_path, name):
    accepted = option_names(DATASETS[name])
    with pytest.raises(ConfigError) as info:  # refused before the root is looked at
        open_dataset(name, tmp_path, split_fiel=tmp_path / "splits.json")
    assert (
        str(info.value)
        == f"dataset {name}: unknown option 'split_fiel'; it takes: {', '.join(accepted)}"
    )


def test_another_backends_options_are_dropped_at_the_front_door_only(synth_root, frame):
    """The CLI passes one option set to whichever backend is chosen (SAM's grid to classic)."""
    classic = build_segmentator("classic", None, points_per_side=8, model="vit_h", device="cpu")
    assert len(classic.propose(frame)) > 0
    with pytest.raises(ConfigError, match="segmentator classic: unknown option 'points_per_side'"):
        SEGMENTATORS["classic"](None, points_per_side=8)
    assert build_embedder("handcrafted", checkpoint=None, batch_size=64).dim > 0
    assert open_dataset("graspnet", synth_root, camera=None).camera == "kinect"
    with pytest.raises(
        ConfigError, match="dataset ocid: unknown option 'camara'; it takes: split_file"
    ):
        open_dataset("ocid", synth_root, camera="kinect", camara="kinect")


def test_builders_name_every_setting_of_their_config():
    from sgcli.fewshot.vit import VitConfig
    from sgcli.segment.sam import SamConfig

    sam = {f.name for f in fields(SamConfig)} - {"checkpoint"} | {"sam_checkpoint"}
    assert set(option_names(SEGMENTATORS["sam"])) == sam
    for name in ("pmf", "dino"):
        assert set(option_names(EMBEDDERS[name])) == {f.name for f in fields(VitConfig)}


@pytest.mark.parametrize("name,module,config", [("sam2", "sam2", "Sam2Config"), ("mobile-sam", "mobile_sam", "MobileSamConfig")])
def test_sam_family_builders_name_every_setting_of_their_config(name, module, config):
    """Every setting of SAM2AutomaticMaskGenerator / MobileSAM's generator, under its own name."""
    import importlib

    pytest.importorskip(module, reason=f"the {name} extra is not installed")
    settings = {f.name for f in fields(getattr(importlib.import_module(f"sgcli.segment.{module}"), config))}
    renamed = {"checkpoint": "sam_checkpoint", "model": "sam2_model"}
    assert set(option_names(SEGMENTATORS[name])) == {renamed.get(s, s) for s in settings}


def test_a_builder_taking_kwargs_is_refused():
    def build(dataset, *, device=None, **options):
        raise AssertionError("never called")

    with pytest.raises(TypeError, match=r"takes \*\*kwargs"):
        option_names(build)
    for registry in (SEGMENTATORS, EMBEDDERS, DATASETS):
        for builder in registry.values():
            option_names(builder)  # no registered builder hides options in **kwargs
