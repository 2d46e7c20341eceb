"""The handcrafted embedder recognises the synthetic classes across scenes."""

from __future__ import annotations

import json
import time

import cv2
import numpy as np
import pytest

from sgcli.errors import ConfigError
from sgcli.fewshot.crops import masked_crops
from sgcli.fewshot.handcrafted import HandcraftedConfig, HandcraftedEmbedder


@pytest.fixture(scope="module")
def instances(tmp_path_factory) -> dict:
    """Masked crops of every ground-truth instance of 8 scenes x 2 frames, 10 classes."""
    from sgcli.datasets.graspnet import GraspNetDataset
    from sgcli.datasets.synth import SynthConfig, generate_synthetic

    root = tmp_path_factory.mktemp("synth_handcrafted") / "graspnet"
    generate_synthetic(
        root, SynthConfig(scenes=8, frames=2, classes=10, width=320, height=240, seed=0)
    )
    dataset = GraspNetDataset(root)
    size = HandcraftedConfig().input_size
    crops, masks, labels, scenes = [], [], [], []
    for ref in dataset.frame_refs():
        frame = dataset.load(ref.key)
        ids = sorted(frame.instance_classes)
        c, m = masked_crops(frame.rgb, np.stack([frame.instances == i for i in ids]), size)
        crops.append(c)
        masks.append(m)
        labels += [frame.instance_classes[i] for i in ids]
        scenes += [ref.scene] * len(ids)
    return {
        "crops": np.concatenate(crops),
        "masks": np.concatenate(masks),
        "labels": np.array(labels),
        "scenes": np.array(scenes),
    }


@pytest.fixture(scope="module")
def embedder() -> HandcraftedEmbedder:
    return HandcraftedEmbedder()


@pytest.fixture(scope="module")
def features(instances, embedder) -> np.ndarray:
    return embedder.embed(instances["crops"], instances["masks"])


def _other_class_similarity(features: np.ndarray, labels: np.ndarray):
    """Per instance: the mean and the max cosine similarity to instances of other classes."""
    sim = features @ features.T
    other = labels[:, None] != labels[None]
    mean = np.array([sim[i][other[i]].mean() for i in range(len(labels))])
    best = np.array([sim[i][other[i]].max() for i in range(len(labels))])
    return mean, best


def test_leave_one_scene_out_nearest_neighbour(instances, features):
    labels, scenes = instances["labels"], instances["scenes"]
    sim = features @ features.T
    sim[scenes[:, None] == scenes[None]] = -np.inf  # neighbours come from the other scenes only
    hits = []
    for i in range(len(labels)):
        if np.any((labels == labels[i]) & (scenes != scenes[i])):
            hits.append(labels[int(np.argmax(sim[i]))] == labels[i])
    accuracy = float(np.mean(hits))
    classes = len(set(labels.tolist()))
    chance = 1.0 / classes
    print(
        f"\nhandcrafted leave-one-scene-out 1-NN accuracy {accuracy:.3f} over {len(hits)} "
        f"instances of {classes} classes (chance {chance:.3f})"
    )
    # Measured 1.000 on this dataset (seed 0) and 0.90-1.00 on seeds 1-7.
    assert len(hits) >= 80
    assert accuracy >= 0.85 and accuracy >= 3 * chance


def test_shape_dtype_and_unit_norm(instances, features, embedder):
    n = len(instances["labels"])
    assert features.shape == (n, embedder.dim) and features.dtype == np.float32
    assert np.all(np.isfinite(features))
    np.testing.assert_allclose(np.linalg.norm(features, axis=1), 1.0, atol=1e-5)
    empty = embedder.embed(instances["crops"][:0], instances["masks"][:0])
    assert empty.shape == (0, embedder.dim) and empty.dtype == np.float32


def test_deterministic_and_independent_of_batching(instances, features):
    crops, masks = instances["crops"], instances["masks"]
    again = HandcraftedEmbedder().embed(crops, masks)
    np.testing.assert_array_equal(again, features)
    one_by_one = np.concatenate(
        [HandcraftedEmbedder().embed(c[None], m[None]) for c, m in zip(crops[:20], masks[:20])]
    )
    np.testing.assert_allclose(one_by_one, features[:20], atol=1e-6)


