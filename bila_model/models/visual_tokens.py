"""The visual tokens every captioner is given, from the frozen CAM's outputs or from the images."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from bila_model.inputs import CUES, OBSTACLE_TYPES
from bila_model.models.cam import CAM_INPUTS
from bila_model.models.captioner import CaptionerConfig
from bila_model.models.regions import roi_pool

IMAGE_GRID = 7
"""Image tokens per side."""
PIXEL_INPUTS = ("pixels", "target_pixels")
"""What the "w/o CAM" captioner reads instead: the images themselves (uint8)."""
SCENE_INPUTS = ("placement", "boxes", "box_code", "box_mask", "cues")
"""What every captioner reads of the scene: the placement map (14 x 14), the obstacles' pixel boxes,
box codes, mask and geometric cues (`bila_model.inputs.obstacle_cues`)."""
PATCH = 16
"""Pixels per side of an image patch of the "w/o CAM" captioner (112 / 16 = `IMAGE_GRID`)."""


class VisualTokens(nn.Module):
    """The tokens every captioner is given (step 1 of `bila_model.models.nnfcm`), shared by NNFCM and the
    baselines (RFCM, SAT) so that all methods get the same inputs (SAT attends to the image and target
    tokens only).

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
            features, attention, target_map, touch, types = (inputs[k] for k in CAM_INPUTS)
            grid = torch.cat([features, attention[:, None], inputs["placement"][:, None]], dim=1)
            image = F.adaptive_avg_pool2d(grid, IMAGE_GRID).flatten(2).transpose(1, 2)
            target = F.adaptive_avg_pool2d(target_map, 4).flatten(2).transpose(1, 2)
            regions = torch.cat([roi_pool(features, boxes, self.image_size),
                                 roi_pool(attention[:, None], boxes, self.image_size),
                                 geometry, touch[..., None], types], dim=-1)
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
