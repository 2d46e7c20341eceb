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

3. **Small groups on a CPU.** The per-prompt tensors are large (4096 x 256
   float32, 4 MiB, per prompt in the transformer; 32 x 256 x 256, 8 MiB, in
   the upscaling), and a batch of 64 makes each intermediate a fresh
   256-512 MiB block: glibc maps blocks above its mmap threshold (at most
   32 MiB) from the kernel on every allocation, and the page faults of
   filling them cost as much CPU time as the arithmetic (2.1 million minor
   faults, half of the decoder's CPU seconds as system time, for 64
   prompts). With ``chunk_bytes`` the image-side operations (those with a
   row per image token: projections of the image tokens, the attention
   cores, the norms, the upscaling) run on groups of prompts whose tensors
   stay near it (16 MiB: 4 prompts in the transformer, 2 in the upscaling),
   blocks the allocator reuses from its heap. The token-side operations
   (a few rows per prompt: the prompt tokens' projections, self-attention,
   MLPs, the IoU and hypernetwork heads) still run on all B prompts at once,
   as the official ones: small products are where a BLAS picks other
   kernels for other row counts (groups of 2-3 prompts there gave other
   bits in the last place). Groups have at least 2 prompts (a batch of one
   takes another layout in the upscaling).

Bit-identity rests on each row of a matrix product not depending on how many
other rows the product has (true of the BLAS and oneDNN kernels torch uses on
CPU here; ``tests/segment/test_sam_decoder.py`` checks it against the
official decoder at several batch sizes, group sizes and thread counts).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import torch
from segment_anything.modeling.mask_decoder import MaskDecoder
from segment_anything.modeling.transformer import Attention, TwoWayTransformer

#: copies of the image the shared projections run on (see the module docstring)
_SHARED_COPIES = 2

