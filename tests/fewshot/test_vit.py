"""The pmf and dino embedders load PMF's and DINO's checkpoint formats into timm ViTs.

Every model is randomly initialised (seeded) and saved in the released
formats; nothing is downloaded.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch
from timm.layers import resample_abs_pos_embed

from sgcli.errors import ConfigError, SgcliError
from sgcli.fewshot.crops import masked_crops
from sgcli.fewshot.vit import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    DinoEmbedder,
    PmfEmbedder,
    VitConfig,
    build_vit,
    detect_arch,
    load_dino_checkpoint,
    load_pmf_checkpoint,
)

ARCH = "vit_small_patch16"


class NotAllowed:
    """A class a weights-only load must refuse to unpickle."""


pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def reference_state() -> dict[str, torch.Tensor]:
    """A seeded random ViT-S/16 at 224 px (197 tokens), weights rounded through fp16."""
    model = _random_vit(ARCH, 224, seed=0)
    # PMF saves fp16: keep the values an fp16 round trip gives, so the reference matches.
    return {k: v.detach().half().float() for k, v in model.state_dict().items()}


def _random_vit(arch: str, size: int, seed: int) -> torch.nn.Module:
    """A seeded random ViT, a CLS token of a realistic scale."""
    torch.manual_seed(seed)
    model = build_vit(arch, size)
    with torch.no_grad():
        torch.nn.init.normal_(model.cls_token, std=0.02)
    assert all(torch.isfinite(v).all() for v in model.state_dict().values())
    return model


def _reference_model(state: dict[str, torch.Tensor], size: int) -> torch.nn.Module:
    """The in-memory reference: pos_embed resampled to the grid the documented way."""
    state = dict(state)
    grid = size // 16
    if state["pos_embed"].shape[1] != 1 + grid * grid:
        state["pos_embed"] = resample_abs_pos_embed(
            state["pos_embed"], [grid, grid], num_prefix_tokens=1, antialias=False
        )
    model = build_vit(ARCH, size)
    model.load_state_dict(state, strict=True)
    return model.eval()


def _reference_features(model: torch.nn.Module, crops: np.ndarray) -> np.ndarray:
    x = torch.from_numpy(crops).permute(0, 3, 1, 2).float() / 255.0
    x = (x - torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)) / torch.tensor(IMAGENET_STD).view(
        1, 3, 1, 1
    )
    with torch.no_grad():
        feats = model(x).numpy()
    return feats / np.linalg.norm(feats, axis=1, keepdims=True)


def _crops(size: int, n: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    crops = rng.integers(0, 256, (n, size, size, 3), dtype=np.uint8)
    masks = np.ones((n, size, size), bool)
    return crops, masks


@pytest.fixture(scope="module")
def files(tmp_path_factory, reference_state) -> dict:
    """The reference ViT saved in PMF's and DINO's formats, plus broken files."""
    root = tmp_path_factory.mktemp("vit")
    out = {}
    half = {k: v.half() for k, v in reference_state.items()}
    pmf_model = {f"backbone.{k}": v for k, v in half.items()}
    pmf_model["scale_cls"] = torch.tensor([12.5], dtype=torch.float16)
    pmf_model["bias"] = torch.tensor([-0.25], dtype=torch.float16)
    out["pmf"] = root / "best.pth"
    torch.save(
        {
            "model": pmf_model,
            "optimizer": {"state": {}, "param_groups": [{"lr": 5e-5, "params": [0, 1, 2]}]},
            "lr_scheduler": {"last_epoch": 3},
            "epoch": 3,
            "args": argparse.Namespace(arch="dino_small_patch16", lr=5e-5, image_size=128),
        },
        out["pmf"],
    )
    out["pmf_ddp"] = root / "best_ddp.pth"
    torch.save({"model": {f"module.{k}": v for k, v in pmf_model.items()}}, out["pmf_ddp"])
    out["dino_plain"] = root / "dino_deitsmall16_pretrain.pth"
    torch.save(dict(reference_state), out["dino_plain"])
    head = {"head.mlp.0.weight": torch.zeros(8, 384), "head.last_layer.weight_g": torch.ones(4, 1)}
    out["dino_full"] = root / "checkpoint.pth"
    # Training checkpoints here hold fp16 copies (the values are fp16-exact) to keep the test fast.
    torch.save(
        {
            "teacher": {**{f"backbone.{k}": v for k, v in half.items()}, **head},
            "student": {  # only a few tensors: enough to show that the teacher is taken
                "module.backbone.cls_token": torch.ones(1, 1, 384),
                **{f"module.{k}": v for k, v in head.items()},
            },
            "optimizer": {"state": {}, "param_groups": []},
            "epoch": 100,
            "args": argparse.Namespace(arch="vit_small", patch_size=16),
            "dino_loss": {"center": torch.zeros(1, 8)},
        },
        out["dino_full"],
    )
    out["dino_full_ddp"] = root / "checkpoint_ddp.pth"
    torch.save(
        {"teacher": {f"module.backbone.{k}": v for k, v in half.items()}},
        out["dino_full_ddp"],
    )
    out["bytes"] = root / "random.pth"
    out["bytes"].write_bytes(np.random.default_rng(0).bytes(4096))
    resnet = {
        "conv1.weight": torch.zeros(64, 3, 7, 7),
        "bn1.weight": torch.ones(64),
        "layer1.0.conv1.weight": torch.zeros(64, 64, 3, 3),
        "fc.weight": torch.zeros(1000, 2048),
    }
    out["resnet"] = root / "resnet50.pth"
    torch.save(resnet, out["resnet"])
    out["pmf_resnet"] = root / "pmf_resnet.pth"
    torch.save({"model": {f"backbone.{k}": v for k, v in resnet.items()}}, out["pmf_resnet"])
    shallow = {k: v for k, v in reference_state.items() if not k.startswith("blocks.11.")}
    out["shallow"] = root / "shallow.pth"
    torch.save(shallow, out["shallow"])
    out["unsafe"] = root / "unsafe.pth"
    torch.save({"model": {}, "extra": NotAllowed()}, out["unsafe"])
    return out


# ---- loading and features -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def ref128(reference_state):
    """Crops at 128 px and the in-memory reference's features of them."""
    crops, masks = _crops(128, n=3)
    return crops, masks, _reference_features(_reference_model(reference_state, 128), crops)


