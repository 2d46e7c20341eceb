"""``decode_prompts``: the bits of segment-anything's ``MaskDecoder``, with less work.

Two decoders: the tiny shaped SAM of ``test_sam`` and a randomly initialised
decoder of Meta's released size (vit_b, vit_l and vit_h share it: width 256,
8 heads, MLP 2048, attention downsampling 2), on 32x32 image tokens (a 512-pixel
input) so that it runs in a second.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from segment_anything.modeling import MaskDecoder, PromptEncoder, TwoWayTransformer

from sgcli.segment.sam import SamConfig, SamSegmentator
from sgcli.segment.sam_decoder import CPU_CHUNK_BYTES, decode_prompts
from tests.segment.test_sam import frame_of, scene, tiny_sam

pytestmark = pytest.mark.usefixtures("one_thread")


def released_size_decoder(tokens: int = 32, seed: int = 0) -> tuple[PromptEncoder, MaskDecoder]:
    """SAM's prompt encoder and mask decoder as ``segment_anything.build_sam`` builds them."""
    torch.manual_seed(seed)
    prompt_encoder = PromptEncoder(
        embed_dim=256,
        image_embedding_size=(tokens, tokens),
        input_image_size=(16 * tokens, 16 * tokens),
        mask_in_chans=16,
    )
    decoder = MaskDecoder(
        num_multimask_outputs=3,
        transformer=TwoWayTransformer(depth=2, embedding_dim=256, mlp_dim=2048, num_heads=8),
        transformer_dim=256,
        iou_head_depth=3,
        iou_head_hidden_dim=256,
    )
    return prompt_encoder.eval(), decoder.eval()


@pytest.fixture(scope="module")
def tiny(one_thread):
    sam = tiny_sam()
    return sam.prompt_encoder, sam.mask_decoder


@pytest.fixture(scope="module")
def released(one_thread):
    return released_size_decoder()


def prompts(prompt_encoder: PromptEncoder, batch: int, seed: int):
    """(B, 2, C) sparse and (B, C, h, w) dense embeddings of B random foreground points."""
    generator = torch.Generator().manual_seed(seed)
    side = prompt_encoder.input_image_size[0]
    points = torch.rand(batch, 1, 2, generator=generator) * side
    labels = torch.ones(batch, 1, dtype=torch.int)
    return prompt_encoder(points=(points, labels), boxes=None, masks=None)


def image_embedding(prompt_encoder: PromptEncoder, seed: int) -> torch.Tensor:
    h, w = prompt_encoder.image_embedding_size
    generator = torch.Generator().manual_seed(seed)
    return torch.randn(1, prompt_encoder.embed_dim, h, w, generator=generator)


def group_bytes(prompt_encoder, prompts_per_group: int) -> int:
    """A ``chunk_bytes`` that makes the transformer's groups ``prompts_per_group`` prompts."""
    h, w = prompt_encoder.image_embedding_size
    return prompts_per_group * 4 * h * w * prompt_encoder.embed_dim


@torch.inference_mode()
def check_bits(prompt_encoder, decoder, batch: int, multimask: bool = True, seed: int = 0, chunk_bytes=None):
    """decode_prompts against the official decoder on all B prompts at once: every
    prompt's masks, those of about half, and of one (``chunk_bytes`` groups the image side)."""
    embedding = image_embedding(prompt_encoder, seed)
    image_pe = prompt_encoder.get_dense_pe()
    sparse, dense = prompts(prompt_encoder, batch, seed)
    low_res, iou_preds = decoder(embedding, image_pe, sparse, dense, multimask)

    def decode(thresh=None):
        return decode_prompts(decoder, embedding, image_pe, sparse, dense[:1], multimask, thresh, chunk_bytes)

    every = decode()
    assert torch.equal(every.iou_preds, iou_preds)
    assert torch.equal(every.rows, torch.arange(batch))
    assert torch.equal(every.low_res, low_res)
    # thresholds that keep some prompts' masks and not others', and one prompt's
    best = iou_preds.max(dim=1).values
    ranked = best.sort(descending=True).values
    thresholds = [float(best.median()), float(ranked[1])] if batch > 1 else [float(best[0]) + 1.0]
    for thresh in thresholds:
        some = decode(thresh)
        expected_rows = torch.nonzero((iou_preds > thresh).any(dim=1)).flatten()
        assert len(expected_rows) < batch
        assert torch.equal(some.iou_preds, iou_preds)
        assert torch.equal(some.rows, expected_rows)
        assert torch.equal(some.low_res, low_res[expected_rows])


