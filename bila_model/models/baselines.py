"""The paper's baselines, read top to bottom: SAT and RFCM.

Both are given the same `VisualTokens` as NNFCM (the frozen CAM's features, map and obstacle
heads' outputs, the placement map, the target, the obstacle boxes and cues: every method
is given the same inputs, so that the table compares architectures; SAT, as published,
attends to the image grid and the target tokens only and leaves the obstacle tokens
unread), and neither has the InfoNCE term nor the kNN datastore. They share
NNFCM's interface (`encode` once, `decode` over a prefix, `forward` for the
teacher-forced loss), so one training loop, one decoder and one evaluation
serve all methods.

SAT (Xu et al., "Show, Attend and Tell"): an LSTM whose soft attention reads
the annotation vectors (the 7x7 grid and the target tokens), with the gating
scalar beta = sigmoid(f_beta(h_{t-1})), the deep output layer, initial states
from the mean annotation, and the doubly stochastic regulariser
sum_i (1 - sum_t alpha_ti)^2 (weight 1 against the caption's summed log-likelihood,
as in the paper: divided by the caption's length beside our per-token mean CE; at
full weight against the mean it forced uniform attention and one generic sentence).

RFCM (Kambara et al.'s relational future captioning model): a relational
self-attention encoder over all visual tokens, whose attention logits carry a
learned bias from the pairwise geometry of the tokens' boxes (relative offsets
and sizes, as in the object relation transformer), and a transformer decoder
(masked self-attention, cross-attention, feed-forward).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
from torch import nn
from torch.nn import functional as F

from bila_model.models.attention import attend, attend_appending, key_padding, memory_keys
from bila_model.models.captioner import CaptionerConfig, Encoded, StepCache, token_cross_entropy
from bila_model.models.visual_tokens import IMAGE_GRID, VisualTokens
from bila_model.vocab import PAD

if TYPE_CHECKING:
    from bila_model.distributed import Shard

ATTENTION_REGULARISER = 1.0
"""Weight of SAT's doubly stochastic attention term (Xu et al. use 1)."""


