"""Region features of pixel boxes: the few ops of RoIAlign that the CAM and the captioners need
(torchvision, which has them, does not import beside the local CPU build of torch)."""

from __future__ import annotations

import torch
from torch.nn import functional as F


def roi_pool(features: torch.Tensor, boxes: torch.Tensor, image_size: int, grid: int = 2) -> torch.Tensor:
    """Bilinear region features (B, K, C * grid * grid) of pixel ``boxes`` (B, K, 4) on ``features``.

    Samples a ``grid`` x ``grid`` lattice of cell centres inside each box with
    ``grid_sample`` (align_corners=False), the few ops of RoIAlign that are needed
    here without torchvision.
    """
    b, k, _ = boxes.shape
    c = features.shape[1]
    steps = (torch.arange(grid, dtype=boxes.dtype, device=boxes.device) + 0.5) / grid
    x = boxes[..., 0:1] + (boxes[..., 2:3] - boxes[..., 0:1]) * steps  # (B, K, grid)
    y = boxes[..., 1:2] + (boxes[..., 3:4] - boxes[..., 1:2]) * steps
    gx = x[:, :, None, :].expand(b, k, grid, grid)
    gy = y[:, :, :, None].expand(b, k, grid, grid)
    lattice = torch.stack([gx, gy], dim=-1) / image_size * 2 - 1  # normalised to [-1, 1]
    sampled = F.grid_sample(features, lattice.reshape(b, k * grid, grid, 2), align_corners=False)
    return sampled.reshape(b, c, k, grid, grid).permute(0, 2, 1, 3, 4).reshape(b, k, c * grid * grid)
