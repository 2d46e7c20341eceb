"""The ``mobile-sam`` backend: mask for mask what MobileSAM's own generator returns.

The official side is MobileSAM's package (PyPI ``mobilesam-mirror``, import
``mobile_sam``): its ``build_sam_vit_t`` (the real model: a 5M-parameter
TinyViT at 1024 pixels and SAM's prompt encoder and mask decoder), randomly
initialised from a seed (no weights are downloaded) and shaped as the SAM
tests shape theirs (``tests/segment/test_sam.py::shape_sam``: each point gives
three nested blobs around it and the filters each drop some masks), and its
``SamAutomaticMaskGenerator``. sgcli's side is the model :func:`build_mobile_sam`
builds with the same weights (saved and read back in MobileSAM's format where
the loading is tested). The frames are the real OCID frame of
``../shared/realdata``, resized.
"""

from __future__ import annotations

import hashlib
import json

import cv2
import numpy as np
import pytest
import torch

mobile_sam = pytest.importorskip("mobile_sam", reason="the mobile-sam extra: pip install -e '.[mobile-sam]'")

from sgcli.errors import ConfigError, SgcliError  # noqa: E402
from sgcli.segment import mobile_sam as mobile_module  # noqa: E402
from sgcli.segment.mobile_sam import (  # noqa: E402
    STEM_KEY,
    MobileSamCheckpointError,
    MobileSamConfig,
    MobileSamSegmentator,
    build_mobile_sam,
    load_mobile_sam,
)
from sgcli.structures import rle as rle_utils  # noqa: E402
from sgcli.structures.frame import Frame  # noqa: E402
from tests.realdata.frames import OCID_RGB  # noqa: E402
from tests.segment.test_sam import assert_same, shape_sam  # noqa: E402

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])

pytestmark = pytest.mark.usefixtures("reproducible_torch")


def real_frame(realdata, height: int = 120, width: int = 160) -> np.ndarray:
    """(H, W, 3) uint8 RGB: the real OCID frame resized (area interpolation)."""
    bgr = cv2.imread(str(realdata / OCID_RGB), cv2.IMREAD_COLOR)
    assert bgr is not None, f"cannot read {realdata / OCID_RGB}"
    small = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))


def frame_of(rgb: np.ndarray, key: str = "ocid/0") -> Frame:
    h, w = rgb.shape[:2]
    return Frame(key, rgb, None, np.zeros((h, w), np.int32), {}, None)


def official_model(seed: int = 0):
    """``mobile_sam.build_sam_vit_t()``, randomly initialised from ``seed``, shaped."""
    torch.manual_seed(seed)
    return shape_sam(mobile_sam.build_sam_vit_t())


@pytest.fixture(scope="module")
def theirs(reproducible_torch):
    return official_model()


@pytest.fixture(scope="module")
def mine(theirs):
    """sgcli's MobileSAM with the official model's weights."""
    model = build_mobile_sam()
    model.load_state_dict(theirs.state_dict(), strict=True)
    return model


def official(model, rgb: np.ndarray, **settings) -> list[dict]:
    generator = mobile_sam.SamAutomaticMaskGenerator(model, output_mode="binary_mask", **settings)
    return generator.generate(rgb)


def ours(model, rgb: np.ndarray, **settings):
    return MobileSamSegmentator(MobileSamConfig(None, **settings), model=model).propose(frame_of(rgb))


# ------------------------------------------------------------------- agreement
SETTINGS = {
    "grid": dict(points_per_side=6, pred_iou_thresh=0.25, stability_score_thresh=0.9),
    # batches of 24, 24, 16 points, a stricter NMS, the stability offset moved
    "offset-nms-batch": dict(
        points_per_side=8,
        points_per_batch=24,
        pred_iou_thresh=0.25,
        stability_score_thresh=0.95,
        stability_score_offset=0.5,
        box_nms_thresh=0.5,
    ),
}
SHAPES = {"landscape": (120, 160), "odd-portrait": (131, 97)}


