"""NNFCM, the Nearest Neighbor Future Captioning Model, read top to bottom.

Inputs are what the frozen CAM computes from the before-images: the destination
feature map (C, 14, 14), the CAM's attention map and the placement map at the
same resolution, the target's feature map, and the obstacles' pixel boxes.

1. Tokens. Image tokens: one per cell of [features, attention, placement]
   pooled 2x2 to a 7x7 grid (49 tokens: a 196-token encoder made a step 3x
   slower on 2 CPU cores), linearly projected, with a learned position embedding. Target
   tokens: the target feature map pooled to 4x4. Obstacle tokens: region
   features of each obstacle box (bilinear RoI pooling on the feature map, 2x2)
   with the paper's 7-d box code.
2. CAIE (cross attentional image encoder), N_I layers: image tokens attend to
   the target tokens, then a feed-forward layer, self-attention and a second
   feed-forward layer (the paper's FFN(MHA(FFN(CrossAttn)))), each with a
   residual and LayerNorm; obstacle tokens likewise.
3. CAMD (cross attentional multimodal decoder): a masked transformer over
   [h_img; text], the CAIE's image tokens then the caption (the image prefix
   sees itself, each text position sees the prefix and the text before it),
   gives h_mul; then N_d layers of
   cross-attention to the CAIE output and a feed-forward layer. The input of the
   last feed-forward layer, z_t, is what the NNCM datastore keys on. A linear
   head gives the next-token logits.
4. A symmetric InfoNCE between the pooled CAIE image tokens h_img and the pooled
   text features h_txt (the token embeddings, before they meet the image), with a
   learnable temperature (the authors' code had it fixed at a random number and
   used one direction only).

Loss: 0.9 cross-entropy + 5 InfoNCE, as in the paper.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from torch import nn
from torch.nn import functional as F

from bila_model.models.attention import attend, attend_appending, key_padding, memory_keys
from bila_model.models.captioner import CaptionerConfig, Encoded, StepCache, token_cross_entropy
from bila_model.models.visual_tokens import VisualTokens
from bila_model.vocab import PAD

if TYPE_CHECKING:  # only the type: a shard's methods do the collectives
    from bila_model.distributed import Shard


class CrossBlock(nn.Module):
    """CAIE layer: cross-attention to a context, feed-forward, self-attention, feed-forward (post-LN
    residuals), the paper's h = FFN(MHA(FFN(CrossAttn(h, context))))."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float) -> None:
        super().__init__()
        self.cross = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.self_attn = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ffs = nn.ModuleList(nn.Sequential(nn.Linear(d, ff), nn.GELU(), nn.Dropout(dropout), nn.Linear(ff, d))
                                 for _ in range(2))
        self.norms = nn.ModuleList(nn.LayerNorm(d) for _ in range(4))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, context: torch.Tensor, pad: torch.Tensor | None = None) -> torch.Tensor:
        x = self.norms[0](x + self.drop(self.cross(x, context, context, need_weights=False)[0]))
        x = self.norms[1](x + self.drop(self.ffs[0](x)))
        x = self.norms[2](x + self.drop(self.self_attn(x, x, x, key_padding_mask=key_padding(pad),
                                                        need_weights=False)[0]))
        return self.norms[3](x + self.drop(self.ffs[1](x)))


