"""The ``sam2`` backend: mask for mask what the sam2 package's own generator returns.

The model is SAM 2.1 hiera-tiny built from the sam2 package's own config
(``configs/sam2.1/sam2.1_hiera_t.yaml``, ``build_sam2``), randomly initialised
from a seed: no weights are downloaded. SAM 2's image predictor takes only its
1024-pixel input, so the model keeps its real size (the encoder runs in about
3 CPU s, the decoder in about 0.2 s a prompt). Random weights alone give
image-wide noise that NMS collapses to one mask, so :func:`shape_sam2` sets a
few weights by hand, as ``tests/segment/test_sam.py::shape_sam`` does for SAM:
each point prompt then yields three nested blobs around it, the predicted IoU
depends on the image under the blob, and the filters (IoU, stability, NMS,
the crop-edge filter, the NMS between crops) each drop some masks. The frames
are the real OCID frame of ``../shared/realdata``, resized.
"""

from __future__ import annotations

import hashlib
import json
import warnings

import cv2
import numpy as np
import pytest
import torch

sam2 = pytest.importorskip("sam2", reason="the sam2 extra: SAM2_BUILD_CUDA=0 pip install -e '.[sam2]'")

from sam2.automatic_mask_generator import SAM2AutomaticMaskGenerator  # noqa: E402
from sam2.build_sam import build_sam2  # noqa: E402
from sam2.modeling.sam2_base import SAM2Base  # noqa: E402
from sam2.sam2_image_predictor import SAM2ImagePredictor  # noqa: E402

from sgcli.errors import ConfigError, DataError, SgcliError  # noqa: E402
from sgcli.segment import sam2 as sam2_module  # noqa: E402
from sgcli.segment.sam2 import (  # noqa: E402
    MODELS,
    WIDTH_KEY,
    Sam2CheckpointError,
    Sam2Config,
    Sam2Segmentator,
    _CropGeometry,
    load_sam2,
    model_name,
)
from sgcli.structures import rle as rle_utils  # noqa: E402
from sgcli.structures.frame import Frame  # noqa: E402
from sgcli.structures.proposals import heatmap_shape  # noqa: E402
from tests.realdata.frames import OCID_RGB  # noqa: E402

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
TINY_CONFIG = MODELS["sam2.1_hiera_tiny"]

pytestmark = [
    pytest.mark.usefixtures("reproducible_torch"),
    # SAM 2's postprocessing warns where its CUDA extension is missing (min_mask_region_area),
    # and its official predictor scripts its resize (deprecated in torch 2.14)
    pytest.mark.filterwarnings("ignore:cannot import name '_C' from 'sam2':UserWarning"),
    pytest.mark.filterwarnings("ignore:`torch.jit.script` is deprecated:FutureWarning"),
]


# --------------------------------------------------------------------- the model
def _zero(linear: torch.nn.Module) -> None:
    linear.weight.zero_()
    if linear.bias is not None:
        linear.bias.zero_()


