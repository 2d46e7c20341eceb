"""SAM's mask decoder for many prompts on one image: shared work once, discarded work skipped.

:func:`decode_prompts` returns, bit for bit, what
``segment_anything.modeling.MaskDecoder.forward`` returns for a batch of B
prompts on one image whose dense prompt embedding is the same for every
prompt (no mask input, as in the automatic generator), with two changes of
where the work goes:

1. **Shared work once.** Before the first two-way attention block changes
   them, the image tokens (image embedding + dense embedding) and their
   positional encoding are the same for all B prompts, so the block's
   image-side projections are too: the token-to-image attention's keys and
   values and the image-to-token attention's queries. Each is three
   (64*64 x 256) x (256 x 128) products per prompt for SAM; they are
   computed for two copies of the image (the official tensors' layout, so
   the same kernels run: one copy would be a view and take another path)
   and expanded to B. Everything that depends on a prompt runs as in the
   official code, in the same order, on tensors of the same shapes and
   layouts, so the logits are the same bits.
2. **Discarded work skipped.** The IoU head reads only the IoU token, so
   every prompt's predicted IoUs are known before the mask branch. With
   ``iou_thresh`` given, the output upscaling (two transposed convolutions,
   a quarter of the decoder's work) and the hypernetwork product run only
   for the prompts with an output whose predicted IoU is above it; the
   automatic generator drops every other mask unseen.

Bit-identity rests on each row of a matrix product not depending on how many
other rows the product has (true of the BLAS and oneDNN kernels torch uses on
CPU here; ``tests/segment/test_sam_decoder.py`` checks it against the
official decoder at several batch sizes and thread counts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from segment_anything.modeling.mask_decoder import MaskDecoder
from segment_anything.modeling.transformer import Attention, TwoWayTransformer

#: copies of the image the shared projections run on (see the module docstring)
_SHARED_COPIES = 2


@dataclass(frozen=True)
class DecodedPrompts:
    """The decoder's outputs for B prompts, masks only where they are wanted."""

    iou_preds: torch.Tensor  # (B, M) predicted IoU of every prompt's M outputs
    rows: torch.Tensor  # (K,) int64, ascending: the prompts whose masks were computed
    low_res: torch.Tensor  # (K, M, L, L) their low-res mask logits


