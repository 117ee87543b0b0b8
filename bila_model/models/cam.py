"""The collision attention model (CAM): a PonNet-style attention branch network, and what it says of
each obstacle. Read top to bottom:

* `Encoder`: a small CNN from scratch (no downloadable weights here) over the
  destination RGB-D plus the placement map -> a 14x14 feature map; a second one
  over the target's RGB-D -> a vector;
* attention branch: features conditioned on the target -> a 14x14 attention map
  (sigmoid) and its own collision logit (from the attention branch's features);
* obstacle heads (``mode="supervised"``): for every obstacle box, its region of the attended
  features, the attention inside it, its box code and its geometric cues (how much of the
  planned placement falls on its visible pixels, in and near its box, how much of the image it
  covers, how far behind the placement it stands; `bila_model.inputs.CUES`) -> will it be touched,
  and which catalogue type it is;
* perception branch: features * (1 + attention) -> collision logit, reading in the supervised
  mode also the strongest evidence of any obstacle (the obstacle heads' hidden features, max-pooled).

Two modes (`CamConfig.mode`):

* ``"paper"``: PonNet's attention branch network as published. Both collision logits are
  trained with binary cross-entropy on every episode, safe and colliding; nothing asks the
  map to localise anything (measured: 0.93x its image mean on the touched objects).
* ``"supervised"`` (the default): privileged supervision from the simulator, beyond the paper.
  The map is trained towards the touched obstacles' pixels (binary cross-entropy per cell
  against the share of the cell they cover, `bila_model.inputs.cam_targets`), and the obstacle
  heads towards which obstacles are touched and what they are.

The map is an explicit input of the captioner; the frozen encoder's features, and in the
supervised mode the obstacle heads' outputs, are what the captioners' tokens are made of.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn
from torch.nn import functional as F

from bila_model.inputs import CUES, IMAGE_SIZE, OBSTACLE_TYPES
from bila_model.models.regions import roi_pool
from bila_sim.errors import ConfigError

if TYPE_CHECKING:
    from bila_model.distributed import Shard

CAM_MODES = ("supervised", "paper")
CAM_INPUTS = ("features", "attention", "target_map", "touch", "types")
"""What a captioner reads of the frozen CAM (`CollisionAttentionModel.captioner_inputs`), the one list of
them: the captioners' tokens (`bila_model.models.visual_tokens.VisualTokens`) and the cached features
(`bila_model.features.cam_features`) both name them by it."""


@dataclass(frozen=True)
class CamConfig:
    """The collision attention model's size and mode (stored in a CAM run's config)."""

    channels: int = 64  # channels of the destination feature map the captioners read (C of C x 14 x 14)
    target_dim: int = 64  # size of the target close-up's pooled feature vector
    dropout: float = 0.1  # dropout before the collision heads
    mode: str = "supervised"  # "supervised": map and obstacle heads trained on what is touched; "paper": PonNet's
    map_weight: float = 1.0  # weight of the map's loss (supervised mode)
    obstacle_weight: float = 1.0  # weight of the obstacle heads' losses (supervised mode)

    def __post_init__(self) -> None:
        if self.mode not in CAM_MODES:
            raise ConfigError(f"unknown CAM mode {self.mode!r}; valid modes are: {', '.join(CAM_MODES)}")

    @property
    def supervised(self) -> bool:
        return self.mode == "supervised"

    def to_dict(self) -> dict:
        return asdict(self)


def conv_block(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True))


class Encoder(nn.Module):
    """A 112 px image (``cin`` channels) -> a (C, 14, 14) feature map (three stride-2 stages).

    Narrow early stages (16, 24, 32, 48 channels): on 2 CPU cores a training step
    of batch 16 costs about 0.1 s, so 30 epochs over 6300 episodes fit in 20 minutes.
    """

    def __init__(self, cin: int, channels: int) -> None:
        super().__init__()
        self.net = nn.Sequential(
            conv_block(cin, 16, 2), conv_block(16, 24, 1),
            conv_block(24, 32, 2), conv_block(32, 48, 1),
            conv_block(48, channels, 2), conv_block(channels, channels, 1),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


@dataclass
class CamOutput:
    features: torch.Tensor  # (B, C, 14, 14) destination features, what the captioners' image tokens read
    target: torch.Tensor  # (B, target_dim) the target's pooled vector
    target_map: torch.Tensor  # (B, C, 14, 14) the target's feature map
    attention: torch.Tensor  # (B, 14, 14) the map, in [0, 1]
    map_logit: torch.Tensor  # (B, 14, 14) its logits
    attention_logit: torch.Tensor  # (B,) the attention branch's collision logit
    logit: torch.Tensor  # (B,) the perception branch's collision logit: the CAM's prediction
    touch_logit: torch.Tensor  # (B, K) will this obstacle be touched (zeros in the paper mode)
    type_logit: torch.Tensor  # (B, K, types) which catalogue obstacle it is (zeros in the paper mode)


class CollisionAttentionModel(nn.Module):
    def __init__(self, config: CamConfig = CamConfig()) -> None:
        super().__init__()
        self.config = config
        c, td = config.channels, config.target_dim
        self.scene = Encoder(5, c)           # RGB-D + placement map
        self.target_encoder = Encoder(4, c)  # the target's RGB-D
        self.target_proj = nn.Linear(c, td)
        self.attention_trunk = nn.Sequential(conv_block(c + td, c, 1), conv_block(c, c, 1))
        self.attention_map = nn.Conv2d(c, 1, 1)
        self.attention_head = nn.Linear(c, 1)
        self.perception = nn.Sequential(conv_block(c, c, 1), conv_block(c, c, 2))
        obstacle_dim = 128 if config.supervised else 0  # the collision head reads the obstacle heads' evidence
        self.head = nn.Sequential(nn.Dropout(config.dropout), nn.Linear(c + td + obstacle_dim, 64),
                                  nn.ReLU(inplace=True), nn.Linear(64, 1))
        if config.supervised:
            self.obstacle = nn.Sequential(nn.Linear(4 * c + 4 + 7 + len(CUES) + td, 128), nn.ReLU(inplace=True),
                                          nn.Dropout(config.dropout), nn.Linear(128, obstacle_dim),
                                          nn.ReLU(inplace=True))
            self.touch_head = nn.Linear(obstacle_dim, 1)
            self.type_head = nn.Linear(obstacle_dim, len(OBSTACLE_TYPES))

    def forward(self, batch: dict[str, torch.Tensor]) -> CamOutput:
        """``batch``: the float images ``rgbd`` (B, 4, 112, 112), ``placement`` (B, 1, 112, 112) and
        ``target`` (B, 4, 112, 112), and the obstacles' ``boxes`` (B, K, 4) pixels, ``box_code``
        (B, K, 7) and ``cues`` (B, K, len(CUES)) (`bila_model.inputs.image_tensors`)."""
        features = self.scene(torch.cat([batch["rgbd"], batch["placement"]], dim=1))
        target_map = self.target_encoder(batch["target"])
        t = self.target_proj(target_map.mean(dim=(2, 3)))
        tiled = t[:, :, None, None].expand(-1, -1, *features.shape[2:])
        a = self.attention_trunk(torch.cat([features, tiled], dim=1))
        map_logit = self.attention_map(a)[:, 0]
        attention = torch.sigmoid(map_logit)
        attention_logit = self.attention_head(a.mean(dim=(2, 3))).squeeze(1)
        attended = features * (1.0 + attention[:, None])
        p = self.perception(attended).mean(dim=(2, 3))
        boxes = batch["boxes"]
        b, k = boxes.shape[:2]
        if self.config.supervised:
            h = self.obstacle(torch.cat([
                roi_pool(attended, boxes, IMAGE_SIZE), roi_pool(attention[:, None], boxes, IMAGE_SIZE),
                batch["box_code"], batch["cues"], t[:, None].expand(-1, k, -1)], dim=-1))
            touch_logit, type_logit = self.touch_head(h)[..., 0], self.type_head(h)
            # the strongest evidence of any visible obstacle (zeros where none is: h is non-negative)
            evidence = (h * batch["box_mask"][..., None]).amax(dim=1) if k else h.new_zeros(b, h.shape[-1])
            logit = self.head(torch.cat([p, t, evidence], dim=1)).squeeze(1)
        else:
            logit = self.head(torch.cat([p, t], dim=1)).squeeze(1)
            touch_logit = features.new_zeros(b, k)
            type_logit = features.new_zeros(b, k, len(OBSTACLE_TYPES))
        return CamOutput(features, t, target_map, attention, map_logit, attention_logit, logit, touch_logit,
                         type_logit)

    def captioner_inputs(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """`CAM_INPUTS` of ``batch`` (as `forward`'s): the feature maps and the attention map as they are,
        and the obstacle heads' logits as what they mean, the touch probability (B, K) and the catalogue
        type distribution (B, K, types)."""
        out = self(batch)
        return dict(zip(CAM_INPUTS, (out.features, out.attention, out.target_map, torch.sigmoid(out.touch_logit),
                                     torch.softmax(out.type_logit, -1)), strict=True))

    def loss(self, out: CamOutput, targets: dict[str, torch.Tensor], shard: Shard | None = None
             ) -> dict[str, torch.Tensor]:
        """Loss terms, means over the batch: ``collision``, BCE of the perception branch plus BCE of the
        attention branch (as in ABN), and in the supervised mode ``map`` (BCE per cell against the
        touched obstacles' cover, ``targets["mask"]``), ``touch`` (BCE per visible obstacle against
        ``targets["touched"]``) and ``type`` (cross-entropy per visible obstacle against
        ``targets["type"]``, -1 where there is no box); ``loss`` is their weighted sum. With ``shard``,
        each is this rank's share of the global batch's (see `bila_model.distributed`)."""
        y = targets["label"].float()

        def mean(total: torch.Tensor, count: int | torch.Tensor) -> torch.Tensor:
            """``total / count``; ``count`` an int is the batch's rows (under ``shard``, the global batch's)."""
            if shard is not None:
                return shard.share(total, count if isinstance(count, torch.Tensor) else shard.total)
            return total / (count.clamp(min=1) if isinstance(count, torch.Tensor) else max(count, 1))

        n = len(y)
        collision = mean(F.binary_cross_entropy_with_logits(out.logit, y, reduction="sum")
                         + F.binary_cross_entropy_with_logits(out.attention_logit, y, reduction="sum"), n)
        terms = {"collision": collision}
        if self.config.supervised:
            mask = targets["mask"]
            cells = mask.shape[-2] * mask.shape[-1]  # not mask[0]: a rank's share of a last batch may be empty
            terms["map"] = mean(F.binary_cross_entropy_with_logits(out.map_logit, mask, reduction="sum") / cells, n)
            visible = targets["type"] >= 0
            touch = F.binary_cross_entropy_with_logits(out.touch_logit, targets["touched"], reduction="none")
            terms["touch"] = mean((touch * visible).sum(), visible.sum())
            kinds = F.cross_entropy(out.type_logit.flatten(0, 1), targets["type"].flatten().clamp(min=0),
                                    reduction="none").view_as(touch)
            terms["type"] = mean((kinds * visible).sum(), visible.sum())
        weights = {"collision": 1.0, "map": self.config.map_weight, "touch": self.config.obstacle_weight,
                   "type": self.config.obstacle_weight}
        return {"loss": sum(weights[k] * v for k, v in terms.items()), **terms}