@torch.no_grad()
def shape_sam2(
    model: SAM2Base,
    areas: tuple[float, float, float, float] = (0.04, 0.025, 0.06, 0.15),
    slope: float = 200.0,
    calibration_image: np.ndarray | None = None,
) -> SAM2Base:
    """Set weights of a randomly initialised SAM 2 so point prompts give blobs around the point.

    ``shape_sam``'s construction on SAM 2's decoder: the decoder's first
    image-to-token attention compares each pixel's positional encoding with
    the point token's (``PE(x) . PE(p)`` falls off with ``|x - p|``), so
    every pixel gets the attention weight of the point (a bump around it) in
    one channel ``u``; the upscaling passes ``u`` through (the high-resolution
    features' projections ``conv_s0``/``conv_s1`` are zero) and the three
    multimask hypernetworks threshold it at three levels and the single-mask
    one at a fourth (mask areas ``areas[1:]`` and ``areas[0]`` of the image,
    calibrated on ``calibration_image`` or a grey image) with logit slope
    ``slope``. The image embedding (the FPN neck's
    stride-16 lateral projection; the stride-32 level and ``no_mem_embed``
    zero) is a constant, a normalised random projection of the trunk's
    features ("content") and a little content in ``u``; the IoU token
    attends to the content under the bump through the random IoU head (a
    sigmoid). The object-score token takes the padding token's tag.
    """
    dec, pe_enc = model.sam_mask_decoder, model.sam_prompt_encoder
    tr = dec.transformer
    d = dec.transformer_dim
    half = d // 2  # PE channels: sin of half frequencies, then their cos
    tags = [0, 1, 2, 3, half, half + 1, half + 2, half + 3]  # token identities
    content = [4, 5, 6, 7, half + 4, half + 5, half + 6, half + 7]  # image content
    free = list(range(8, half))  # frequencies left to the position kernel
    iou_t, mask_t, point_t, pad_t, u = tags[0], tags[1:5], tags[5], tags[6], tags[7]
    eye, big = torch.eye(d), 20.0

    dec.iou_token.weight.copy_(big * eye[iou_t][None])
    dec.mask_tokens.weight.copy_(big * eye[mask_t])
    dec.obj_score_token.weight.copy_(big * eye[pad_t][None])
    for emb in pe_enc.point_embeddings:
        emb.weight.zero_()
    pe_enc.point_embeddings[1].weight.copy_(big * eye[point_t][None])
    pe_enc.not_a_point_embed.weight.copy_(big * eye[pad_t][None])
    pe_enc.no_mask_embed.weight.zero_()
    for conv in (dec.conv_s0, dec.conv_s1):  # no high-resolution features in the upscaling
        _zero(conv)
    model.no_mem_embed.zero_()
    convs = model.image_encoder.neck.convs
    _zero(convs[0].conv)  # the stride-32 level, added top-down to the stride-16 one
    lateral = convs[1].conv  # the stride-16 level: SAM 2's image embedding
    projection = lateral.weight[content].clone()
    _zero(lateral)
    lateral.weight[content] = projection
    lateral.weight[u] = 0.3 * projection[0]
    lateral.bias[pad_t] = 4.0

    for i, layer in enumerate(tr.layers):
        for att in (
            layer.self_attn,
            layer.cross_attn_token_to_image,
            layer.cross_attn_image_to_token,
        ):
            _zero(att.out_proj)
        _zero(layer.mlp.layers[-1])
        if i:
            continue
        for lin in (
            layer.self_attn.q_proj,
            layer.self_attn.k_proj,
            layer.self_attn.v_proj,
            layer.self_attn.out_proj,
        ):  # every token attends to itself
            lin.weight.copy_(eye)
            lin.bias.zero_()
        att = layer.cross_attn_image_to_token  # pixels attend to the point by position
        head_dim = att.internal_dim // att.num_heads
        nf = head_dim // 2
        for lin in (att.q_proj, att.k_proj, att.v_proj, att.out_proj):
            _zero(lin)
        for h in range(att.num_heads):
            for j, f in enumerate(free[h * nf : (h + 1) * nf]):
                for row, col in ((h * head_dim + j, f), (h * head_dim + nf + j, half + f)):
                    att.q_proj.weight[row, col] = 1.0
                    att.k_proj.weight[row, col] = 1.0
            att.v_proj.weight[h * head_dim, point_t] = 1.0
            att.out_proj.weight[u, h * head_dim] = 1.0 / att.num_heads

    fa = tr.final_attn_token_to_image  # the IoU token reads the content under the bump
    for lin in (fa.q_proj, fa.k_proj):
        _zero(lin)
    fa.q_proj.weight[0, iou_t] = 1.0
    fa.k_proj.weight[0, u] = 2.0
    only_content = torch.zeros(d)
    only_content[content] = 1.0
    fa.v_proj.weight.mul_(only_content[None])
    fa.v_proj.bias.zero_()
    fa.out_proj.weight.mul_(10.0)
    fa.out_proj.bias.zero_()

    ct1, ct2 = dec.output_upscaling[0], dec.output_upscaling[3]  # pass u on, plus a constant
    for ct in (ct1, ct2):
        ct.weight.zero_()
        ct.bias.zero_()
    ct1.weight[u, 0] = 1.0
    ct1.bias[1] = 10.0
    ct2.weight[0, 0] = 1.0
    ct2.bias[:2] = 3.0
    for mlp in dec.output_hypernetworks_mlps:
        for lin in mlp.layers:
            _zero(lin)
        mlp.layers[-1].bias[0] = 1.0

    predictor = SAM2ImagePredictor(model)
    if calibration_image is None:
        calibration_image = np.full((768, 1024, 3), 128, np.uint8)
    predictor.set_image(calibration_image)
    # the content channels at unit scale on the calibration image (the embedding is linear in them)
    embedding = predictor._features["image_embed"]
    scale = embedding[0, content].std()
    for channels in (content, [u]):
        lateral.weight[channels] /= scale
        embedding[:, channels] /= scale
    h, w = predictor._orig_hw[0]
    _, _, low = predictor.predict(
        np.array([[w / 2, h / 2]]), np.array([1]), multimask_output=True, return_logits=True
    )
    levels = np.sort(low[0].ravel())[::-1]
    constant = float(torch.nn.functional.gelu(torch.tensor(3.0)))
    for i, area in enumerate(areas):  # output 0 is the single-mask output, 1-3 the multimask ones
        last = dec.output_hypernetworks_mlps[i].layers[-1]
        last.bias[0] = slope
        last.bias[1] = -slope * float(levels[int(area * len(levels))]) / constant
    return model