@pytest.mark.parametrize("shape", SHAPES.values(), ids=SHAPES.keys())
@pytest.mark.parametrize("name", list(SETTINGS))
def test_same_masks_as_official_generator(theirs, mine, realdata, name, shape):
    settings = SETTINGS[name]
    rgb = real_frame(realdata, *shape)
    anns = official(theirs, rgb, **settings)
    proposals = ours(mine, rgb, **settings)
    assert len(anns) >= 20  # a good number of masks survive: the test compares something
    assert len(anns) < 3 * settings["points_per_side"] ** 2 * 0.9  # and filters or NMS dropped some
    assert_same(proposals, anns)


@pytest.mark.parametrize("device", DEVICES)
def test_same_masks_on_device_and_with_mask_threshold(theirs, mine, realdata, device, monkeypatch):
    """A non-zero mask threshold (the official generator reads it from the model) on every device."""
    for model in (theirs, mine):
        monkeypatch.setattr(model, "mask_threshold", 20.0)
    settings = dict(points_per_side=6, pred_iou_thresh=0.25, stability_score_thresh=0.85)
    rgb = real_frame(realdata)
    try:
        anns = official(theirs.to(device), rgb, **settings)
        proposals = ours(mine.to(device), rgb, mask_threshold=20.0, device=device, **settings)
    finally:
        theirs.to("cpu"), mine.to("cpu")
    assert len(anns) >= 20
    assert_same(proposals, anns)


def test_more_than_255_masks_in_a_frame(theirs, mine, realdata):
    """Every filter relaxed: 300 masks in one frame, the same as the official ones."""
    rgb = real_frame(realdata)
    settings = dict(points_per_side=10, pred_iou_thresh=0.0, stability_score_thresh=0.0, box_nms_thresh=1.0)
    anns = official(theirs, rgb, **settings)
    proposals = ours(mine, rgb, **settings)
    assert len(anns) == 300
    assert_same(proposals, anns)
    np.testing.assert_array_equal(proposals.areas, rle_utils.decode(proposals.rles).sum(axis=(1, 2)))


# ----------------------------------------------------------------- the backend
def test_the_model_is_mobile_sams():
    """sgcli's build has build_sam_vit_t's tensors, key for key and shape for shape."""
    expected = mobile_sam.build_sam_vit_t().state_dict()
    built = build_mobile_sam().state_dict()
    assert list(built) == list(expected)
    assert all(built[k].shape == v.shape and built[k].dtype == v.dtype for k, v in expected.items())


def test_config_names_the_model_and_the_weights(mine, tmp_path, monkeypatch):
    monkeypatch.setattr(mobile_module, "load_mobile_sam", lambda *a, **k: pytest.fail("must not load"))
    in_memory = MobileSamSegmentator(MobileSamConfig(None), model=mine).config()
    json.dumps(in_memory)
    assert in_memory["model"] == "vit_t" and in_memory["checkpoint"] is None
    other = MobileSamSegmentator(MobileSamConfig(None), model=build_mobile_sam()).config()
    assert other["weights_sha256"] != in_memory["weights_sha256"]
    checkpoint = tmp_path / "mobile_sam.pt"
    checkpoint.write_bytes(b"weights" * 100)
    a = MobileSamSegmentator(MobileSamConfig(checkpoint, points_per_batch=16), model=mine).config()
    b = MobileSamSegmentator(MobileSamConfig(checkpoint, device="cuda"), model=mine).config()
    assert a == b and "device" not in a and "points_per_batch" not in a
    assert a["model"] == "vit_t" and a["checkpoint"] == "mobile_sam.pt"
    assert a["checkpoint_sha256"] == hashlib.sha256(b"weights" * 100).hexdigest()[:12]
    assert a["points_per_side"] == 32 and a["pred_iou_thresh"] == 0.88 and a["box_nms_thresh"] == 0.7
    assert MobileSamSegmentator(MobileSamConfig(checkpoint, box_nms_thresh=0.5), model=mine).config() != a