@pytest.mark.parametrize("batch", [1, 2, 3, 7, 16, 33])
def test_tiny_sam_decoder_bits(tiny, batch):
    check_bits(*tiny, batch, seed=batch)


@pytest.mark.parametrize("batch", [1, 3, 8, 13])
def test_released_size_decoder_bits(released, batch):
    check_bits(*released, batch, seed=batch)


@pytest.mark.parametrize(("batch", "per_group"), [(13, 2), (13, 3), (8, 4), (9, 5)])
def test_released_size_decoder_bits_in_groups(released, batch, per_group):
    """The image side in groups of 2-5 prompts (upscaling: 2), the token side on all B:
    the official decoder's bits on all B at once."""
    check_bits(*released, batch, seed=batch + per_group, chunk_bytes=group_bytes(released[0], per_group))


@pytest.mark.parametrize("batch", [2, 7, 16])
def test_tiny_sam_decoder_bits_in_groups(tiny, batch):
    check_bits(*tiny, batch, seed=batch, chunk_bytes=group_bytes(tiny[0], 2))


def test_single_mask_output_and_two_threads(tiny):
    check_bits(*tiny, 5, multimask=False)
    check_bits(*tiny, 6, multimask=False, chunk_bytes=group_bytes(tiny[0], 3))
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        released = released_size_decoder(tokens=16)
        check_bits(*released, 4, seed=1)
        check_bits(*released, 11, seed=2, chunk_bytes=group_bytes(released[0], 3))
    finally:
        torch.set_num_threads(threads)


def test_cpu_groups_split_the_image_side_only(released):
    """With the CPU budget the second block's image-side projections see groups of
    prompts (a 32x32-token image is 1 MiB a prompt: 16 a group) and its token-side
    projections all B prompts, and the bits are the official ones."""
    prompt_encoder, decoder = released
    second = decoder.transformer.layers[1]
    image_keys = BatchSizes(second.cross_attn_token_to_image.k_proj)
    token_keys = BatchSizes(second.cross_attn_image_to_token.k_proj)
    try:
        check_bits(prompt_encoder, decoder, 33, seed=3, chunk_bytes=CPU_CHUNK_BYTES)
    finally:
        image_keys.handle.remove()
        token_keys.handle.remove()
    # the official decoder's call first, then decode_prompts' (one per threshold)
    assert image_keys.sizes[:3] == [33, 16, 17]
    assert set(token_keys.sizes) == {33}


def test_rejects_images_and_dense_embeddings_per_prompt(tiny):
    prompt_encoder, decoder = tiny
    sparse, dense = prompts(prompt_encoder, 2, 0)
    embedding = image_embedding(prompt_encoder, 0)
    with pytest.raises(ValueError, match="one dense embedding shared by all prompts"):
        decode_prompts(decoder, embedding, prompt_encoder.get_dense_pe(), sparse, dense)


class BatchSizes:
    """Forward pre-hook recording the batch size each call of a module sees."""

    def __init__(self, module: torch.nn.Module) -> None:
        self.sizes: list[int] = []
        self.handle = module.register_forward_pre_hook(self)

    def __call__(self, module, args):
        self.sizes.append(int(args[0].shape[0]))


def test_generator_shares_the_image_side_and_skips_rejected_masks():
    """Per batch of B prompts: the first block's image-side projections see at most 2 copies
    of the image, and the mask upscaling only the prompts with an output above
    pred_iou_thresh (the official decoder runs both on all B)."""
    sam = tiny_sam()
    first = sam.mask_decoder.transformer.layers[0]
    keys = BatchSizes(first.cross_attn_token_to_image.k_proj)
    image_queries = BatchSizes(first.cross_attn_image_to_token.q_proj)
    upscaling = BatchSizes(sam.mask_decoder.output_upscaling)
    iou_head = BatchSizes(sam.mask_decoder.iou_prediction_head)
    settings = dict(points_per_side=8, points_per_batch=16, pred_iou_thresh=0.3)
    proposals = SamSegmentator(SamConfig(None, **settings), model=sam).propose(frame_of(scene()))
    assert len(proposals) > 0
    assert iou_head.sizes == [16] * 4
    assert keys.sizes == [2] * 4 and image_queries.sizes == [2] * 4
    assert 0 < sum(upscaling.sizes) < 64
    kept_prompts = {tuple(p) for p in np.round(proposals.points, 3)}
    assert len(kept_prompts) <= sum(upscaling.sizes)