def tiny_sam2(seed: int = 0, calibration_image: np.ndarray | None = None) -> SAM2Base:
    """SAM 2.1 hiera-tiny from the sam2 package's config, randomly initialised from ``seed``, shaped."""
    torch.manual_seed(seed)
    model = build_sam2(TINY_CONFIG, None, device="cpu", mode="eval")
    return shape_sam2(model, calibration_image=calibration_image)


def real_frame(realdata, height: int = 120, width: int = 160) -> np.ndarray:
    """(H, W, 3) uint8 RGB: the real OCID frame resized (area interpolation)."""
    bgr = cv2.imread(str(realdata / OCID_RGB), cv2.IMREAD_COLOR)
    assert bgr is not None, f"cannot read {realdata / OCID_RGB}"
    small = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(cv2.cvtColor(small, cv2.COLOR_BGR2RGB))


def frame_of(rgb: np.ndarray, key: str = "ocid/0") -> Frame:
    h, w = rgb.shape[:2]
    return Frame(key, rgb, None, np.zeros((h, w), np.int32), {}, None)


@pytest.fixture(scope="module")
def model(reproducible_torch) -> SAM2Base:
    return tiny_sam2()


def official(model: SAM2Base, rgb: np.ndarray, **settings) -> list[dict]:
    return SAM2AutomaticMaskGenerator(model, output_mode="binary_mask", **settings).generate(rgb)


def ours(model: SAM2Base, rgb: np.ndarray, **settings):
    return Sam2Segmentator(Sam2Config(None, **settings), model=model).propose(frame_of(rgb))


def assert_same(proposals, anns: list[dict]) -> None:
    """Same masks, in the same order, with the same IoU, stability, point, area and box."""
    assert len(proposals) == len(anns)
    if not anns:
        return
    masks = rle_utils.decode(proposals.rles)
    theirs = np.stack([a["segmentation"] for a in anns])
    equal = (masks == theirs).all(axis=(1, 2))
    assert equal.all(), f"{(~equal).sum()} of {len(anns)} masks differ, first at {np.argmin(equal)}"
    np.testing.assert_array_equal(proposals.scores, np.float32([a["predicted_iou"] for a in anns]))
    np.testing.assert_array_equal(
        proposals.stability, np.float32([a["stability_score"] for a in anns])
    )
    np.testing.assert_array_equal(proposals.points, np.float32([a["point_coords"][0] for a in anns]))
    np.testing.assert_array_equal(rle_utils.area(proposals.rles), [a["area"] for a in anns])
    boxes = np.array([a["bbox"] for a in anns], np.float32)  # XYWH of the inclusive XYXY
    np.testing.assert_array_equal(proposals.boxes[:, :2], boxes[:, :2])