def test_rotation_invariance(instances, features, embedder):
    crops, masks, labels = instances["crops"], instances["masks"], instances["labels"]
    other_mean, other_max = _other_class_similarity(features, labels)
    rotated = embedder.embed(
        np.ascontiguousarray(np.rot90(crops, 1, axes=(1, 2))),
        np.ascontiguousarray(np.rot90(masks, 1, axes=(1, 2))),
    )
    rot90 = np.sum(features * rotated, axis=1)
    assert rot90.mean() > other_mean.mean() and np.all(rot90 > other_max)
    # An arbitrary angle resamples the pixels: still closer than any other class on average.
    s = embedder.input_size
    matrix = cv2.getRotationMatrix2D(((s - 1) / 2, (s - 1) / 2), 30, 1.0)
    crops30 = np.stack([cv2.warpAffine(c, matrix, (s, s), flags=cv2.INTER_LINEAR) for c in crops])
    masks30 = np.stack(
        [
            cv2.warpAffine(m.astype(np.uint8), matrix, (s, s), flags=cv2.INTER_NEAREST) > 0
            for m in masks
        ]
    )
    rot30 = np.sum(features * embedder.embed(crops30, masks30), axis=1)
    print(
        f"\ncos to the 30-degree rotation {rot30.mean():.3f}, to other classes {other_mean.mean():.3f}"
    )
    assert rot30.mean() > other_mean.mean()
    assert np.mean(rot30 > other_max) >= 0.8


def _hue_shift(crop: np.ndarray, mask: np.ndarray, fraction: float) -> np.ndarray:
    hsv = cv2.cvtColor(crop, cv2.COLOR_RGB2HSV_FULL)
    hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + round(fraction * 256)) % 256).astype(np.uint8)
    out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB_FULL)
    out[~mask] = 0
    return out


def test_tint_changes_less_than_a_class(instances, features, embedder):
    crops, masks, labels = instances["crops"], instances["masks"], instances["labels"]
    other_mean, other_max = _other_class_similarity(features, labels)
    cast = np.clip(crops * np.array([1.1, 1.0, 0.9]), 0, 255).astype(np.uint8)  # 10 % colour cast
    hue = np.stack([_hue_shift(c, m, 0.10) for c, m in zip(crops, masks)])  # 10 % of the hue circle
    for name, tinted in (("cast", cast), ("hue", hue)):
        cos = np.sum(features * embedder.embed(tinted, masks), axis=1)
        print(
            f"\ncos to the 10 % {name} tint {cos.mean():.3f}, to other classes {other_mean.mean():.3f}"
        )
        assert cos.mean() > other_mean.mean() and np.all(cos > other_mean)
    cos = np.sum(features * embedder.embed(cast, masks), axis=1)
    assert np.all(cos > other_max)


def test_empty_mask_and_wrong_input(embedder):
    s = embedder.input_size
    crops = np.zeros((2, s, s, 3), np.uint8)
    crops[:, 10:30, 10:40] = (200, 40, 40)
    masks = np.zeros((2, s, s), bool)
    masks[1, 10:30, 10:40] = True
    feats = embedder.embed(crops, masks)  # row 0: no mask, falls back to the non-black pixels
    np.testing.assert_allclose(np.linalg.norm(feats, axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(feats[0], feats[1], atol=1e-6)
    with pytest.raises(ValueError, match="expected"):
        embedder.embed(np.zeros((1, s + 4, s + 4, 3), np.uint8), np.ones((1, s + 4, s + 4), bool))
    with pytest.raises(ValueError, match="masks"):
        embedder.embed(crops, masks[:1])


def test_config(embedder):
    config = embedder.config()
    json.dumps(config)
    assert config["name"] == "handcrafted" and config["input_size"] == embedder.input_size
    other = HandcraftedEmbedder(HandcraftedConfig(input_size=48, texture_size=24))
    assert other.config() != config and other.input_size == 48
    assert other.dim == embedder.dim  # the feature length does not depend on the crop size
    with pytest.raises(ConfigError, match="multiple of 4"):
        HandcraftedConfig(input_size=50)
    with pytest.raises(ConfigError, match="texture size"):
        HandcraftedConfig(texture_size=24)
    with pytest.raises(ConfigError, match="weights"):
        HandcraftedConfig(w_lbp=-1.0)


def test_throughput(instances, embedder):
    crops = np.concatenate([instances["crops"]] * 10)
    masks = np.concatenate([instances["masks"]] * 10)
    start = time.process_time()
    embedder.embed(crops, masks)
    rate = len(crops) / max(time.process_time() - start, 1e-9)
    print(f"\nhandcrafted: {rate:.0f} crops per CPU second ({embedder.input_size} px)")
    assert rate > 100  # a loose floor: measured about 2000 on one core


def test_darker_exposure_changes_less_than_a_class(instances, features, embedder):
    """Hue x chroma / L* (``saturation``): a crop under 0.55 x the light keeps a mean cosine of 0.970 to
    itself (0.948 with hue x chroma, before issue 13), above its similarity to every other class."""
    crops, masks, labels = instances["crops"], instances["masks"], instances["labels"]
    _, other_max = _other_class_similarity(features, labels)
    darker = np.clip(crops * 0.55, 0, 255).astype(np.uint8)
    cos = np.sum(features * embedder.embed(darker, masks), axis=1)
    print(f"\ncos to the 0.55 x darker copy {cos.mean():.3f}; above every other class {np.mean(cos > other_max):.2f}")
    assert np.all(cos > other_max)
    assert cos.mean() >= 0.96
