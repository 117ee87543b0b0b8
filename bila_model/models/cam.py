"""The collision attention model (CAM): a PonNet-style attention branch network.

PonNet (Magassouba et al.) predicts whether a placement will collide from the
destination's RGB-D, the target and the planned placement, and explains itself
with an attention map. Read top to bottom:

* `Encoder`: a small CNN from scratch (no downloadable weights here) over the
  destination RGB-D plus the placement map -> a 14x14 feature map; a second one
  over the target's RGB-D -> a vector;
* attention branch: features conditioned on the target -> a 14x14 attention map
  (sigmoid) and its own collision logit (from the attention branch's features);
* perception branch: features * (1 + attention) -> collision logit.

Both logits are trained with binary cross-entropy on every episode, safe and
colliding. The map is an explicit input of the captioner, and the frozen
encoder's features are what the captioner's image tokens are made of.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import torch
from torch import nn
from torch.nn import functional as F

if TYPE_CHECKING:
    from bila_model.distributed import Shard


@dataclass(frozen=True)
class CamConfig:
    """The collision attention model's size (stored in a CAM run's config)."""

    channels: int = 64  # channels of the destination feature map the captioners read (C of C x 14 x 14)
    target_dim: int = 64  # size of the target close-up's pooled feature vector
    dropout: float = 0.1  # dropout before the collision heads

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
    features: torch.Tensor
    target: torch.Tensor
    target_map: torch.Tensor
    attention: torch.Tensor
    attention_logit: torch.Tensor
    logit: torch.Tensor


class CollisionAttentionModel(nn.Module):
    def __init__(self, config: CamConfig = CamConfig()) -> None:
        super().__init__()
        self.config = config
        c = config.channels
        self.scene = Encoder(5, c)           # RGB-D + placement map
        self.target_encoder = Encoder(4, c)  # the target's RGB-D
        self.target_proj = nn.Linear(c, config.target_dim)
        self.attention_trunk = nn.Sequential(conv_block(c + config.target_dim, c, 1), conv_block(c, c, 1))
        self.attention_map = nn.Conv2d(c, 1, 1)
        self.attention_head = nn.Linear(c, 1)
        self.perception = nn.Sequential(conv_block(c, c, 1), conv_block(c, c, 2))
        self.head = nn.Sequential(nn.Dropout(config.dropout), nn.Linear(c + config.target_dim, 64),
                                  nn.ReLU(inplace=True), nn.Linear(64, 1))

    def forward(self, rgbd: torch.Tensor, placement: torch.Tensor, target: torch.Tensor) -> CamOutput:
        features = self.scene(torch.cat([rgbd, placement], dim=1))
        target_map = self.target_encoder(target)
        t = self.target_proj(target_map.mean(dim=(2, 3)))
        tiled = t[:, :, None, None].expand(-1, -1, *features.shape[2:])
        a = self.attention_trunk(torch.cat([features, tiled], dim=1))
        attention = torch.sigmoid(self.attention_map(a))
        attention_logit = self.attention_head(a.mean(dim=(2, 3))).squeeze(1)
        p = self.perception(features * (1.0 + attention))
        logit = self.head(torch.cat([p.mean(dim=(2, 3)), t], dim=1)).squeeze(1)
        return CamOutput(features, t, target_map, attention.squeeze(1), attention_logit, logit)

    @staticmethod
    def loss(out: CamOutput, label: torch.Tensor, shard: Shard | None = None) -> torch.Tensor:
        """BCE of the perception branch plus BCE of the attention branch (as in ABN), means over the batch;
        with ``shard``, this rank's share of the global batch's (see `bila_model.distributed`)."""
        y = label.float()
        if shard is None:
            return F.binary_cross_entropy_with_logits(out.logit, y) + F.binary_cross_entropy_with_logits(
                out.attention_logit, y)
        total = (F.binary_cross_entropy_with_logits(out.logit, y, reduction="sum")
                 + F.binary_cross_entropy_with_logits(out.attention_logit, y, reduction="sum"))
        return shard.share(total, shard.total)
