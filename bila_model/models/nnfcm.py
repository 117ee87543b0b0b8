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

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Protocol

import torch
from torch import nn
from torch.nn import functional as F

from bila_model.data import CUES, OBSTACLE_TYPES, PAD
from bila_model.models.regions import roi_pool

if TYPE_CHECKING:  # only the type: a shard's methods do the collectives
    from bila_model.distributed import Shard

IMAGE_GRID = 7
"""Image tokens per side."""


@dataclass(frozen=True)
class CaptionerConfig:
    """A captioner's architecture and loss weights (stored in a captioner run's config)."""

    vocab_size: int  # tokens of the training split's vocabulary, specials included
    feature_channels: int = 64  # channels of the frozen CAM's feature maps (`CamConfig.channels`)
    d_model: int = 128  # width of every token and of the kNN keys
    heads: int = 4  # attention heads per layer
    ff: int = 256  # hidden size of each feed-forward block
    n_encoder: int = 2  # CAIE layers (the paper's N_I)
    n_decoder: int = 2  # CAMD layers (the paper's N_d)
    max_len: int = 64  # positions of the text embedding (longest caption, with <bos> / <eos>)
    dropout: float = 0.1
    use_cam: bool = True  # False: the "w/o CAM" ablation, tokens from the images, no CAM at all
    lambda_ce: float = 0.9  # weight of the cross-entropy in the loss (the paper's)
    lambda_nce: float = 5.0  # weight of the symmetric InfoNCE in the loss (the paper's)

    def to_dict(self) -> dict:
        return asdict(self)


def key_padding(pad: torch.Tensor | None) -> torch.Tensor | None:
    """``pad`` as an attention key padding mask, or None for a batch of no rows: torch's attention cannot
    reshape a mask of no rows, and there is nothing to mask (under torchrun a rank's share of a last
    batch may be empty, and it still runs its forward and backward with the others)."""
    return pad if pad is not None and pad.shape[0] else None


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


@dataclass
class Encoded:
    """The encoder's output for a batch: computed once per sample, reused at every decoding step."""

    memory: torch.Tensor
    memory_pad: torch.Tensor
    prefix: torch.Tensor
    image_vector: torch.Tensor

    def repeat(self, n: int) -> Encoded:
        """Each sample ``n`` times (for beam search)."""
        return Encoded(*(t.repeat_interleave(n, dim=0) for t in
                         (self.memory, self.memory_pad, self.prefix, self.image_vector)))


@dataclass
class StepCache:
    """What incremental decoding carries from one step to the next (`CaptionModel.start_decoding`), all
    batch-first: ``fixed`` is per sample (the memory's attention keys and values, computed once), ``state``
    grows or changes with the prefix (its keys and values, an LSTM's state) and follows a beam's reordering."""

    fixed: dict[str, torch.Tensor]
    state: dict[str, torch.Tensor]

    def select(self, rows: torch.Tensor) -> StepCache:
        """Only ``rows`` (indices), e.g. the hypotheses still unfinished."""
        return StepCache({k: v.index_select(0, rows) for k, v in self.fixed.items()},
                         {k: v.index_select(0, rows) for k, v in self.state.items()})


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


CAM_INPUTS = ("features", "attention", "target_map", "touch", "types")
"""The frozen CAM's outputs a captioner reads (`bila_model.data.cam_features`)."""
PIXEL_INPUTS = ("pixels", "target_pixels")
"""What the "w/o CAM" captioner reads instead: the images themselves (uint8)."""
SCENE_INPUTS = ("placement", "boxes", "box_code", "box_mask", "cues")
"""What every captioner reads of the scene: the placement map (14 x 14), the obstacles' pixel boxes,
box codes, mask and geometric cues (`bila_model.data.obstacle_cues`)."""
PATCH = 16
"""Pixels per side of an image patch of the "w/o CAM" captioner (112 / 16 = `IMAGE_GRID`)."""