# ------------------------------------------------------------------- agreement
#: name -> (frame height, width), settings, the fewest masks the official generator must keep
CASES = {
    "grid": ((120, 160), dict(points_per_side=6, pred_iou_thresh=0.5, stability_score_thresh=0.95), 20),
    # batches of 10, 10, 10, 6 points; a stricter NMS; both thresholds moved
    "offset-threshold-batch": (
        (97, 131),
        dict(
            points_per_side=6,
            points_per_batch=10,
            pred_iou_thresh=0.49,
            stability_score_thresh=0.9,
            stability_score_offset=0.5,
            mask_threshold=0.5,
            box_nms_thresh=0.5,
        ),
        20,
    ),
    # one mask a point; min_mask_region_area reaches SAM2Transforms (a no-op without the CUDA kernel)
    "single-mask": (
        (150, 100),
        dict(
            points_per_side=6,
            multimask_output=False,
            pred_iou_thresh=0.531,
            stability_score_thresh=0.975,
            min_mask_region_area=20,
        ),
        8,
    ),
    # every output decoded again with its own logits, 10 at a time
    "m2m": (
        (97, 131),
        dict(points_per_side=4, points_per_batch=10, use_m2m=True, pred_iou_thresh=0.3, stability_score_thresh=0.9),
        8,
    ),
    # the full frame and 4 crops (2x2 points each): the crop-edge filter and the NMS between crops
    "crops": (
        (120, 160),
        dict(
            points_per_side=4,
            crop_n_layers=1,
            crop_n_points_downscale_factor=2,
            pred_iou_thresh=0.5,
            stability_score_thresh=0.9,
        ),
        15,
    ),
}


@pytest.fixture(scope="module")
def runs(model, realdata) -> dict:
    """name -> (the official generator's annotations, sgcli's proposals), computed on first use."""
    cache = {}

    def run(name: str):
        if name not in cache:
            shape, settings, _ = CASES[name]
            rgb = real_frame(realdata, *shape)
            cache[name] = official(model, rgb, **settings), ours(model, rgb, **settings)
        return cache[name]

    return run


@pytest.mark.parametrize("name", list(CASES))
def test_same_masks_as_official_generator(runs, name):
    anns, proposals = runs(name)
    (height, width), settings, fewest = CASES[name]
    outputs = (3 if settings.get("multimask_output", True) else 1) * settings["points_per_side"] ** 2
    assert len(anns) >= fewest  # a good number of masks survive: the test compares something
    assert len(anns) < outputs * 0.9 or settings.get("crop_n_layers")  # and filters or NMS dropped some
    assert (proposals.height, proposals.width) == (height, width)
    assert_same(proposals, anns)


def test_crops_add_masks_the_full_frame_does_not_have(runs):
    anns, proposals = runs("crops")
    crops = [tuple(a["crop_box"]) for a in anns]  # XYWH
    full = (0, 0, 160, 120)
    assert len(set(crops)) >= 3 and 0 < crops.count(full) < len(crops)
    h, w = heatmap_shape(120, 160)
    ys, xs = (np.arange(h) + 0.5) * 120 / h, (np.arange(w) + 0.5) * 160 / w  # heatmap pixel centres
    for (x0, y0, cw, ch), heatmap in zip(crops, proposals.heatmaps):
        inside = ((ys >= y0) & (ys <= y0 + ch))[:, None] & ((xs >= x0) & (xs <= x0 + cw))[None, :]
        assert heatmap[inside].max() > 200  # its mask's heatmap, in its crop
        assert heatmap[~inside].max(initial=0) == 0  # and nothing outside the crop


def test_more_than_255_masks_in_a_frame(model, realdata):
    # A dense grid with every filter relaxed: 300 masks in one frame (pycocotools' area overflows
    # past 255 RLEs under numpy 2; the proposals and the candidate filter must not)
    from sgcli.segment.candidate_filter import FilterConfig, filter_candidates

    rgb = real_frame(realdata)
    settings = dict(points_per_side=10, pred_iou_thresh=0.0, stability_score_thresh=0.0, box_nms_thresh=1.0)
    anns = official(model, rgb, **settings)
    proposals = ours(model, rgb, **settings)
    assert len(anns) == 300
    assert_same(proposals, anns)
    np.testing.assert_array_equal(proposals.areas, rle_utils.decode(proposals.rles).sum(axis=(1, 2)))
    result = filter_candidates(proposals, FilterConfig(enabled=False))
    assert len(np.asarray(result.keep)) == 300
    # the settings of the cases above drop masks by each filter on this model
    iou, stability = proposals.scores, proposals.stability
    assert 0 < (iou > 0.5).sum() < 0.9 * len(iou)
    assert 0 < (stability >= 0.95).sum() < 0.9 * len(stability)