@pytest.fixture(scope="module")
def ref224(reference_state):
    crops, masks = _crops(224, n=2, seed=1)
    return crops, masks, _reference_features(_reference_model(reference_state, 224), crops)


@pytest.fixture(scope="module")
def pmf128(files) -> PmfEmbedder:
    return PmfEmbedder(VitConfig(files["pmf"]))


def test_pmf_format_at_128_matches_the_in_memory_model(pmf128, ref128):
    embedder = pmf128
    assert embedder.input_size == 128 and embedder.arch == ARCH and embedder.dim == 384
    assert embedder.model.pos_embed.shape == (1, 65, 384)  # 14x14 -> 8x8 + CLS
    crops, masks, expected = ref128
    feats = embedder.embed(crops, masks)
    assert feats.shape == (3, 384) and feats.dtype == np.float32
    np.testing.assert_allclose(np.linalg.norm(feats, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(feats, expected, atol=1e-5)
    assert embedder.scale_cls == pytest.approx(12.5) and embedder.bias == pytest.approx(-0.25)
    assert embedder.train_args["image_size"] == 128


def test_pmf_and_dino_at_224_equal_the_unresampled_model(files, ref224):
    crops, masks, expected = ref224
    pmf = PmfEmbedder(VitConfig(files["pmf"], input_size=224))
    np.testing.assert_allclose(pmf.embed(crops, masks), expected, atol=1e-5)
    dino = DinoEmbedder(VitConfig(files["dino_plain"]))  # DINO's default input: 224
    assert dino.input_size == 224 and dino.model.pos_embed.shape == (1, 197, 384)
    np.testing.assert_allclose(dino.embed(crops, masks), expected, atol=1e-5)


def test_batches_give_the_same_features(files, pmf128, ref128):
    crops, masks, expected = ref128
    batched = PmfEmbedder(VitConfig(files["pmf"], batch_size=2))
    np.testing.assert_allclose(batched.embed(crops, masks), expected, atol=1e-5)
    assert batched.config() == pmf128.config()  # batch size and device do not change features
    empty = pmf128.embed(crops[:0], masks[:0])
    assert empty.shape == (0, 384) and empty.dtype == np.float32


def test_load_pmf_checkpoint_returns_backbone_and_extras(files, reference_state):
    state, extras = load_pmf_checkpoint(files["pmf"])
    assert set(state) == set(reference_state)
    assert all(v.dtype == torch.float32 for v in state.values())
    assert state["pos_embed"].shape == (1, 197, 384)
    assert extras["scale_cls"] == pytest.approx(12.5) and extras["bias"] == pytest.approx(-0.25)
    assert extras["args"] == {"arch": "dino_small_patch16", "lr": 5e-5, "image_size": 128}


def test_pmf_checkpoint_of_a_wrapped_model(files, reference_state):
    state, extras = load_pmf_checkpoint(files["pmf_ddp"])  # keys: module.backbone.*
    assert set(state) == set(reference_state) and extras["scale_cls"] == pytest.approx(12.5)
    assert extras["args"] == {}
    with pytest.raises(SgcliError, match="--embedder pmf"):
        load_dino_checkpoint(files["pmf_ddp"])


@pytest.mark.parametrize("name", ["dino_plain", "dino_full", "dino_full_ddp"])
def test_dino_formats_give_the_backbone(files, reference_state, name):
    state = load_dino_checkpoint(files[name])
    assert set(state) == set(reference_state)  # head.* dropped, prefixes stripped, teacher taken
    for k, v in reference_state.items():
        assert torch.equal(state[k], v), k


def test_dino_full_checkpoint_features(files, ref128):
    crops, masks, expected = ref128
    embedder = DinoEmbedder(VitConfig(files["dino_full"], input_size=128))
    np.testing.assert_allclose(embedder.embed(crops, masks), expected, atol=1e-5)


def test_config_is_json_and_names_the_checkpoint(files, pmf128):
    config = pmf128.config()
    json.dumps(config)
    assert config["name"] == "pmf" and config["arch"] == ARCH and config["input_size"] == 128
    assert config["checkpoint"] == "best.pth"
    assert config["checkpoint_bytes"] == files["pmf"].stat().st_size
    assert len(config["checkpoint_sha256"]) == 16
    assert "device" not in config and "batch_size" not in config


def test_in_memory_model(reference_state, ref128):
    model = _reference_model(reference_state, 128)
    embedder = PmfEmbedder(VitConfig(checkpoint=None), model=model)  # type: ignore[arg-type]
    assert embedder.arch == ARCH and embedder.dim == 384 and embedder.scale_cls == 10.0
    crops, masks, expected = ref128
    np.testing.assert_allclose(embedder.embed(crops, masks), expected, atol=1e-5)
    config = embedder.config()
    json.dumps(config)
    assert config["checkpoint"] is None and len(config["weights_sha256"]) == 16


# ---- architecture detection ---------------------------------------------------------------------


def test_vit_s8_detected_and_loaded(tmp_path, reference_state):
    # A ViT-S/8 differs from a ViT-S/16 only in the patch kernel and the number of positions.
    torch.manual_seed(1)
    state = dict(reference_state)
    state["patch_embed.proj.weight"] = 0.02 * torch.randn(384, 3, 8, 8)
    state["pos_embed"] = 0.02 * torch.randn(1, 785, 384)  # 28x28 + CLS at 224 px
    assert set(state) == set(build_vit("vit_small_patch8", 224).state_dict())
    assert detect_arch(state) == "vit_small_patch8"
    path = tmp_path / "dino_deitsmall8_pretrain.pth"
    torch.save({k: v.half() for k, v in state.items()}, path)
    embedder = DinoEmbedder(VitConfig(path, input_size=64))
    assert embedder.arch == "vit_small_patch8" and embedder.model.pos_embed.shape == (1, 65, 384)
    feats = embedder.embed(*_crops(64, n=2))
    assert feats.shape == (2, 384) and np.all(np.isfinite(feats))


@pytest.mark.parametrize("patch", [16, 8])
def test_vit_base_detected_from_shapes(patch):
    grid = 224 // patch
    state = {
        "cls_token": torch.zeros(1, 1, 768),
        "pos_embed": torch.zeros(1, 1 + grid * grid, 768),
        "patch_embed.proj.weight": torch.zeros(768, 3, patch, patch),
        **{f"blocks.{i}.norm1.weight": torch.zeros(768) for i in range(12)},
    }
    assert detect_arch(state) == f"vit_base_patch{patch}"


def test_arch_mismatch_is_refused(files):
    with pytest.raises(SgcliError, match="vit_base_patch16"):
        PmfEmbedder(VitConfig(files["pmf"], arch="vit_base_patch16"))
    with pytest.raises(ConfigError, match="--arch"):
        PmfEmbedder(VitConfig(files["pmf"], arch="vit_huge"))
    with pytest.raises(ConfigError, match="multiple"):
        PmfEmbedder(VitConfig(files["pmf"], input_size=100))


# ---- user errors --------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [PmfEmbedder, DinoEmbedder])
def test_missing_file(tmp_path, cls):
    path = tmp_path / "nope.pth"
    with pytest.raises(SgcliError, match="checkpoint not found; pass --checkpoint") as err:
        cls(VitConfig(path))
    assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("cls", [PmfEmbedder, DinoEmbedder])
@pytest.mark.parametrize("name", ["bytes", "unsafe"])
def test_unloadable_file(files, cls, name):
    with pytest.raises(SgcliError, match="not a loadable PyTorch checkpoint") as err:
        cls(VitConfig(files[name]))
    assert str(files[name]) in str(err.value) and "\n" not in str(err.value)
    if name == "unsafe":  # the refused class is named, and no code of the file ran
        assert "NotAllowed" in str(err.value) and "weights-only" in str(err.value)


@pytest.mark.parametrize(
    "cls, name",
    [(DinoEmbedder, "resnet"), (PmfEmbedder, "pmf_resnet"), (DinoEmbedder, "shallow")],
)
def test_not_a_vit(files, cls, name):
    with pytest.raises(SgcliError, match="not a ViT-S/B checkpoint") as err:
        cls(VitConfig(files[name]))
    assert str(files[name]) in str(err.value) and "\n" not in str(err.value)


def test_pmf_file_given_to_dino(files):
    with pytest.raises(SgcliError, match="--embedder pmf") as err:
        DinoEmbedder(VitConfig(files["pmf"]))
    assert str(files["pmf"]) in str(err.value)


@pytest.mark.parametrize("name", ["dino_plain", "dino_full", "resnet"])
def test_non_pmf_file_given_to_pmf(files, name):
    with pytest.raises(SgcliError, match="not a PMF checkpoint.*--embedder dino") as err:
        PmfEmbedder(VitConfig(files[name]))
    assert str(files[name]) in str(err.value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is present")
def test_cuda_without_cuda(files):
    with pytest.raises(ConfigError, match="--device cuda"):
        PmfEmbedder(VitConfig(files["pmf"], device="cuda"))


def test_bad_device_and_batch(files):
    with pytest.raises(ConfigError, match="--device"):
        PmfEmbedder(VitConfig(files["pmf"], device="gpu0"))
    with pytest.raises(ConfigError, match="--batch-size"):
        PmfEmbedder(VitConfig(files["pmf"], batch_size=0))


# ---- the 5-shot prototype (PMF's ProtoNet: mean of raw features, normalised after) -------------


def _raw_reference(model: torch.nn.Module, crops: np.ndarray) -> np.ndarray:
    x = torch.from_numpy(crops).permute(0, 3, 1, 2).float() / 255.0
    x = (x - torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1)) / torch.tensor(IMAGENET_STD).view(1, 3, 1, 1)
    with torch.no_grad():
        return model(x).numpy()


def test_raw_features_are_the_backbone_output(pmf128, reference_state):
    crops, masks = _crops(128, n=3)
    expected = _raw_reference(_reference_model(reference_state, 128), crops)
    raw = pmf128.embed_raw(crops, masks)
    np.testing.assert_allclose(raw, expected, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(pmf128.embed(crops, masks), expected / np.linalg.norm(expected, axis=1, keepdims=True), atol=1e-5)


def test_five_shot_prototype_averages_raw_features(files, tmp_path):
    """Score's caches and the robot pipeline both give PMF's prototype, not a mean of unit vectors."""
    from sgcli.fewshot.ranking import prototype
    from sgcli.pipeline import Pipeline
    from sgcli.store.embeddings import EmbeddingStore, EmbeddingWriter
    from sgcli.structures.supports import SupportPicture

    # Five supports whose raw norms differ (a dark, a mid-grey, a noisy... picture): the two means differ.
    rng = np.random.default_rng(3)
    pictures = [np.full((96, 96, 3), v, np.uint8) for v in (10, 90, 200)]
    pictures += [rng.integers(0, 256, (96, 96, 3), dtype=np.uint8) for _ in range(2)]
    mask = np.zeros((96, 96), bool)
    mask[16:80, 20:76] = True
    # A trained ViT's final LayerNorm has its own gain and bias, so raw norms vary by picture; the
    # random one's identity LayerNorm would make every norm sqrt(384).
    checkpoint = torch.load(files["pmf"], weights_only=False)
    gen = torch.Generator().manual_seed(0)
    for name in ("backbone.norm.weight", "backbone.norm.bias"):
        checkpoint["model"][name] = (torch.randn(384, generator=gen) * 0.5 + (name.endswith("weight"))).half()
    trained = tmp_path / "trained-norm.pth"
    torch.save(checkpoint, trained)
    pipeline = Pipeline(embedder="pmf", embedder_options={"checkpoint": trained})
    raw = np.stack(
        [
            pipeline.embedder.embed_raw(*masked_crops(p, mask[None], pipeline.embedder.input_size, pipeline.crop_config))[0]
            for p in pictures
        ]
    )
    norms = np.linalg.norm(raw, axis=1)
    pmf = raw.mean(0) / np.linalg.norm(raw.mean(0))
    unit_mean = (raw / norms[:, None]).mean(0)
    unit_mean /= np.linalg.norm(unit_mean)
    assert norms.max() / norms.min() > 1.05 and np.abs(pmf - unit_mean).max() > 1e-3  # the test can tell them apart

    got = pipeline.prototype([SupportPicture(p, mask) for p in pictures])
    np.testing.assert_allclose(got, pmf, atol=1e-5)

    # The support cache keeps unit feature + norm, so a prototype from it is PMF's too (float16 units).
    writer = EmbeddingWriter(tmp_path / "e.h5", tmp_path / "s.h5", "d", "pmf", raw.shape[1], {"a": 1}, {"a": 1})
    writer.append_candidates("f", raw[:1] / norms[:1, None])
    writer.append_supports("f", list(range(5)), raw)
    writer.finish()
    store = EmbeddingStore(tmp_path / "e.h5", tmp_path / "s.h5")
    cached = prototype(np.stack([store.support("f", i) for i in range(5)]))
    assert np.abs(cached - pmf).max() < np.abs(pmf - unit_mean).max() / 5
    np.testing.assert_allclose(cached, pmf, atol=5e-4)