# ---- SAT ----------------------------------------------------------------------------------
class SAT(nn.Module):
    ddp_find_unused_parameters = True
    """SAT reads no obstacle tokens, so their projection (shared `VisualTokens`) never gets a gradient:
    DistributedDataParallel must look for unused parameters (`bila_model.distributed.data_parallel`)."""

    def __init__(self, config: CaptionerConfig, image_size: int = 112) -> None:
        super().__init__()
        self.config = config
        d = config.d_model
        self.tokens = VisualTokens(config, image_size)
        self.embed = nn.Embedding(config.vocab_size, d, padding_idx=PAD)
        self.init_h = nn.Linear(d, d)
        self.init_c = nn.Linear(d, d)
        self.att_annotation = nn.Linear(d, d)
        self.att_hidden = nn.Linear(d, d)
        self.att_score = nn.Linear(d, 1)
        self.gate = nn.Linear(d, 1)
        self.lstm = nn.LSTMCell(2 * d, d)
        self.out_hidden = nn.Linear(d, d)
        self.out_context = nn.Linear(d, d)
        self.drop = nn.Dropout(config.dropout)
        self.head = nn.Linear(d, config.vocab_size)

    def encode(self, inputs: dict[str, torch.Tensor]) -> Encoded:
        """Annotation vectors: the image grid and the target tokens (SAT reads grid features only)."""
        image, target, _, _ = self.tokens(inputs)
        memory = torch.cat([image, target], dim=1)
        pad = torch.zeros(memory.shape[:2], dtype=torch.bool, device=memory.device)
        return Encoded(memory, pad, memory[:, :0], memory.mean(1))

    def run(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Logits (B, T, V), hidden states (B, T, d) and attention weights (B, T, L) over ``tokens``."""
        a = enc.memory
        projected = self.att_annotation(a)
        h, c = torch.tanh(self.init_h(enc.image_vector)), torch.tanh(self.init_c(enc.image_vector))
        words = self.embed(tokens)
        logits, states, alphas = [], [], []
        for t in range(tokens.shape[1]):
            scores = self.att_score(torch.tanh(projected + self.att_hidden(h)[:, None])).squeeze(-1)
            alpha = torch.softmax(scores.masked_fill(enc.memory_pad, -torch.inf), dim=-1)
            context = torch.sigmoid(self.gate(h)) * (alpha[..., None] * a).sum(1)
            h, c = self.lstm(torch.cat([words[:, t], context], dim=-1), (h, c))
            deep = words[:, t] + self.out_hidden(h) + self.out_context(context)
            logits.append(self.head(self.drop(deep)))
            states.append(h)
            alphas.append(alpha)
        return torch.stack(logits, 1), torch.stack(states, 1), torch.stack(alphas, 1)

    def decode(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits, states, _ = self.run(enc, tokens)
        return logits, states

    def decode_step(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The LSTM re-runs over the prefix (the reference `decode_next` is tested against)."""
        logits, states = self.decode(enc, tokens)
        return logits[:, -1], states[:, -1]

    def start_decoding(self, enc: Encoded) -> StepCache:
        """The annotations and their projection (fixed), the LSTM's initial state."""
        v = enc.image_vector
        return StepCache({"memory": enc.memory, "projected": self.att_annotation(enc.memory), "pad": enc.memory_pad},
                         {"h": torch.tanh(self.init_h(v)), "c": torch.tanh(self.init_c(v))})

    def decode_next(self, cache: StepCache, token: torch.Tensor, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        """One step of `run`'s loop from the LSTM state in ``cache`` (``position`` is implicit in it)."""
        h, c, fixed = cache.state["h"], cache.state["c"], cache.fixed
        scores = self.att_score(torch.tanh(fixed["projected"] + self.att_hidden(h)[:, None])).squeeze(-1)
        alpha = torch.softmax(scores.masked_fill(fixed["pad"], -torch.inf), dim=-1)
        context = torch.sigmoid(self.gate(h)) * (alpha[..., None] * fixed["memory"]).sum(1)
        word = self.embed(token)
        h, c = self.lstm(torch.cat([word, context], dim=-1), (h, c))
        cache.state.update(h=h, c=c)
        return self.head(self.drop(word + self.out_hidden(h) + self.out_context(context))), h

    def forward(self, batch: dict[str, torch.Tensor], shard: Shard | None = None) -> dict[str, torch.Tensor]:
        """Teacher-forced loss terms; with ``shard``, this rank's shares (see `bila_model.distributed`)."""
        enc = self.encode(batch)
        tokens = batch["tokens"]
        logits, _, alphas = self.run(enc, tokens[:, :-1])
        ce = token_cross_entropy(logits, tokens[:, 1:], shard)
        valid = (tokens[:, 1:] != PAD).float()[..., None]  # the steps that predict a token, <eos> included
        # Xu et al. add the regulariser to the caption's summed log-likelihood; our CE is a mean over
        # tokens, so the term is divided by the caption's length to keep their balance between the two.
        per_caption = ((1.0 - (alphas * valid).sum(1)) ** 2).sum(-1) / valid.sum((1, 2))
        coverage = per_caption.mean() if shard is None else shard.share(per_caption.sum(), shard.total)
        return {"loss": ce + ATTENTION_REGULARISER * coverage, "ce": ce, "coverage": coverage}


# ---- RFCM ---------------------------------------------------------------------------------
def token_boxes(boxes: torch.Tensor, n_target: int, image_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel boxes (B, L, 4) of [grid cells; target tokens; obstacles] and (B, L) True where a box is known.

    Grid tokens are the cells of the 7x7 grid; the target's tokens live in the
    target's own image, so they have no geometry relative to the scene.
    """
    b = boxes.shape[0]
    cell = image_size / IMAGE_GRID
    ys, xs = torch.meshgrid(torch.arange(IMAGE_GRID), torch.arange(IMAGE_GRID), indexing="ij")
    grid = torch.stack([xs, ys, xs + 1, ys + 1], -1).reshape(-1, 4).to(boxes) * cell
    target = torch.zeros(n_target, 4, dtype=boxes.dtype, device=boxes.device)
    all_boxes = torch.cat([grid.expand(b, -1, -1), target.expand(b, -1, -1), boxes], dim=1)
    known = torch.ones(all_boxes.shape[:2], dtype=torch.bool, device=boxes.device)
    known[:, len(grid):len(grid) + n_target] = False
    return all_boxes, known


def relative_geometry(boxes: torch.Tensor) -> torch.Tensor:
    """(B, L, L, 4): log |dx| / w, log |dy| / h, log w_j / w_i, log h_j / h_i of each box pair."""
    cx, cy = (boxes[..., 0] + boxes[..., 2]) / 2, (boxes[..., 1] + boxes[..., 3]) / 2
    w = (boxes[..., 2] - boxes[..., 0]).clamp(min=1.0)
    h = (boxes[..., 3] - boxes[..., 1]).clamp(min=1.0)
    dx = ((cx[:, None, :] - cx[:, :, None]).abs() / w[:, :, None]).clamp(min=1e-3).log()
    dy = ((cy[:, None, :] - cy[:, :, None]).abs() / h[:, :, None]).clamp(min=1e-3).log()
    dw = (w[:, None, :] / w[:, :, None]).log()
    dh = (h[:, None, :] / h[:, :, None]).log()
    return torch.stack([dx, dy, dw, dh], dim=-1)


class RelationalLayer(nn.Module):
    """Self-attention whose logits add a per-head geometry bias, then a feed-forward (post-LN)."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(d, 3 * d)
        self.out = nn.Linear(d, d)
        self.geometry = nn.Sequential(nn.Linear(4, 32), nn.ReLU(), nn.Linear(32, heads))
        self.ff = nn.Sequential(nn.Linear(d, ff), nn.GELU(), nn.Dropout(dropout), nn.Linear(ff, d))
        self.norms = nn.ModuleList(nn.LayerNorm(d) for _ in range(2))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, geometry: torch.Tensor, known: torch.Tensor, pad: torch.Tensor
                ) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).reshape(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        pair_known = (known[:, :, None] & known[:, None, :])[:, None]
        bias = self.geometry(geometry).permute(0, 3, 1, 2) * pair_known  # (B, heads, L, L)
        bias = bias.masked_fill(pad[:, None, None, :], -torch.inf)
        if b:
            attended = F.scaled_dot_product_attention(q, k, v, attn_mask=bias,
                                                      dropout_p=self.drop.p if self.training else 0.0)
        else:  # no rows (under torchrun, a rank's empty share of a last batch): the same in plain ops,
            # whose backward still reaches the geometry bias (SDPA's leaves it without a gradient then)
            attended = torch.softmax(q @ k.transpose(-2, -1) / math.sqrt(q.shape[-1]) + bias, dim=-1) @ v
        x = self.norms[0](x + self.drop(self.out(attended.transpose(1, 2).reshape(b, n, d))))
        return self.norms[1](x + self.drop(self.ff(x)))


class RFCM(nn.Module):
    def __init__(self, config: CaptionerConfig, image_size: int = 112) -> None:
        super().__init__()
        self.config = config
        self.image_size = image_size
        d = config.d_model
        self.tokens = VisualTokens(config, image_size)
        self.kind = nn.Parameter(torch.zeros(3, d))  # image / target / obstacle token type
        self.encoder = nn.ModuleList(RelationalLayer(d, config.heads, config.ff, config.dropout)
                                     for _ in range(config.n_encoder))
        self.embed = nn.Embedding(config.vocab_size, d, padding_idx=PAD)
        self.text_pos = nn.Parameter(torch.zeros(1, config.max_len, d))
        self.decoder = nn.ModuleList(nn.TransformerDecoderLayer(d, config.heads, config.ff, config.dropout,
                                                                batch_first=True, activation="gelu")
                                     for _ in range(config.n_decoder))
        self.head = nn.Linear(d, config.vocab_size)
        nn.init.normal_(self.kind, std=0.02)
        nn.init.normal_(self.text_pos, std=0.02)

    def encode(self, inputs: dict[str, torch.Tensor]) -> Encoded:
        image, target, obstacles, obstacle_pad = self.tokens(inputs)
        boxes = inputs["boxes"]
        x = torch.cat([image + self.kind[0], target + self.kind[1], obstacles + self.kind[2]], dim=1)
        no_pad = torch.zeros(x.shape[0], image.shape[1] + target.shape[1], dtype=torch.bool, device=x.device)
        pad = torch.cat([no_pad, obstacle_pad], dim=1)
        all_boxes, known = token_boxes(boxes, target.shape[1], self.image_size)
        known = known & ~pad
        geometry = relative_geometry(all_boxes)
        for layer in self.encoder:
            x = layer(x, geometry, known, pad)
        keep = (~pad).unsqueeze(-1).float()
        return Encoded(x, pad, x[:, :0], (x * keep).sum(1) / keep.sum(1))

    def decode(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        t = tokens.shape[1]
        h = self.embed(tokens) + self.text_pos[:, :t]
        causal = torch.triu(torch.ones(t, t, dtype=torch.bool, device=tokens.device), 1)
        for layer in self.decoder:
            h = layer(h, enc.memory, tgt_mask=causal, tgt_key_padding_mask=key_padding(tokens == PAD),
                      memory_key_padding_mask=key_padding(enc.memory_pad))
        return self.head(h), h

    def decode_step(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        logits, states = self.decode(enc, tokens)
        return logits[:, -1], states[:, -1]

    def start_decoding(self, enc: Encoded) -> StepCache:
        """Each decoder layer's cross-attention keys and values of the memory; empty self-attention caches."""
        fixed = {"memory_mask": ~enc.memory_pad[:, None, None, :]}
        state = {}
        for i, layer in enumerate(self.decoder):
            fixed[f"k{i}"], fixed[f"v{i}"] = memory_keys(layer.multihead_attn, enc.memory)
            state[f"{i}k"], state[f"{i}v"] = (fixed[f"k{i}"][:, :, :0],) * 2
        return StepCache(fixed, state)

    def decode_next(self, cache: StepCache, token: torch.Tensor, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        """`decode_step` with each layer's self-attention keys and values of the prefix cached."""
        h = (self.embed(token) + self.text_pos[0, position])[:, None]
        for i, layer in enumerate(self.decoder):  # post-LN, as nn.TransformerDecoderLayer
            h = layer.norm1(h + attend_appending(layer.self_attn, h, cache.state, str(i)))
            h = layer.norm2(h + attend(layer.multihead_attn, h, cache.fixed[f"k{i}"], cache.fixed[f"v{i}"],
                                       cache.fixed["memory_mask"]))
            h = layer.norm3(h + layer.linear2(layer.activation(layer.linear1(h))))
        return self.head(h)[:, 0], h[:, 0]

    def forward(self, batch: dict[str, torch.Tensor], shard: Shard | None = None) -> dict[str, torch.Tensor]:
        """Teacher-forced loss terms; with ``shard``, this rank's shares (see `bila_model.distributed`)."""
        enc = self.encode(batch)
        tokens = batch["tokens"]
        logits, _ = self.decode(enc, tokens[:, :-1])
        ce = token_cross_entropy(logits, tokens[:, 1:], shard)
        return {"loss": ce, "ce": ce}
