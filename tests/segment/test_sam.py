"""The ``sam`` backend: mask for mask what segment-anything's own generator returns.

The model is a tiny SAM built from ``segment_anything.modeling`` (a 256-pixel
square input: the official transforms, predictor and generator take any
``img_size``, it need not be 1024). Random weights alone give image-wide
noise that NMS collapses to a mask or two, so :func:`shape_sam` sets a few
weights by hand: each point prompt then yields three nested blobs around it,
the predicted IoU depends on the image under the blob, and the usual filters
(IoU, stability, NMS) each drop some masks, as they do with real SAM weights.
"""

from __future__ import annotations

import hashlib
import json
from functools import partial
from types import SimpleNamespace

import cv2
import numpy as np
import pytest
import torch
from segment_anything import SamAutomaticMaskGenerator, SamPredictor
from segment_anything.modeling import (
    ImageEncoderViT,
    MaskDecoder,
    PromptEncoder,
    Sam,
    TwoWayTransformer,
)

from sgcli.errors import ConfigError, DataError, SgcliError
from sgcli.segment import sam as sam_module
from sgcli.segment.sam import (
    WIDTH_KEY,
    SamCheckpointError,
    SamConfig,
    SamSegmentator,
    _Geometry,
    load_sam,
    resolve_device,
)
from sgcli.structures import rle as rle_utils
from sgcli.structures.frame import Frame
from sgcli.structures.proposals import heatmap_shape

DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


# --------------------------------------------------------------------- the model
def _zero(linear: torch.nn.Module) -> None:
    linear.weight.zero_()
    if linear.bias is not None:
        linear.bias.zero_()