@torch.inference_mode()
def decode_prompts(
    decoder: MaskDecoder,
    image_embeddings: torch.Tensor,
    image_pe: torch.Tensor,
    sparse_prompt_embeddings: torch.Tensor,
    dense_prompt_embedding: torch.Tensor,
    multimask_output: bool = True,
    iou_thresh: float | None = None,
) -> DecodedPrompts:
    """``MaskDecoder.forward`` for B prompts on one image, bit-identical (module docstring).

    Arguments:
      decoder: SAM's mask decoder (``sam.mask_decoder``) with its
        ``TwoWayTransformer``.
      image_embeddings: (1, C, h, w) the image encoder's output.
      image_pe: (1, C, h, w) the dense positional encoding.
      sparse_prompt_embeddings: (B, N, C) the prompts' point/box embeddings.
      dense_prompt_embedding: (1, C, h, w) the dense embedding, the same for
        every prompt (``prompt_encoder(..., masks=None)`` gives B expanded
        copies of it; pass ``dense[:1]``).
      multimask_output: as in ``MaskDecoder.forward``.
      iou_thresh: compute masks only for prompts with an output whose
        predicted IoU is above this; None computes them for every prompt.
    """
    if image_embeddings.shape[0] != 1 or dense_prompt_embedding.shape[0] != 1:
        raise ValueError("decode_prompts takes one image and one dense embedding shared by all prompts")
    if not isinstance(decoder.transformer, TwoWayTransformer):
        raise TypeError(f"decode_prompts needs SAM's TwoWayTransformer, not {type(decoder.transformer).__name__}")
    batch = sparse_prompt_embeddings.size(0)
    # MaskDecoder.predict_masks, up to the transformer
    output_tokens = torch.cat([decoder.iou_token.weight, decoder.mask_tokens.weight], dim=0)
    output_tokens = output_tokens.unsqueeze(0).expand(batch, -1, -1)
    tokens = torch.cat((output_tokens, sparse_prompt_embeddings), dim=1)
    copies = min(batch, _SHARED_COPIES)
    # the image tokens of `copies` prompts, as the official code builds them for all B
    src_shared = torch.repeat_interleave(image_embeddings, copies, dim=0)
    src_shared = src_shared + dense_prompt_embedding.expand(copies, -1, -1, -1)
    _, c, h, w = src_shared.shape

    hs, src = _transformer(decoder.transformer, src_shared, image_pe, tokens)
    iou_token_out = hs[:, 0, :]
    mask_tokens_out = hs[:, 1 : (1 + decoder.num_mask_tokens), :]
    iou_pred = decoder.iou_prediction_head(iou_token_out)
    mask_slice = slice(1, None) if multimask_output else slice(0, 1)
    iou_pred = iou_pred[:, mask_slice]

    if iou_thresh is None:
        rows = torch.arange(batch, device=hs.device)
    else:
        rows = torch.nonzero((iou_pred > iou_thresh).any(dim=1)).flatten()
    if len(rows) == 0:
        low = 4 * h  # two 2x transposed convolutions
        empty = src.new_zeros((0, iou_pred.shape[1], low, 4 * w))
        return DecodedPrompts(iou_pred, rows, empty)
    # one prompt of a larger batch is upscaled twice: torch lays a batch of one out
    # channel-major (a batch of several channel-minor), and the two give other bits
    upscaled_rows = rows.repeat(2) if len(rows) == 1 < batch else rows
    if len(rows) < batch:
        src = src[upscaled_rows]
    # MaskDecoder.predict_masks, from the transformer on, for the kept prompts
    src = src.transpose(1, 2).view(len(upscaled_rows), c, h, w)
    upscaled_embedding = decoder.output_upscaling(src)
    hyper_in_list = [
        decoder.output_hypernetworks_mlps[i](mask_tokens_out[:, i, :])
        for i in range(decoder.num_mask_tokens)
    ]  # for all B prompts, as the official code: (B, C) products, cheap
    hyper_in = torch.stack(hyper_in_list, dim=1)
    if len(rows) < batch:
        hyper_in = hyper_in[upscaled_rows]
    b, c, h, w = upscaled_embedding.shape
    masks = (hyper_in @ upscaled_embedding.view(b, c, h * w)).view(b, -1, h, w)
    return DecodedPrompts(iou_pred, rows, masks[: len(rows), mask_slice, :, :])