def test_nothing_survives(model, realdata):
    rgb = real_frame(realdata)
    settings = dict(points_per_side=1, pred_iou_thresh=0.99)
    assert official(model, rgb, **settings) == []
    proposals = ours(model, rgb, **settings)
    assert len(proposals) == 0
    assert proposals.heatmaps.shape == (0, *heatmap_shape(120, 160))
    assert proposals.points.shape == (0, 2)


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_same_masks_on_a_gpu(model, realdata):
    rgb = real_frame(realdata)
    settings = CASES["grid"][1]
    cuda = model.to("cuda")
    try:
        anns = official(cuda, rgb, **settings)
        proposals = Sam2Segmentator(Sam2Config(None, device="cuda", **settings), model=cuda).propose(frame_of(rgb))
    finally:
        model.to("cpu")
    assert len(anns) >= 20
    assert_same(proposals, anns)


# -------------------------------------------------------------------- heatmaps
def test_heatmaps_follow_the_masks(runs):
    _, proposals = runs("grid")
    h, w = heatmap_shape(120, 160)
    assert proposals.heatmaps.shape == (len(proposals), h, w) and proposals.heatmaps.dtype == np.uint8
    assert proposals.heatmaps.max() > 200 and proposals.heatmaps.min() < 50
    ious = []
    for mask, heat in zip(rle_utils.decode(proposals.rles), proposals.heatmaps):
        small = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        soft = heat >= 128
        ious.append((small & soft).sum() / max(1, (small | soft).sum()))
    assert np.mean(ious) > 0.8


@pytest.mark.parametrize("shape", [(120, 160), (97, 131), (720, 1280)])
def test_full_frame_heatmap_is_the_resized_sigmoid(shape):
    """The heatmap grid samples the low-res logits as F.interpolate resizes them (SAM 2's square input)."""
    low_res = torch.randn(3, 256, 256, generator=torch.Generator().manual_seed(0)) * 4
    geometry = _CropGeometry([0, 0, shape[1], shape[0]], *shape)
    expected = torch.sigmoid(
        torch.nn.functional.interpolate(low_res[:, None], heatmap_shape(*shape), mode="bilinear", align_corners=False)
    )[:, 0]
    got = geometry.heatmaps(low_res).astype(int)
    assert np.abs(got - np.round(expected.numpy() * 255)).max() <= 1


def test_a_crop_heatmap_is_zero_outside_the_crop():
    low_res = torch.full((1, 256, 256), 10.0)  # certain everywhere in the crop
    geometry = _CropGeometry([40, 30, 100, 90], 120, 160)  # heatmap grid 192x256 on a 120x160 frame
    heat = geometry.heatmaps(low_res)[0]
    ys, xs = np.nonzero(heat)
    h, w = heatmap_shape(120, 160)
    assert heat.max() == 255
    assert ys.min() >= 30 * h / 120 - 1 and ys.max() <= 90 * h / 120
    assert xs.min() >= 40 * w / 160 - 1 and xs.max() <= 100 * w / 160


# ----------------------------------------------------------------- the backend
def test_points_per_batch_does_not_change_the_output(model, realdata):
    rgb = real_frame(realdata)
    settings = dict(points_per_side=3, pred_iou_thresh=0.5, stability_score_thresh=0.9)
    a = ours(model, rgb, points_per_batch=64, **settings)
    b = ours(model, rgb, points_per_batch=4, **settings)
    assert len(a) == len(b) >= 5
    assert rle_utils.iou_matrix(a.rles, b.rles).diagonal().min() > 0.99