@torch.no_grad()
def shape_sam(
    sam: Sam,
    areas: tuple[float, float, float] = (0.025, 0.06, 0.15),
    slope: float = 200.0,
    sharp: float = 1.0,
    calibration_image: np.ndarray | None = None,
) -> Sam:
    """Set weights of a randomly initialised SAM so point prompts give blobs around the point.

    How: SAM's prompt encoder embeds a point by random Fourier features of its
    position, and ``PE(x) . PE(p)`` falls off with ``|x - p|``. The decoder's
    first image-to-token attention is set to compare each pixel's positional
    encoding with the point token's, so every pixel gets the attention weight
    of the point (a bump around it) in one channel ``u``; the upscaling passes
    ``u`` through and the three multimask hypernetworks threshold it at three
    levels (mask areas ``areas`` of the image around its centre, calibrated
    on ``calibration_image`` or a grey image), with logit slope ``slope``. The IoU token
    attends to the image under the bump, through the random IoU head. Works
    for any decoder width, head count and attention downsampling (the test
    model and a full-size vit_b).
    """
    dec, pe_enc, tr = sam.mask_decoder, sam.prompt_encoder, sam.mask_decoder.transformer
    d = dec.transformer_dim
    half = d // 2  # PE channels: sin of half frequencies, then their cos
    tags = [0, 1, 2, 3, half, half + 1, half + 2, half + 3]  # token identities
    content = [4, 5, 6, 7, half + 4, half + 5, half + 6, half + 7]  # image content
    free = list(range(8, half))  # frequencies left to the position kernel
    iou_t, mask_t, point_t, pad_t, u = tags[0], tags[1:5], tags[5], tags[6], tags[7]
    eye, big = torch.eye(d), 20.0

    dec.iou_token.weight.copy_(big * eye[iou_t][None])
    dec.mask_tokens.weight.copy_(big * eye[mask_t])
    for emb in pe_enc.point_embeddings:
        emb.weight.zero_()
    pe_enc.point_embeddings[1].weight.copy_(big * eye[point_t][None])
    pe_enc.not_a_point_embed.weight.copy_(big * eye[pad_t][None])
    pe_enc.no_mask_embed.weight.zero_()
    neck = sam.image_encoder.neck[-1]  # image embedding: a constant, content, a little in u
    neck.weight.zero_()
    neck.bias.zero_()
    neck.weight[content] = 1.0
    neck.weight[u] = 0.3
    neck.bias[pad_t] = 4.0

    for i, layer in enumerate(tr.layers):
        for att in (
            layer.self_attn,
            layer.cross_attn_token_to_image,
            layer.cross_attn_image_to_token,
        ):
            _zero(att.out_proj)
        _zero(layer.mlp.lin2)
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
                    att.q_proj.weight[row, col] = sharp
                    att.k_proj.weight[row, col] = 1.0
            att.v_proj.weight[h * head_dim, point_t] = 1.0
            att.out_proj.weight[u, h * head_dim] = 1.0 / att.num_heads

    fa = tr.final_attn_token_to_image  # the IoU token reads the content under the bump
    for lin in (fa.q_proj, fa.k_proj):
        _zero(lin)
    fa.q_proj.weight[0, iou_t] = 1.0
    fa.k_proj.weight[0, u] = 2.0
    only_content = torch.zeros(d, device=fa.v_proj.weight.device)
    only_content[content] = 1.0
    fa.v_proj.weight.mul_(only_content[None])
    fa.v_proj.bias.zero_()
    fa.out_proj.weight.mul_(10.0)
    fa.out_proj.bias.zero_()
    dec.iou_prediction_head.layers[-1].bias.add_(0.3)  # predicted IoU mostly in (0, 0.4)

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

    predictor = SamPredictor(sam)
    if calibration_image is None:
        size = sam.image_encoder.img_size
        calibration_image = np.full((size * 3 // 4, size, 3), 128, np.uint8)
    predictor.set_image(calibration_image)
    h, w = predictor.original_size
    _, _, low = predictor.predict(
        np.array([[w / 2, h / 2]]), np.array([1]), multimask_output=True, return_logits=True
    )
    levels = np.sort(low[0].ravel())[::-1]
    constant = float(torch.nn.functional.gelu(torch.tensor(3.0)))
    for i, area in enumerate(areas):
        last = dec.output_hypernetworks_mlps[i + 1].layers[-1]
        last.bias[0] = slope
        last.bias[1] = -slope * float(levels[int(area * len(levels))]) / constant
    return sam


def tiny_sam(
    img_size: int = 256,
    dim: int = 128,
    seed: int = 0,
    *,
    encoder_dim: int = 32,
    encoder_depth: int = 2,
    mlp_ratio: float = 2.0,
    global_attn_indexes: tuple[int, ...] = (1,),
    mask_in_chans: int = 16,
) -> Sam:
    """A small SAM (2-block ViT encoder, 2-layer decoder of width ``dim``), seeded, shaped.

    ``encoder_dim=768`` gives an encoder of vit_b's width, so its checkpoint reads as vit_b."""
    torch.manual_seed(seed)
    grid = img_size // 16
    sam = Sam(
        image_encoder=ImageEncoderViT(
            img_size=img_size,
            patch_size=16,
            embed_dim=encoder_dim,
            depth=encoder_depth,
            num_heads=2,
            mlp_ratio=mlp_ratio,
            out_chans=dim,
            qkv_bias=True,
            norm_layer=partial(torch.nn.LayerNorm, eps=1e-6),
            use_rel_pos=True,
            window_size=4,
            global_attn_indexes=global_attn_indexes,
        ),
        prompt_encoder=PromptEncoder(
            embed_dim=dim,
            image_embedding_size=(grid, grid),
            input_image_size=(img_size, img_size),
            mask_in_chans=mask_in_chans,
        ),
        mask_decoder=MaskDecoder(
            num_multimask_outputs=3,
            transformer=TwoWayTransformer(
                depth=2, embedding_dim=dim, mlp_dim=32, num_heads=1, attention_downsample_rate=1
            ),
            transformer_dim=dim,
            iou_head_depth=3,
            iou_head_hidden_dim=32,
        ),
    ).eval()
    return shape_sam(sam)


def scene(height: int = 120, width: int = 160, seed: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 RGB: a table colour, a few coloured shapes, mild noise."""
    rng = np.random.default_rng(seed)
    image = np.empty((height, width, 3), np.uint8)
    image[:] = (90, 110, 80)
    yy, xx = np.mgrid[:height, :width]
    image[height // 6 : height // 2, width // 5 : width // 2] = (200, 30, 30)
    disc = (yy - 2 * height // 3) ** 2 + (xx - 2 * width // 3) ** 2 < (min(height, width) // 6) ** 2
    image[disc] = (30, 40, 210)
    image[: height // 4, 3 * width // 4 :] = (240, 230, 20)  # touches the top right corner
    noise = rng.integers(-10, 11, image.shape)
    return np.clip(image.astype(int) + noise, 0, 255).astype(np.uint8)


def frame_of(rgb: np.ndarray, key: str = "synthetic/0") -> Frame:
    h, w = rgb.shape[:2]
    return Frame(key, rgb, None, np.zeros((h, w), np.int32), {}, None)


pytestmark = pytest.mark.usefixtures("reproducible_torch")


@pytest.fixture(scope="module")
def sam(reproducible_torch) -> Sam:
    return tiny_sam()


def official(sam: Sam, rgb: np.ndarray, **settings) -> list[dict]:
    kwargs = {k: v for k, v in settings.items() if k != "mask_threshold"}
    return SamAutomaticMaskGenerator(sam, output_mode="binary_mask", **kwargs).generate(rgb)


def assert_same(proposals, anns: list[dict]) -> None:
    """Same masks, in the same order, with the same IoU, stability and point."""
    assert len(proposals) == len(anns)
    if not anns:
        return
    ours = rle_utils.decode(proposals.rles)
    theirs = np.stack([a["segmentation"] for a in anns])
    equal = (ours == theirs).all(axis=(1, 2))
    assert equal.all(), f"{(~equal).sum()} of {len(anns)} masks differ, first at {np.argmin(equal)}"
    np.testing.assert_allclose(proposals.scores, [a["predicted_iou"] for a in anns], atol=1e-5)
    np.testing.assert_allclose(
        proposals.stability, [a["stability_score"] for a in anns], atol=1e-5, equal_nan=True
    )
    np.testing.assert_allclose(proposals.points, [a["point_coords"][0] for a in anns], atol=1e-4)
    boxes = np.array([a["bbox"] for a in anns], np.float32)  # XYWH of the inclusive XYXY
    np.testing.assert_array_equal(rle_utils.area(proposals.rles), [a["area"] for a in anns])
    np.testing.assert_allclose(proposals.boxes[:, :2], boxes[:, :2])


def touches_edge(masks: np.ndarray) -> np.ndarray:
    """(N,) bool: the mask has a pixel on the image border."""
    return masks[:, 0].any(1) | masks[:, -1].any(1) | masks[:, :, 0].any(1) | masks[:, :, -1].any(1)


# ------------------------------------------------------------------- agreement
SETTINGS = {
    "default-offset": dict(points_per_side=8, pred_iou_thresh=0.15, stability_score_thresh=0.9),
    "nms-0.5": dict(
        points_per_side=8, pred_iou_thresh=0.1, stability_score_thresh=0.8, box_nms_thresh=0.5
    ),
    "offset-0.5": dict(
        points_per_side=10,
        pred_iou_thresh=0.2,
        stability_score_thresh=0.95,
        stability_score_offset=0.5,
        points_per_batch=24,  # batches of 24, 24, ..., 4 points
    ),
    "no-filters": dict(
        points_per_side=8, pred_iou_thresh=0.0, stability_score_thresh=0.0, box_nms_thresh=0.9
    ),
}
SHAPES = {"portrait": (150, 100), "odd": (97, 131)}


def check_against_official(sam, settings: dict, shape: tuple[int, int]) -> None:
    rgb = scene(*shape)
    anns = official(sam, rgb, **settings)
    proposals = SamSegmentator(SamConfig(None, **settings), model=sam).propose(frame_of(rgb))
    assert len(anns) >= 20  # a good number of masks survive: the test compares something
    assert len(anns) < 3 * settings["points_per_side"] ** 2  # and NMS or a filter dropped some
    assert_same(proposals, anns)
    edge = touches_edge(rle_utils.decode(proposals.rles))
    assert edge.any() and not edge.all()


@pytest.mark.parametrize("settings", SETTINGS.values(), ids=SETTINGS.keys())
def test_same_masks_as_official_generator(sam, settings):
    check_against_official(sam, settings, (120, 160))


@pytest.mark.parametrize("shape", SHAPES.values(), ids=SHAPES.keys())
def test_same_masks_as_official_generator_other_shapes(sam, shape):
    """Padding at the bottom of SAM's square input, on the right, and sizes that do not divide."""
    check_against_official(sam, SETTINGS["default-offset"], shape)


def test_filters_and_nms_each_drop_masks(sam):
    """The settings above exercise every filter: each one removes masks here."""
    rgb = scene()
    base = dict(points_per_side=8, pred_iou_thresh=0.0, stability_score_thresh=0.0)
    every = official(sam, rgb, box_nms_thresh=1.0, **base)
    assert len(every) == 3 * 64
    iou = np.array([a["predicted_iou"] for a in every])
    stability = np.array([a["stability_score"] for a in every])
    assert 0 < (iou > 0.15).sum() < len(every) * 0.9
    assert 0 < (stability >= 0.9).sum() < len(every) * 0.9
    assert np.isnan(stability).any()  # empty masks: 0/0, kept when the filter is off
    assert len(official(sam, rgb, **base)) < len(every) * 0.9  # NMS at 0.7


@pytest.mark.parametrize("device", DEVICES)
def test_same_masks_on_device_and_with_mask_threshold(sam, device, monkeypatch):
    """A non-zero mask threshold (the official code reads it from the model) and every device."""
    model = sam.to(device)
    monkeypatch.setattr(model, "mask_threshold", 20.0)
    settings = dict(points_per_side=8, pred_iou_thresh=0.12, stability_score_thresh=0.85)
    rgb = scene()
    try:
        anns = official(model, rgb, **settings)
        config = SamConfig(None, mask_threshold=20.0, device=device, **settings)
        proposals = SamSegmentator(config, model=model).propose(frame_of(rgb))
    finally:
        sam.to("cpu")
    assert len(anns) >= 20
    assert_same(proposals, anns)


def test_nothing_survives(sam):
    rgb = scene()
    settings = dict(points_per_side=8, pred_iou_thresh=0.99)
    assert official(sam, rgb, **settings) == []
    proposals = SamSegmentator(SamConfig(None, **settings), model=sam).propose(frame_of(rgb))
    assert len(proposals) == 0
    assert proposals.heatmaps.shape == (0, *heatmap_shape(120, 160))
    assert proposals.points.shape == (0, 2)


@pytest.mark.parametrize(
    "height,width",
    [(480, 640), (720, 1280), (640, 480), (1000, 999), (97, 131), (1024, 1024), (5, 1000)],
)
def test_upscaling_is_bit_identical_to_postprocess_masks(height, width):
    """The cropped first upsampling equals Sam.postprocess_masks exactly (SAM's 1024/256)."""
    generator = torch.Generator().manual_seed(height * width)
    low_res = torch.randn(4, 256, 256, generator=generator) * 10
    fake_sam = SimpleNamespace(image_encoder=SimpleNamespace(img_size=1024))
    input_h, input_w = (
        int(height * 1024 / max(height, width) + 0.5),
        int(width * 1024 / max(height, width) + 0.5),
    )
    geometry = _Geometry(height, width, input_h, input_w, 1024, 256, heatmap_shape(height, width))
    assert geometry.support[0] <= 256 and geometry.support[1] <= 256
    expected = Sam.postprocess_masks(fake_sam, low_res[None], (input_h, input_w), (height, width))
    assert torch.equal(geometry.upscale(low_res), expected[0])


# -------------------------------------------------------------------- heatmaps
@pytest.mark.parametrize("shape", [(120, 160), (150, 100)])
def test_heatmaps_follow_the_masks(sam, shape):
    rgb = scene(*shape)
    settings = dict(points_per_side=8, pred_iou_thresh=0.15, stability_score_thresh=0.9)
    proposals = SamSegmentator(SamConfig(None, **settings), model=sam).propose(frame_of(rgb))
    h, w = heatmap_shape(*shape)
    assert max(h, w) == 256
    assert proposals.heatmaps.shape == (len(proposals), h, w)
    assert proposals.heatmaps.dtype == np.uint8
    assert proposals.heatmaps.max() > 200 and proposals.heatmaps.min() < 50
    ious = []
    for mask, heat in zip(rle_utils.decode(proposals.rles), proposals.heatmaps):
        small = cv2.resize(mask.astype(np.uint8), (w, h), interpolation=cv2.INTER_NEAREST) > 0
        soft = heat >= 128
        ious.append((small & soft).sum() / max(1, (small | soft).sum()))
    assert np.mean(ious) > 0.8


# ----------------------------------------------------------------- the backend
def test_the_given_model_is_used(sam, monkeypatch):
    def no_loading(*args, **kwargs):
        raise AssertionError("load_sam must not run when a model is given")

    monkeypatch.setattr(sam_module, "load_sam", no_loading)
    config = SamConfig(None, points_per_side=4, pred_iou_thresh=0.1, stability_score_thresh=0.8)
    segmentator = SamSegmentator(config, model=sam)
    assert segmentator.model is sam
    assert segmentator.predictor.model is sam
    ours = segmentator.propose(frame_of(scene()))
    assert len(ours) > 0
    other = SamSegmentator(config, model=tiny_sam(seed=1))
    theirs = other.propose(frame_of(scene()))
    assert len(theirs) > 0 and not np.array_equal(ours.scores[:1], theirs.scores[:1])
    config = segmentator.config()
    json.dumps(config)
    assert config["checkpoint"] is None
    assert config["weights_sha256"] != other.config()["weights_sha256"]


def test_config_names_the_weights_and_not_device_or_batch(sam, tmp_path):
    checkpoint = tmp_path / "sam_vit_b_01ec64.pth"
    checkpoint.write_bytes(b"weights" * 100)
    a = SamSegmentator(SamConfig(checkpoint, model="vit_b", points_per_batch=16), model=sam)
    b = SamSegmentator(
        SamConfig(checkpoint, model="vit_b", points_per_batch=64, device="cuda"), model=sam
    )
    config = a.config()
    json.dumps(config)
    assert config == b.config()
    assert "device" not in config and "points_per_batch" not in config
    assert config["model"] == "vit_b"
    assert config["checkpoint"] == "sam_vit_b_01ec64.pth"
    assert config["checkpoint_bytes"] == 700
    assert config["checkpoint_sha256"] == hashlib.sha256(b"weights" * 100).hexdigest()[:12]
    assert config["points_per_side"] == 32 and config["pred_iou_thresh"] == 0.88
    c = SamSegmentator(SamConfig(checkpoint, model="vit_b", box_nms_thresh=0.5), model=sam)
    assert c.config() != config


def test_points_per_batch_does_not_change_the_output(sam):
    rgb = frame_of(scene())
    settings = dict(points_per_side=8, pred_iou_thresh=0.15, stability_score_thresh=0.9)
    a = SamSegmentator(SamConfig(None, points_per_batch=64, **settings), model=sam).propose(rgb)
    b = SamSegmentator(SamConfig(None, points_per_batch=7, **settings), model=sam).propose(rgb)
    assert len(a) == len(b)
    assert rle_utils.iou_matrix(a.rles, b.rles).diagonal().min() > 0.99


def test_wrong_image_is_a_data_error(sam):
    segmentator = SamSegmentator(SamConfig(None, points_per_side=4), model=sam)
    with pytest.raises(DataError, match="scene_1/0: rgb is uint8 of shape \\(120, 160\\)"):
        segmentator.propose(frame_of(scene()[..., 0], key="scene_1/0"))


# ----------------------------------------------------------------- checkpoints
def one_line_error(excinfo) -> str:
    message = str(excinfo.value)
    assert "\n" not in message
    assert isinstance(excinfo.value, SgcliError)
    return message


def test_missing_checkpoint(tmp_path):
    path = tmp_path / "sam_vit_h_4b8939.pth"
    with pytest.raises(SamCheckpointError) as excinfo:
        load_sam("vit_h", path, "cpu")
    message = one_line_error(excinfo)
    assert message.startswith(f"{path}: SAM checkpoint not found")
    assert "--sam-checkpoint PATH" in message and "sam_vit_h_4b8939.pth" in message
    with pytest.raises(SamCheckpointError, match="SAM checkpoint not found"):
        SamSegmentator(SamConfig(path))
    with pytest.raises(SamCheckpointError, match="no SAM checkpoint given"):
        SamSegmentator(SamConfig(None))
    with pytest.raises(SamCheckpointError, match="a directory"):
        load_sam("vit_h", tmp_path, "cpu")


@pytest.mark.parametrize(
    "content,expected",
    [
        (b"\x00\x01 definitely not a pickle" * 10, "torch.load failed"),
        ([1, 2, 3], "it holds a list of 3 items"),
        ({}, "it holds a dict of 0 items"),
        ({"image_encoder.pos_embed": torch.zeros(2), "step": 3}, "not named tensors"),
        ({"model.weight": torch.zeros(3)}, f"no {WIDTH_KEY}"),
        ({WIDTH_KEY: torch.zeros(100, 3, 16, 16)}, "none of vit_h \\(1280\\)"),
    ],
    ids=["random-bytes", "list", "empty", "non-tensor", "foreign-keys", "unknown-width"],
)
def test_not_a_state_dict(tmp_path, content, expected):
    path = tmp_path / "weights.pth"
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        torch.save(content, path)
    with pytest.raises(SamCheckpointError, match=expected) as excinfo:
        load_sam("vit_h", path, "cpu")
    message = one_line_error(excinfo)
    assert message.startswith(f"{path}: not a SAM state dict") or "none of" in message


def test_another_model_size_is_named_before_building(tmp_path, monkeypatch):
    path = tmp_path / "sam_vit_b_01ec64.pth"
    torch.save({WIDTH_KEY: torch.zeros(768, 3, 16, 16)}, path)

    def no_building(name):
        raise AssertionError("the model must not be built for a checkpoint of another size")

    monkeypatch.setattr(sam_module, "sam_model_registry", {"vit_h": no_building})
    with pytest.raises(SamCheckpointError) as excinfo:
        load_sam("vit_h", path, "cpu")
    assert one_line_error(excinfo) == (
        f"{path}: a vit_b checkpoint, but --sam-model is vit_h; pass --sam-model vit_b"
    )


def test_incomplete_state_dict_does_not_fit(tmp_path):
    """The right size but not all of SAM: the strict load's complaint, in one line."""
    path = tmp_path / "partial.pth"
    torch.save({WIDTH_KEY: torch.zeros(768, 3, 16, 16), "extra.weight": torch.zeros(1)}, path)
    with pytest.raises(SamCheckpointError) as excinfo:
        load_sam("vit_b", path, "cpu")
    message = one_line_error(excinfo)
    assert message.startswith(f"{path}: does not fit SAM vit_b (")
    assert "tensors missing" in message and "1 unexpected, e.g. extra.weight" in message


def test_unknown_model_and_device():
    with pytest.raises(
        ConfigError, match="unknown --sam-model 'vit_x'; choose vit_h, vit_l, vit_b"
    ):
        SamConfig(None, model="vit_x")
    with pytest.raises(ConfigError, match="unknown --sam-model"):
        load_sam("vit_x", "sam.pth", "cpu")
    with pytest.raises(ConfigError, match="unknown --device 'gpu0'"):
        resolve_device("gpu0")
    assert resolve_device("cpu") == torch.device("cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="finds no CUDA device; pass --device cpu") as info:
            load_sam("vit_h", "missing.pth", "cuda")
        one_line_error(info)


def test_more_than_255_masks_in_a_frame(sam):
    # A dense grid with every filter relaxed: hundreds of masks in one frame (pycocotools' area
    # overflows past 255 RLEs under numpy 2; the proposals and the candidate filter must not).
    from sgcli.segment.candidate_filter import FilterConfig, filter_candidates

    settings = dict(points_per_side=24, pred_iou_thresh=0.0, stability_score_thresh=0.0, box_nms_thresh=1.0)
    proposals = SamSegmentator(SamConfig(None, **settings), model=sam).propose(frame_of(scene()))
    assert len(proposals) > 300
    from sgcli.structures import rle

    np.testing.assert_array_equal(proposals.areas, rle.decode(proposals.rles).sum(axis=(1, 2)))
    result = filter_candidates(proposals, FilterConfig(enabled=False))
    assert len(np.asarray(result.keep)) > 0


def test_encoder_autocast_is_named_in_the_config_and_checked(sam):
    settings = dict(points_per_side=4, pred_iou_thresh=0.1, stability_score_thresh=0.8)
    plain = SamSegmentator(SamConfig(None, **settings), model=sam)
    bf16 = SamSegmentator(SamConfig(None, encoder_autocast="bf16", device="cuda", **settings), model=sam)
    assert "encoder_autocast" not in plain.config()  # float32 caches keep their keys
    assert bf16.config()["encoder_autocast"] == "bf16"
    with pytest.raises(ConfigError, match="unknown --sam-encoder-autocast 'fp8'; choose off, bf16, fp16"):
        SamConfig(None, encoder_autocast="fp8")
    # a GPU option: refused for a CPU, in the settings and for a model given on the CPU
    for autocast in ("bf16", "fp16"):
        with pytest.raises(ConfigError, match=f"--sam-encoder-autocast {autocast} is for --device cuda") as info:
            SamConfig(None, encoder_autocast=autocast, device="cpu")
        one_line_error(info)
    with pytest.raises(ConfigError, match="--sam-encoder-autocast bf16 is for --device cuda"):
        bf16.propose(frame_of(scene()))


@pytest.mark.skipif(not torch.cuda.is_available(), reason="encoder autocast runs on a GPU only")
def test_encoder_autocast_on_a_gpu():
    settings = dict(points_per_side=4, pred_iou_thresh=0.1, stability_score_thresh=0.8, device="cuda")
    model = tiny_sam().cuda()
    bf16 = SamSegmentator(SamConfig(None, encoder_autocast="bf16", **settings), model=model)
    proposals = bf16.propose(frame_of(scene()))
    assert len(proposals) > 0 and proposals.scores.dtype == np.float32
