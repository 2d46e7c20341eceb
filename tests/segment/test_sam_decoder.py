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
from sgcli.segment.sam_decoder import decode_prompts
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


@torch.inference_mode()
def check_bits(prompt_encoder, decoder, batch: int, multimask: bool = True, seed: int = 0):
    embedding = image_embedding(prompt_encoder, seed)
    image_pe = prompt_encoder.get_dense_pe()
    sparse, dense = prompts(prompt_encoder, batch, seed)
    low_res, iou_preds = decoder(embedding, image_pe, sparse, dense, multimask)
    every = decode_prompts(decoder, embedding, image_pe, sparse, dense[:1], multimask)
    assert torch.equal(every.iou_preds, iou_preds)
    assert torch.equal(every.rows, torch.arange(batch))
    assert torch.equal(every.low_res, low_res)
    # a threshold that keeps some prompts' masks and not others'
    best = iou_preds.max(dim=1).values
    thresh = float(best.median()) if batch > 1 else float(best[0]) + 1.0
    some = decode_prompts(decoder, embedding, image_pe, sparse, dense[:1], multimask, thresh)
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


def test_single_mask_output_and_two_threads(tiny):
    check_bits(*tiny, 5, multimask=False)
    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        check_bits(*released_size_decoder(tokens=16), 4, seed=1)
    finally:
        torch.set_num_threads(threads)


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