class VisualTokens(nn.Module):
    """The tokens every captioner is given (step 1 above), shared by NNFCM and the baselines (RFCM, SAT)
    so that all methods get the same inputs (SAT attends to the image and target tokens only).

    With the CAM (``use_cam``): image tokens of [features, attention, placement] pooled to 7x7; target
    tokens of the target feature map pooled to 4x4; obstacle tokens of the region features in each box,
    the map inside it, its box code, its geometric cues and what the CAM's obstacle heads say of it
    (touch probability, catalogue type distribution: identity and, through the catalogue, attributes).

    Without (the "w/o CAM" ablation): no CAM at all, neither its features nor its map nor its
    obstacle heads. The images are cut into patches and embedded linearly (a ViT-style stem trained with
    the captioner): 16 px patches of RGB-D + placement for the 7x7 image tokens, 28 px patches of the
    target's RGB-D for the 4x4 target tokens, and for the obstacles the pixels in their boxes (4x4
    bilinear samples) with the same box codes and cues.
    """

    def __init__(self, config: CaptionerConfig, image_size: int = 112) -> None:
        super().__init__()
        self.use_cam = config.use_cam
        self.image_size = image_size
        c, d = config.feature_channels, config.d_model
        geometry = 7 + len(CUES)
        if self.use_cam:
            self.image_proj = nn.Linear(c + 2, d)
            self.target_proj = nn.Linear(c, d)
            self.obstacle_proj = nn.Linear(c * 4 + 4 + geometry + 1 + len(OBSTACLE_TYPES), d)
        else:
            self.image_proj = nn.Linear(5 * PATCH * PATCH, d)
            self.target_proj = nn.Linear(4 * (image_size // 4) ** 2, d)
            self.obstacle_proj = nn.Linear(5 * 16 + geometry, d)
        self.image_pos = nn.Parameter(torch.zeros(1, IMAGE_GRID * IMAGE_GRID, d))
        nn.init.normal_(self.image_pos, std=0.02)

    def forward(self, inputs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """``inputs``: `SCENE_INPUTS` and either `CAM_INPUTS` or `PIXEL_INPUTS`. Shapes: features and
        target_map (B, C, 14, 14); attention, placement (B, 14, 14); touch (B, K); types (B, K, types);
        pixels (B, 5, 112, 112) and target_pixels (B, 4, 112, 112) uint8; boxes (B, K, 4) pixels;
        box_code (B, K, 7); box_mask (B, K) True where a box exists; cues (B, K, len(CUES)).

        Returns image (B, 49, d), target (B, 16, d), obstacle (B, K, d) tokens and the
        obstacles' padding mask (B, K), True where there is no box.
        """
        boxes = inputs["boxes"]
        geometry = torch.cat([inputs["box_code"], inputs["cues"]], dim=-1)
        if self.use_cam:
            features, attention = inputs["features"], inputs["attention"]
            grid = torch.cat([features, attention[:, None], inputs["placement"][:, None]], dim=1)
            image = F.adaptive_avg_pool2d(grid, IMAGE_GRID).flatten(2).transpose(1, 2)
            target = F.adaptive_avg_pool2d(inputs["target_map"], 4).flatten(2).transpose(1, 2)
            regions = torch.cat([roi_pool(features, boxes, self.image_size),
                                 roi_pool(attention[:, None], boxes, self.image_size),
                                 geometry, inputs["touch"][..., None], inputs["types"]], dim=-1)
        else:
            pixels = inputs["pixels"].float() / 255.0
            image = patches(pixels, PATCH)
            target = patches(inputs["target_pixels"].float() / 255.0, self.image_size // 4)
            regions = torch.cat([roi_pool(pixels, boxes, self.image_size, grid=4), geometry], dim=-1)
        image = self.image_proj(image) + self.image_pos
        target = self.target_proj(target)
        obstacles = self.obstacle_proj(regions)
        # An episode may see no obstacle at all: keep one always-valid slot for attention.
        pad = ~inputs["box_mask"]
        pad[:, 0] = False
        return image, target, obstacles, pad


def patches(images: torch.Tensor, size: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, H/size * W/size, C * size * size): non-overlapping patches, row by row."""
    b, c, h, w = images.shape
    n = (h // size) * (w // size)  # not -1 in the reshape: a batch may have no rows (a rank's empty share)
    return F.unfold(images, size, stride=size).transpose(1, 2).reshape(b, n, c * size * size)


class CaptionModel(Protocol):
    """What training, decoding and evaluation need of a captioner (NNFCM, RFCM, SAT)."""

    config: CaptionerConfig

    def encode(self, inputs: dict[str, torch.Tensor]) -> Encoded:
        """The encoder's output for a batch of `VisualTokens` inputs (and anything else, e.g. ``tokens``)."""
        ...

    def decode(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (B, T, V) and the states the datastore keys on (B, T, d)."""
        ...

    def decode_step(self, enc: Encoded, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Logits (B, V) and datastore states (B, d) of the last position only (for decoding)."""
        ...

    def start_decoding(self, enc: Encoded) -> StepCache:
        """The cache `decode_next` starts from: what every step reuses, computed once."""
        ...

    def decode_next(self, cache: StepCache, token: torch.Tensor, position: int) -> tuple[torch.Tensor, torch.Tensor]:
        """`decode_step`'s logits (B, V) and states (B, d) after appending ``token`` (B,) at text
        ``position`` (<bos> is 0) to the prefix ``cache`` holds, computing that position only (eval mode:
        no dropout); updates ``cache.state``."""
        ...

    def __call__(self, batch: dict[str, torch.Tensor], shard: Shard | None = None) -> dict[str, torch.Tensor]:
        """Teacher-forced loss terms ("loss" and its parts); with ``shard``, this rank's shares."""
        ...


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


def token_cross_entropy(logits: torch.Tensor, gold: torch.Tensor, shard: Shard | None = None) -> torch.Tensor:
    """Mean cross-entropy of logits (B, T, V) against gold next tokens (B, T), padding ignored.

    With ``shard``: this rank's share of the mean over the tokens of the whole global batch.
    """
    logits, gold = logits.reshape(-1, logits.shape[-1]), gold.reshape(-1)
    if shard is None:
        return F.cross_entropy(logits, gold, ignore_index=PAD)
    total = F.cross_entropy(logits, gold, ignore_index=PAD, reduction="sum")
    return shard.share(total, (gold != PAD).sum())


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
