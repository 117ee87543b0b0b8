"""Attention with keys and values computed once: the helpers of every captioner's incremental decoding.

Decoding a caption runs the decoder once per token. The memory (the encoder's output) is the same at
every step, so its keys and values are projected once (`memory_keys`) and attended to with the layer's
own weights (`attend`); a self-attention appends the newest position's keys and values to those of the
prefix (`attend_appending`). Each gives what the `nn.MultiheadAttention` it reads gives in eval mode.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F


def key_padding(pad: torch.Tensor | None) -> torch.Tensor | None:
    """``pad`` as an attention key padding mask, or None for a batch of no rows: torch's attention cannot
    reshape a mask of no rows, and there is nothing to mask (under torchrun a rank's share of a last
    batch may be empty, and it still runs its forward and backward with the others)."""
    return pad if pad is not None and pad.shape[0] else None


def split_heads(x: torch.Tensor, heads: int) -> torch.Tensor:
    """(B, T, h * e) -> (B, h, T, e), the layout of `F.scaled_dot_product_attention`."""
    b, t, _ = x.shape
    return x.view(b, t, heads, -1).transpose(1, 2)


def memory_keys(attn: nn.MultiheadAttention, memory: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``attn``'s keys and values of ``memory`` (B, L, d), split into heads: computed once per sample
    instead of at every decoding step."""
    d = memory.shape[-1]
    kv = F.linear(memory, attn.in_proj_weight[d:], attn.in_proj_bias[d:])
    return split_heads(kv[..., :d], attn.num_heads), split_heads(kv[..., d:], attn.num_heads)


def attend(attn: nn.MultiheadAttention, query: torch.Tensor, keys: torch.Tensor, values: torch.Tensor,
           mask: torch.Tensor | None = None) -> torch.Tensor:
    """``attn(query, ...)`` (B, 1, d) in eval mode over keys and values already projected (`memory_keys`);
    ``mask`` (B, 1, 1, L) is True where a key takes part."""
    d = query.shape[-1]
    q = split_heads(F.linear(query, attn.in_proj_weight[:d], attn.in_proj_bias[:d]), attn.num_heads)
    out = F.scaled_dot_product_attention(q, keys, values, attn_mask=mask)
    return attn.out_proj(out.transpose(1, 2).reshape(query.shape))


def attend_appending(attn: nn.MultiheadAttention, x: torch.Tensor, state: dict[str, torch.Tensor], name: str
                     ) -> torch.Tensor:
    """Self-attention of the newest position ``x`` (B, 1, d) over the earlier ones, whose keys and values
    ``state[name + "k"]`` / ``state[name + "v"]`` it extends by its own (unmasked: decoding stops a
    hypothesis at its first <eos> or <pad>, so its prefix holds no padding)."""
    q, k, v = F.linear(x, attn.in_proj_weight, attn.in_proj_bias).chunk(3, dim=-1)
    keys = state[name + "k"] = torch.cat([state[name + "k"], split_heads(k, attn.num_heads)], dim=2)
    values = state[name + "v"] = torch.cat([state[name + "v"], split_heads(v, attn.num_heads)], dim=2)
    out = F.scaled_dot_product_attention(split_heads(q, attn.num_heads), keys, values)
    return attn.out_proj(out.transpose(1, 2).reshape(x.shape))