def test_config_names_the_model_and_the_weights(model, tmp_path, monkeypatch):
    monkeypatch.setattr(sam2_module, "load_sam2", lambda *a, **k: pytest.fail("must not load"))
    in_memory = Sam2Segmentator(Sam2Config(None), model=model).config()
    json.dumps(in_memory)
    assert in_memory["model"] == "sam2.1_hiera_tiny" and in_memory["checkpoint"] is None
    assert len(in_memory["weights_sha256"]) == 12
    checkpoint = tmp_path / "sam2.1_hiera_tiny.pt"
    checkpoint.write_bytes(b"weights" * 100)
    a = Sam2Segmentator(Sam2Config(checkpoint, points_per_batch=16), model=model).config()
    b = Sam2Segmentator(Sam2Config(checkpoint, points_per_batch=64, device="cuda"), model=model).config()
    assert a == b and "device" not in a and "points_per_batch" not in a
    assert a["checkpoint"] == "sam2.1_hiera_tiny.pt" and a["checkpoint_bytes"] == 700
    assert a["checkpoint_sha256"] == hashlib.sha256(b"weights" * 100).hexdigest()[:12]
    # every other setting of the official generator, with its default
    assert {k: a[k] for k in ("points_per_side", "pred_iou_thresh", "stability_score_thresh")} == {
        "points_per_side": 32, "pred_iou_thresh": 0.8, "stability_score_thresh": 0.95,
    }
    assert a["crop_n_layers"] == 0 and a["use_m2m"] is False and a["multimask_output"] is True
    assert a["crop_overlap_ratio"] == 512 / 1500 and a["min_mask_region_area"] == 0
    for setting in (dict(crop_n_layers=1), dict(use_m2m=True), dict(mask_threshold=1.0)):
        assert Sam2Segmentator(Sam2Config(checkpoint, **setting), model=model).config() != a


def test_wrong_image_is_a_data_error(model):
    segmentator = Sam2Segmentator(Sam2Config(None, points_per_side=2), model=model)
    with pytest.raises(DataError, match="scene_1/0: rgb is uint8 of shape \\(120, 160\\)"):
        segmentator.propose(frame_of(np.zeros((120, 160), np.uint8), key="scene_1/0"))


def test_settings_are_checked():
    for settings, expected in [
        (dict(model="vit_h"), "unknown SAM 2 model 'vit_h'; choose sam2.1_hiera_tiny"),
        (dict(points_per_side=0), "--points-per-side \\(0\\)"),
        (dict(stability_score_offset=-1.0), "--stability-score-offset is -1.0"),
        (dict(crop_n_layers=-1), "crop_n_layers \\(-1\\) must be >= 0"),
        (dict(crop_overlap_ratio=1.0), "crop_overlap_ratio \\(1.0\\) must be in \\[0, 1\\)"),
        (dict(points_per_side=1, crop_n_layers=1, crop_n_points_downscale_factor=2), "leaves no point"),
    ]:
        with pytest.raises(ConfigError, match=expected) as info:
            Sam2Config(None, **settings)
        assert "\n" not in str(info.value)


# ----------------------------------------------------------------- checkpoints
def fake_state(width: int, blocks: int, sam21: bool = True) -> dict[str, torch.Tensor]:
    """The tensors checkpoint_model reads, tiny: the trunk's patch embedding and one per block."""
    state = {WIDTH_KEY: torch.zeros(width, 3, 7, 7)}
    state.update({f"image_encoder.trunk.blocks.{i}.norm1.weight": torch.zeros(1) for i in range(blocks)})
    if sam21:
        state["no_obj_embed_spatial"] = torch.zeros(1, 64)
    return state


def one_line_error(excinfo) -> str:
    message = str(excinfo.value)
    assert "\n" not in message
    assert isinstance(excinfo.value, SgcliError)
    return message


@pytest.mark.parametrize("name", list(MODELS))
def test_the_model_is_read_from_the_checkpoint(tmp_path, monkeypatch, name):
    """Each released model is named from its tensors before anything is built."""
    size = name.split("_hiera_")[1]
    width, blocks = {"tiny": (96, 12), "small": (96, 16), "base_plus": (112, 24), "large": (144, 48)}[size]
    path = tmp_path / f"{name}.pt"
    torch.save({"model": fake_state(width, blocks, name.startswith("sam2.1"))}, path)
    assert sam2_module.checkpoint_model(sam2_module.read_state_dict(path), path) == name
    built = []
    monkeypatch.setattr(sam2_module, "build_sam2", lambda config, *a, **k: built.append(config) or pytest.skip())
    other = "sam2.1_hiera_large" if name != "sam2.1_hiera_large" else "sam2_hiera_tiny"
    with pytest.raises(Sam2CheckpointError) as info:
        load_sam2(path, "cpu", other)
    assert one_line_error(info) == (
        f"{path}: a {name} checkpoint, but the model asked for is {other}; "
        f"leave the model out (it is read from the checkpoint) or pass {name}"
    )
    assert built == []