def _transformer(
    transformer: TwoWayTransformer,
    image_embedding: torch.Tensor,
    image_pe: torch.Tensor,
    point_embedding: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``TwoWayTransformer.forward`` with the first block's image side computed once.

    ``image_embedding`` holds the image tokens of 1 or 2 identical copies,
    ``image_pe`` (1, C, h, w) is the same for all B prompts of
    ``point_embedding``. Elementwise sums give the same values in any memory
    layout; the positional encoding is added from a token-major copy, which
    makes the per-prompt sums contiguous reads (the official code adds it
    from a channel-major view: a strided read of B x 4096 x 256 values).
    """
    batch = point_embedding.shape[0]
    keys_shared = image_embedding.flatten(2).permute(0, 2, 1)
    pe_tokens = image_pe.flatten(2).permute(0, 2, 1)  # (1, HW, C), channel-major as the official
    # the official layout for the shared projections: the same kernels run on them
    pe_shared = pe_tokens.expand(keys_shared.shape[0], -1, -1)
    pe_batch = pe_tokens.contiguous().expand(batch, -1, -1)
    queries = point_embedding
    first, *rest = transformer.layers
    queries, keys = _first_block(first, queries, keys_shared, point_embedding, pe_shared, batch)
    for layer in rest:
        queries, keys = _block(layer, queries, keys, point_embedding, pe_batch)
    q = queries + point_embedding
    k = keys + pe_batch
    attn_out = transformer.final_attn_token_to_image(q=q, k=k, v=keys)
    queries = queries + attn_out
    queries = transformer.norm_final_attn(queries)
    return queries, keys


def _block(layer, queries, keys, query_pe, key_pe):
    """``TwoWayAttentionBlock.forward``, with ``keys + key_pe`` added once.

    The official block adds it twice, before each cross attention; ``keys``
    does not change in between, so the two sums are the same bits.
    """
    queries = _self_attention(layer, queries, query_pe)

    q = queries + query_pe
    k = keys + key_pe
    attn_out = layer.cross_attn_token_to_image(q=q, k=k, v=keys)
    queries = _token_mlp(layer, queries, attn_out)

    q = queries + query_pe
    attn_out = layer.cross_attn_image_to_token(q=k, k=q, v=queries)
    keys = keys + attn_out
    keys = layer.norm4(keys)
    return queries, keys


def _self_attention(layer, queries, query_pe):
    """The block's first part, on the prompt tokens only: the same ops as the official block."""
    if layer.skip_first_layer_pe:
        queries = layer.self_attn(q=queries, k=queries, v=queries)
    else:
        q = queries + query_pe
        attn_out = layer.self_attn(q=q, k=q, v=queries)
        queries = queries + attn_out
    return layer.norm1(queries)


def _token_mlp(layer, queries, attn_out):
    """The block's middle part: the token-to-image result added, then the MLP (official order)."""
    queries = layer.norm2(queries + attn_out)
    return layer.norm3(queries + layer.mlp(queries))


def _first_block(layer, queries, keys_shared, query_pe, key_pe, batch):
    """``TwoWayAttentionBlock.forward`` for a block whose keys are the same for all prompts.

    ``keys_shared`` and ``key_pe`` are (copies, HW, C), both the same for
    all prompts.
    """
    queries = _self_attention(layer, queries, query_pe)

    q = queries + query_pe
    k_shared = keys_shared + key_pe
    attn_out = _attend(
        layer.cross_attn_token_to_image,
        q=layer.cross_attn_token_to_image.q_proj(q),
        k=_shared_projection(layer.cross_attn_token_to_image.k_proj, k_shared, batch),
        v=_shared_projection(layer.cross_attn_token_to_image.v_proj, keys_shared, batch),
    )
    queries = _token_mlp(layer, queries, attn_out)

    q = queries + query_pe
    attn_out = _attend(
        layer.cross_attn_image_to_token,
        q=_shared_projection(layer.cross_attn_image_to_token.q_proj, k_shared, batch),
        k=layer.cross_attn_image_to_token.k_proj(q),
        v=layer.cross_attn_image_to_token.v_proj(queries),
    )
    # broadcast over the B prompts, from a token-major copy: contiguous reads, same sums
    keys = keys_shared[:1].contiguous() + attn_out
    keys = layer.norm4(keys)
    return queries, keys


def _shared_projection(linear: torch.nn.Linear, x: torch.Tensor, batch: int) -> torch.Tensor:
    """``linear(x)`` of identical copies ``x`` (copies, N, C), as B copies (B, N, C_out).

    Materialised (contiguous), as the official per-prompt projection is, so
    what follows sees the same tensors.
    """
    out = linear(x)
    if out.shape[0] == batch:
        return out
    return out[:1].expand(batch, -1, -1)


def _attend(attention: Attention, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``Attention.forward`` after its input projections (already applied to q, k, v)."""
    q = attention._separate_heads(q, attention.num_heads)
    k = attention._separate_heads(k, attention.num_heads)
    v = attention._separate_heads(v, attention.num_heads)
    _, _, _, c_per_head = q.shape
    attn = q @ k.permute(0, 1, 3, 2)
    attn = attn / math.sqrt(c_per_head)
    attn = torch.softmax(attn, dim=-1)
    out = attn @ v
    out = attention._recombine_heads(out)
    return attention.out_proj(out)