#: the size of the per-prompt work's groups on a CPU (see the module docstring, 3.)
CPU_CHUNK_BYTES = 16 * 2**20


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
    chunk_bytes: int | None = None,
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
      chunk_bytes: run the image-side work on groups of prompts whose
        largest tensor is about this size (module docstring, 3.); None (the
        default), and any device but a CPU, run all B prompts at once.
        :data:`CPU_CHUNK_BYTES` is the measured CPU choice.
    """
    if image_embeddings.shape[0] != 1 or dense_prompt_embedding.shape[0] != 1:
        raise ValueError("decode_prompts takes one image and one dense embedding shared by all prompts")
    if not isinstance(decoder.transformer, TwoWayTransformer):
        raise TypeError(f"decode_prompts needs SAM's TwoWayTransformer, not {type(decoder.transformer).__name__}")
    if image_embeddings.device.type != "cpu":
        chunk_bytes = None
    batch = sparse_prompt_embeddings.size(0)
    _, c, h, w = image_embeddings.shape
    # MaskDecoder.predict_masks, up to the transformer
    output_tokens = torch.cat([decoder.iou_token.weight, decoder.mask_tokens.weight], dim=0)
    output_tokens = output_tokens.unsqueeze(0).expand(batch, -1, -1)
    tokens = torch.cat((output_tokens, sparse_prompt_embeddings), dim=1)
    shared = _SharedImage(decoder.transformer, image_embeddings, dense_prompt_embedding, image_pe, batch)
    # the transformer's image-side tensors are (h*w, C) float32 per prompt
    groups = _groups(batch, chunk_bytes, 4 * h * w * c)

    hs, src = _transformer(decoder.transformer, shared, tokens, groups)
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
        empty = src[0].new_zeros((0, iou_pred.shape[1], 4 * h, 4 * w))  # two 2x transposed convolutions
        return DecodedPrompts(iou_pred, rows, empty)
    # one prompt of a larger batch is upscaled twice: torch lays a batch of one out
    # channel-major (a batch of several channel-minor), and the two give other bits
    upscaled_rows = rows.repeat(2) if len(rows) == 1 < batch else rows
    hyper_in_list = [
        decoder.output_hypernetworks_mlps[i](mask_tokens_out[:, i, :])
        for i in range(decoder.num_mask_tokens)
    ]  # for all B prompts, as the official code: (B, C) products, cheap
    hyper_in = torch.stack(hyper_in_list, dim=1)
    if len(rows) < batch:  # else rows is 0..B-1
        hyper_in = hyper_in[upscaled_rows]
    masks = []
    # the upscaling's largest tensor is (C/8, 4h, 4w) float32 per prompt
    for part in _groups(len(upscaled_rows), chunk_bytes, 4 * (c // 8) * 16 * h * w):
        part_src = _rows_of(src, groups, upscaled_rows[part].tolist())
        masks.append(_masks(decoder, part_src, hyper_in[part], h, w)[:, mask_slice])
    low_res = masks[0] if len(masks) == 1 else torch.cat(masks)
    return DecodedPrompts(iou_pred, rows, low_res[: len(rows)])


def _groups(count: int, chunk_bytes: int | None, bytes_per_item: int) -> list[slice]:
    """``count`` items in contiguous groups of about ``chunk_bytes`` each and of at least
    2 items (see the module docstring, 3.); one group without a budget."""
    size = count if chunk_bytes is None else max(2, chunk_bytes // bytes_per_item)
    parts = max(1, count // size)
    bounds = [count * i // parts for i in range(parts + 1)]
    return [slice(bounds[i], bounds[i + 1]) for i in range(parts)]


def _rows_of(src: list[torch.Tensor], groups: list[slice], rows: list[int]) -> torch.Tensor:
    """The image tokens (K, HW, C) of the prompts ``rows`` from the groups' tensors: a
    view where they are consecutive prompts of one group, a copy otherwise."""
    starts = [group.start for group in groups]
    by_row = [(j, row - starts[j]) for row in rows for j in [bisect.bisect_right(starts, row) - 1]]
    (j, first), last = by_row[0], by_row[-1]
    if rows == list(range(rows[0], rows[0] + len(rows))) and last[0] == j:
        return src[j][first : first + len(rows)]
    return torch.stack([src[j][i] for j, i in by_row])


def _masks(decoder: MaskDecoder, src: torch.Tensor, hyper_in: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """``MaskDecoder.predict_masks`` from the transformer on, for the prompts of ``src``."""
    b, _, c = src.shape
    src = src.transpose(1, 2).view(b, c, h, w)
    upscaled_embedding = decoder.output_upscaling(src)
    b, c, h, w = upscaled_embedding.shape
    return (hyper_in @ upscaled_embedding.view(b, c, h * w)).view(b, -1, h, w)


class _SharedImage:
    """The first block's image-side inputs and projections, the same for all prompts.

    The image tokens (image embedding + dense embedding) are built for
    ``copies`` (1 or 2) prompts, as the official code builds them for all B,
    and the first block's image-side projections (token-to-image keys and
    values, image-to-token queries) run on those copies: the official
    tensors' layout, so the same kernels run (one copy would be a view and
    take another path). :meth:`expand` gives them to a group of prompts.
    """

    def __init__(self, transformer: TwoWayTransformer, image_embeddings, dense_prompt_embedding, image_pe, batch):
        copies = min(batch, _SHARED_COPIES)
        src = torch.repeat_interleave(image_embeddings, copies, dim=0)
        src = src + dense_prompt_embedding.expand(copies, -1, -1, -1)
        keys = src.flatten(2).permute(0, 2, 1)
        pe_tokens = image_pe.flatten(2).permute(0, 2, 1)  # (1, HW, C), channel-major as the official
        k = keys + pe_tokens.expand(copies, -1, -1)
        first = transformer.layers[0]
        self.token_to_image_k = first.cross_attn_token_to_image.k_proj(k)
        self.token_to_image_v = first.cross_attn_token_to_image.v_proj(keys)
        self.image_to_token_q = first.cross_attn_image_to_token.q_proj(k)
        # the per-prompt sums read these token-major copies: contiguous reads, the
        # same sums (the official code reads channel-major views)
        self.keys = keys[:1].contiguous()
        self.pe_tokens = pe_tokens.contiguous()

    @staticmethod
    def expand(projection: torch.Tensor, batch: int) -> torch.Tensor:
        """A shared projection for ``batch`` prompts (materialised, as the official
        per-prompt projection is, where that is its number of copies)."""
        if projection.shape[0] == batch:
            return projection
        return projection[:1].expand(batch, -1, -1)


def _transformer(
    transformer: TwoWayTransformer, shared: _SharedImage, point_embedding: torch.Tensor, groups: list[slice]
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """``TwoWayTransformer.forward``: the tokens (B, N, C) of all prompts, and the image
    tokens as one (g, HW, C) tensor per group of prompts."""
    queries = point_embedding
    first, *rest = transformer.layers
    queries, keys = _first_block(first, queries, shared, point_embedding, groups)
    for layer in rest:
        queries, keys = _block(layer, queries, keys, point_embedding, shared.pe_tokens, groups)
    q = queries + point_embedding
    attention = transformer.final_attn_token_to_image
    attn_out = _token_to_image(
        attention,
        attention.q_proj(q),
        (attention.k_proj(group_keys + shared.pe_tokens) for group_keys in keys),  # one group at a time
        (attention.v_proj(group_keys) for group_keys in keys),
        groups,
    )
    queries = queries + attn_out
    queries = transformer.norm_final_attn(queries)
    return queries, keys


def _block(layer, queries, keys, query_pe, key_pe, groups):
    """``TwoWayAttentionBlock.forward``, the image side by groups (``keys``: one tensor
    each), with ``keys + key_pe`` added once (the official block adds it before each
    cross attention; ``keys`` does not change in between, so the sums are the same bits)."""
    queries = _self_attention(layer, queries, query_pe)

    q = queries + query_pe
    to_image, to_token = layer.cross_attn_token_to_image, layer.cross_attn_image_to_token
    q_proj = to_image.q_proj(q)
    image_queries, parts = [], []
    for group, group_keys in zip(groups, keys):
        k = group_keys + key_pe
        parts.append(_attention_core(to_image, q_proj[group], to_image.k_proj(k), to_image.v_proj(group_keys)))
        image_queries.append(to_token.q_proj(k))  # for the image-to-token attention below
    attn_out = to_image.out_proj(torch.cat(parts) if len(parts) > 1 else parts[0])
    queries = _token_mlp(layer, queries, attn_out)

    q = queries + query_pe
    attn_outs = _image_to_token(to_token, image_queries, to_token.k_proj(q), to_token.v_proj(queries), groups)
    keys = list(keys)  # each group's keys replaced as its new ones are made: one batch of them held
    for i, out in enumerate(attn_outs):
        keys[i] = layer.norm4(keys[i] + out)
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


def _first_block(layer, queries, shared: _SharedImage, query_pe, groups):
    """``TwoWayAttentionBlock.forward`` for the first block, whose image side is the same
    for all prompts: its projections come from ``shared``."""
    queries = _self_attention(layer, queries, query_pe)

    q = queries + query_pe
    to_image, to_token = layer.cross_attn_token_to_image, layer.cross_attn_image_to_token
    sizes = [group.stop - group.start for group in groups]
    attn_out = _token_to_image(
        to_image,
        to_image.q_proj(q),
        [shared.expand(shared.token_to_image_k, size) for size in sizes],
        [shared.expand(shared.token_to_image_v, size) for size in sizes],
        groups,
    )
    queries = _token_mlp(layer, queries, attn_out)

    q = queries + query_pe
    image_queries = [shared.expand(shared.image_to_token_q, size) for size in sizes]
    attn_outs = _image_to_token(to_token, image_queries, to_token.k_proj(q), to_token.v_proj(queries), groups)
    # broadcast over the group's prompts
    keys = [layer.norm4(shared.keys + out) for out in attn_outs]
    return queries, keys


def _token_to_image(attention: Attention, q_proj, k_projs, v_projs, groups) -> torch.Tensor:
    """``Attention.forward`` of the prompt tokens on the image tokens: the query (B, N, c)
    and output projections on all prompts, the core on each group's projected keys and
    values (iterables, read one group at a time)."""
    parts = [
        _attention_core(attention, q_proj[group], k, v) for group, k, v in zip(groups, k_projs, v_projs)
    ]
    return attention.out_proj(torch.cat(parts) if len(parts) > 1 else parts[0])


def _image_to_token(attention: Attention, q_projs: list, k_proj, v_proj, groups):
    """``Attention.forward`` of the image tokens on the prompt tokens, yielding one output
    per group (the key and value projections (B, N, c) were made on all prompts); each
    group's projected queries are let go once used."""
    for group in groups:
        q = q_projs.pop(0)
        yield attention.out_proj(_attention_core(attention, q, k_proj[group], v_proj[group]))


def _attention_core(attention: Attention, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """``Attention.forward`` between its input and output projections (q, k, v projected)."""
    q = attention._separate_heads(q, attention.num_heads)
    k = attention._separate_heads(k, attention.num_heads)
    v = attention._separate_heads(v, attention.num_heads)
    _, _, _, c_per_head = q.shape
    attn = q @ k.permute(0, 1, 3, 2)
    attn = attn / math.sqrt(c_per_head)
    attn = torch.softmax(attn, dim=-1)
    out = attn @ v
    return attention._recombine_heads(out)