class DecoderBlock(nn.Module):
    """CAMD layer: cross-attention to the encoder output, then feed-forward; exposes z_t."""

    def __init__(self, d: int, heads: int, ff: int, dropout: float) -> None:
        super().__init__()
        self.cross = nn.MultiheadAttention(d, heads, dropout=dropout, batch_first=True)
        self.ff = nn.Sequential(nn.Linear(d, ff), nn.GELU(), nn.Dropout(dropout), nn.Linear(ff, d))
        self.norms = nn.ModuleList(nn.LayerNorm(d) for _ in range(2))
        self.drop = nn.Dropout(dropout)

    def forward(self, x: torch.Tensor, memory: torch.Tensor, memory_pad: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.norms[0](x + self.drop(self.cross(x, memory, memory, key_padding_mask=key_padding(memory_pad),
                                                   need_weights=False)[0]))
        return self.norms[1](z + self.drop(self.ff(z))), z


class NNFCM(nn.Module):
    def __init__(self, config: CaptionerConfig, image_size: int = 112) -> None:
        super().__init__()
        self.config = config
        d = config.d_model
        self.tokens = VisualTokens(config, image_size)
        self.caie_image = nn.ModuleList(CrossBlock(d, config.heads, config.ff, config.dropout)
                                        for _ in range(config.n_encoder))
        self.caie_obstacle = nn.ModuleList(CrossBlock(d, config.heads, config.ff, config.dropout)
                                           for _ in range(config.n_encoder))
        self.embed = nn.Embedding(config.vocab_size, d, padding_idx=PAD)
        self.text_pos = nn.Parameter(torch.zeros(1, config.max_len, d))
        self.multimodal = nn.TransformerEncoderLayer(d, config.heads, config.ff, config.dropout,
                                                     batch_first=True, activation="gelu")
        self.camd = nn.ModuleList(DecoderBlock(d, config.heads, config.ff, config.dropout)
                                  for _ in range(config.n_decoder))
        self.head = nn.Linear(d, config.vocab_size)
        self.image_vec = nn.Linear(d, d)
        self.text_vec = nn.Linear(d, d)
        self.logit_scale = nn.Parameter(torch.tensor(2.659))  # log(1 / 0.07), learned
        nn.init.normal_(self.text_pos, std=0.02)

    # ---- encoder --------------------------------------------------------------
    def encode(self, inputs: dict[str, torch.Tensor]) -> Encoded:
        """The CAIE over the visual tokens (``inputs`` as `VisualTokens.forward`)."""
        image, target, obstacles, pad = self.tokens(inputs)
        for image_block, obstacle_block in zip(self.caie_image, self.caie_obstacle, strict=True):
            image = image_block(image, target)
            obstacles = obstacle_block(obstacles, target, pad)
        memory = torch.cat([image, obstacles], dim=1)
        memory_pad = torch.cat([torch.zeros(image.shape[:2], dtype=torch.bool, device=image.device), pad], dim=1)
        # h_img, the CAIE's image tokens, is both h_mul's prefix and the image side of the InfoNCE.
        return Encoded(memory, memory_pad, image, image.mean(1))

    # ---- decoder --------------------------------------------------------------
    def text_features(self, tokens: torch.Tensor) -> torch.Tensor:
        """h_txt (B, T, d): the tokens' embeddings and positions, what the masked layer reads."""
        return self.embed(tokens) + self.text_pos[:, :tokens.shape[1]]

    def decode(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (B, T, V) and z_t (B, T, d) for ``tokens`` (B, T)."""
        b, t = tokens.shape
        p = enc.prefix.shape[1]
        x = torch.cat([enc.prefix, self.text_features(tokens)], dim=1)
        mask = torch.zeros(p + t, p + t, dtype=torch.bool, device=tokens.device)
        mask[:p, p:] = True  # the prefix does not see the text
        mask[p:, p:] = torch.triu(torch.ones(t, t, dtype=torch.bool, device=tokens.device), 1)
        pad = torch.cat([torch.zeros(b, p, dtype=torch.bool, device=tokens.device), tokens == PAD], dim=1)
        h_mul = self.multimodal(x, src_mask=mask, src_key_padding_mask=key_padding(pad))[:, p:]
        h, z = h_mul, h_mul
        for block in self.camd:
            h, z = block(h, enc.memory, enc.memory_pad)
        return self.head(h), z

    def decode_step(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (B, V) and z_t (B, d) of the last position of ``tokens`` (B, t): what `decode`
        gives there, computing only that position (the masked layer's earlier outputs do not
        depend on later tokens, and CAMD has no self-attention), so a step costs O(t), not O(t^2)."""
        x = torch.cat([enc.prefix, self.text_features(tokens)], dim=1)
        pad = torch.cat([torch.zeros(tokens.shape[0], enc.prefix.shape[1], dtype=torch.bool, device=tokens.device),
                         tokens == PAD], dim=1)
        layer, last = self.multimodal, x[:, -1:]
        h = layer.norm1(last + layer.self_attn(last, x, x, key_padding_mask=pad, need_weights=False)[0])
        h = layer.norm2(h + layer.linear2(layer.activation(layer.linear1(h))))
        z = h
        for block in self.camd:
            h, z = block(h, enc.memory, enc.memory_pad)
        return self.head(h)[:, 0], z[:, 0]

    def start_decoding(self, enc: Encoded) -> StepCache:
        """The masked layer's keys and values of the image prefix, each CAMD layer's of the memory."""
        fixed = {"memory_mask": ~enc.memory_pad[:, None, None, :]}
        for i, block in enumerate(self.camd):
            fixed[f"k{i}"], fixed[f"v{i}"] = memory_keys(block.cross, enc.memory)
        k, v = memory_keys(self.multimodal.self_attn, enc.prefix)
        return StepCache(fixed, {"k": k, "v": v})

    def decode_next(self, cache: StepCache, token: torch.Tensor, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        """`decode_step` with the prefix's keys and values cached: a step costs O(1) projections, not O(t)."""
        layer = self.multimodal
        x = (self.embed(token) + self.text_pos[0, position])[:, None]
        h = layer.norm1(x + attend_appending(layer.self_attn, x, cache.state, ""))
        h = layer.norm2(h + layer.linear2(layer.activation(layer.linear1(h))))
        z = h
        for i, block in enumerate(self.camd):
            z = block.norms[0](h + attend(block.cross, h, cache.fixed[f"k{i}"], cache.fixed[f"v{i}"],
                                          cache.fixed["memory_mask"]))
            h = block.norms[1](z + block.ff(z))
        return self.head(h)[:, 0], z[:, 0]

    def forward(self, batch: dict[str, torch.Tensor], shard: Shard | None = None) -> dict[str, torch.Tensor]:
        """Teacher-forced loss terms for a batch with ``tokens`` (B, T) starting with <bos>.

        With ``shard`` (several processes), ``batch`` is this rank's rows of a global batch and
        each term is this rank's share of the global batch's (see `bila_model.distributed`).
        """
        enc = self.encode(batch)
        tokens = batch["tokens"]
        logits, _ = self.decode(enc, tokens[:, :-1])
        ce = token_cross_entropy(logits, tokens[:, 1:], shard)
        nce = info_nce(*self.contrast(enc, tokens[:, :-1]), self.logit_scale, shard)
        loss = self.config.lambda_ce * ce + self.config.lambda_nce * nce
        return {"loss": loss, "ce": ce, "nce": nce}

    def contrast(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The image and text vectors (B, d) of the paper's L_NCE(h_img, h_txt). The text side is
        pooled from h_txt, not from h_mul: h_mul's text part sees the image prefix, and an InfoNCE on
        it is solved by copying the prefix (it fell to 0.003 and taught the encoder nothing)."""
        keep = (tokens != PAD).unsqueeze(-1).float()
        text = (self.text_features(tokens) * keep).sum(1) / keep.sum(1)
        return self.image_vec(enc.image_vector), self.text_vec(text)


def info_nce(image: torch.Tensor, text: torch.Tensor, logit_scale: torch.Tensor, shard: Shard | None = None
             ) -> torch.Tensor:
    """Symmetric InfoNCE over the batch: matching image/text pairs on the diagonal.

    With ``shard``, the negatives are the whole global batch's (gathered from every rank,
    gradients included) and the result is this rank's share: its images against every
    text and its texts against every image.
    """
    image = F.normalize(image, dim=-1)
    text = F.normalize(text, dim=-1)
    scale = logit_scale.clamp(max=4.6052).exp()  # temperature >= 0.01
    if shard is None:
        logits = image @ text.T * scale
        labels = torch.arange(len(image), device=image.device)
        return 0.5 * (F.cross_entropy(logits, labels) + F.cross_entropy(logits.T, labels))
    all_image, all_text = shard.gather(image), shard.gather(text)
    labels = torch.arange(shard.start, shard.stop, device=image.device)
    rows = F.cross_entropy(image @ all_text.T * scale, labels, reduction="sum")
    cols = F.cross_entropy(text @ all_image.T * scale, labels, reduction="sum")
    return shard.share(0.5 * (rows + cols), shard.total)