def test_a_released_format_checkpoint_loads_strictly(model, tmp_path):
    path = tmp_path / "sam2.1_hiera_tiny.pt"
    torch.save({"model": model.state_dict()}, path)
    loaded = load_sam2(path, "cpu")
    assert model_name(loaded) == "sam2.1_hiera_tiny"
    theirs = loaded.state_dict()
    assert theirs.keys() == model.state_dict().keys()
    assert all(torch.equal(v, theirs[k]) for k, v in model.state_dict().items())
    segmentator = Sam2Segmentator(Sam2Config(path, model="sam2.1_hiera_tiny", points_per_side=2))
    assert segmentator.config()["checkpoint"] == "sam2.1_hiera_tiny.pt"


def test_missing_checkpoint(tmp_path):
    path = tmp_path / "sam2.1_hiera_tiny.pt"
    with pytest.raises(Sam2CheckpointError) as info:
        load_sam2(path, "cpu")
    message = one_line_error(info)
    assert message.startswith(f"{path}: SAM 2 checkpoint not found; pass --sam-checkpoint PATH")
    with pytest.raises(Sam2CheckpointError, match="no SAM 2 checkpoint given"):
        Sam2Segmentator(Sam2Config(None))
    with pytest.raises(Sam2CheckpointError, match="a directory"):
        load_sam2(tmp_path, "cpu")


@pytest.mark.parametrize(
    "content,expected",
    [
        (b"\x00\x01 definitely not a pickle" * 10, "torch.load failed"),
        ([1, 2, 3], "it holds a list of 3 items"),
        ({"model": {}}, "its 'model' is empty"),
        (fake_state(96, 12), "it holds a dict of 14 items, not \\{'model': state dict\\}"),
        ({"image_encoder.patch_embed.proj.weight": torch.zeros(768, 3, 16, 16)}, "a SAM \\(1\\) state dict"),
        ({"model": {WIDTH_KEY: torch.zeros(96, 3, 7, 7), "step": 3}}, "are not named tensors"),
        ({"model": {"model.weight": torch.zeros(3)}}, f"no {WIDTH_KEY}"),
        ({"model": fake_state(100, 12)}, "its Hiera trunk is 100 wide with 12 blocks, none of tiny"),
    ],
    ids=["random-bytes", "list", "empty", "bare-state-dict", "sam1", "non-tensor", "foreign-keys", "unknown-size"],
)
def test_not_a_checkpoint(tmp_path, content, expected):
    path = tmp_path / "weights.pt"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(content, path)
    with pytest.raises(Sam2CheckpointError, match=expected) as info:
        load_sam2(path, "cpu")
    assert one_line_error(info).startswith(f"{path}: ")


def test_an_incomplete_state_dict_does_not_fit(tmp_path):
    """The right model but not all of it: what is missing, in one line."""
    path = tmp_path / "partial.pt"
    torch.save({"model": {**fake_state(96, 12), "extra.weight": torch.zeros(1)}}, path)
    with pytest.raises(Sam2CheckpointError) as info:
        load_sam2(path, "cpu")
    message = one_line_error(info)
    assert message.startswith(f"{path}: does not fit SAM 2 sam2.1_hiera_tiny (")
    assert "tensors missing" in message and "1 unexpected, e.g. extra.weight" in message
    assert "another shape, e.g. image_encoder.trunk.blocks.0.norm1.weight (1,)" in message


def test_unknown_device():
    with pytest.raises(ConfigError, match="unknown --device 'gpu0'"):
        load_sam2("sam2.1_hiera_tiny.pt", "gpu0")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="finds no CUDA device; pass --device cpu") as info:
            load_sam2("missing.pt", "cuda")
        one_line_error(info)


def test_no_warning_is_left_unhandled(model, realdata):
    """The backend and its proposals with the default postprocessing (min_mask_region_area 0)
    warn about nothing (the sam2 package's own warnings on this torch are silenced)."""
    frame = frame_of(real_frame(realdata))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        segmentator = Sam2Segmentator(Sam2Config(None, points_per_side=1, pred_iou_thresh=0.0), model=model)
        assert len(segmentator.propose(frame)) > 0