def test_settings_are_checked():
    with pytest.raises(ConfigError, match="--points-per-side \\(0\\)"):
        MobileSamConfig(None, points_per_side=0)
    with pytest.raises(ConfigError, match="--stability-score-offset is -1.0"):
        MobileSamConfig(None, stability_score_offset=-1.0)


# ----------------------------------------------------------------- checkpoints
def one_line_error(excinfo) -> str:
    message = str(excinfo.value)
    assert "\n" not in message
    assert isinstance(excinfo.value, SgcliError)
    return message


def test_the_released_format_loads_and_proposes_as_the_official_generator(theirs, realdata, tmp_path):
    path = tmp_path / "mobile_sam.pt"
    torch.save(theirs.state_dict(), path)  # MobileSAM's format: a plain state dict
    loaded = load_mobile_sam(path, "cpu")
    expected = theirs.state_dict()
    assert all(torch.equal(loaded.state_dict()[k], v) for k, v in expected.items())
    settings = dict(points_per_side=4, pred_iou_thresh=0.25, stability_score_thresh=0.9)
    rgb = real_frame(realdata)
    segmentator = MobileSamSegmentator(MobileSamConfig(path, **settings))
    assert segmentator.config()["checkpoint"] == "mobile_sam.pt"
    proposals = segmentator.propose(frame_of(rgb))
    anns = official(theirs, rgb, **settings)
    assert len(anns) >= 5
    assert_same(proposals, anns)


def test_missing_checkpoint(tmp_path):
    path = tmp_path / "mobile_sam.pt"
    with pytest.raises(MobileSamCheckpointError) as info:
        load_mobile_sam(path, "cpu")
    assert one_line_error(info) == (
        f"{path}: MobileSAM checkpoint not found; pass --sam-checkpoint PATH to mobile_sam.pt"
    )
    with pytest.raises(MobileSamCheckpointError, match="no MobileSAM checkpoint given"):
        MobileSamSegmentator(MobileSamConfig(None))
    with pytest.raises(MobileSamCheckpointError, match="a directory"):
        load_mobile_sam(tmp_path, "cpu")


@pytest.mark.parametrize(
    "content,expected",
    [
        (b"\x00\x01 definitely not a pickle" * 10, "torch.load failed"),
        ([1, 2, 3], "it holds a list of 3 items"),
        ({}, "it holds a dict of 0 items"),
        ({"image_encoder.patch_embed.proj.weight": torch.zeros(768, 3, 16, 16)}, "a SAM \\(ViT\\) state dict"),
        ({"model": {"image_encoder.trunk.patch_embed.proj.weight": torch.zeros(96, 3, 7, 7)}}, "a SAM 2 checkpoint"),
        ({STEM_KEY: torch.zeros(32, 3, 3, 3), "step": 3}, "not named tensors"),
        ({"model.weight": torch.zeros(3)}, f"no {STEM_KEY}"),
    ],
    ids=["random-bytes", "list", "empty", "sam1", "sam2", "non-tensor", "foreign-keys"],
)
def test_not_a_mobile_sam_checkpoint(tmp_path, content, expected):
    path = tmp_path / "weights.pt"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(content, path)
    with pytest.raises(MobileSamCheckpointError, match=expected) as info:
        load_mobile_sam(path, "cpu")
    assert one_line_error(info).startswith(f"{path}: ")


def test_an_incomplete_state_dict_does_not_fit(tmp_path):
    path = tmp_path / "partial.pt"
    torch.save({STEM_KEY: torch.zeros(32, 3, 3, 3), "extra.weight": torch.zeros(1)}, path)
    with pytest.raises(MobileSamCheckpointError) as info:
        load_mobile_sam(path, "cpu")
    message = one_line_error(info)
    assert message.startswith(f"{path}: does not fit MobileSAM (")
    assert "tensors missing" in message and "1 unexpected, e.g. extra.weight" in message
