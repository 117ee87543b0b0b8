"""Random captioner inputs of the shapes `bila_model.models.visual_tokens.VisualTokens` reads, for the model tests."""

from __future__ import annotations

import torch

from bila_model.inputs import CUES, OBSTACLE_TYPES

BOXES = torch.tensor([[10.0, 10.0, 40.0, 40.0], [50.0, 20.0, 90.0, 70.0], [0.0, 60.0, 30.0, 100.0]])


def random_inputs(b: int, generator: torch.Generator, *, box_mask: torch.Tensor | None = None, spread: float = 1.0,
                  pixels: bool = False) -> dict[str, torch.Tensor]:
    """Inputs of ``b`` episodes with 3 obstacle slots (``box_mask`` (b, 3), default all present): the CAM's
    outputs (features times ``spread``), or with ``pixels`` the images of the "w/o CAM" captioner, and the
    scene inputs every captioner reads."""
    k = BOXES.shape[0]
    scene = {"placement": torch.rand(b, 14, 14, generator=generator), "boxes": BOXES.repeat(b, 1, 1),
             "box_code": torch.rand(b, k, 7, generator=generator),
             "box_mask": box_mask if box_mask is not None else torch.ones(b, k, dtype=torch.bool),
             "cues": torch.rand(b, k, len(CUES), generator=generator)}
    if pixels:
        return {**scene, "pixels": torch.randint(0, 256, (b, 5, 112, 112), generator=generator, dtype=torch.uint8),
                "target_pixels": torch.randint(0, 256, (b, 4, 112, 112), generator=generator, dtype=torch.uint8)}
    return {**scene, "features": torch.randn(b, 64, 14, 14, generator=generator) * spread,
            "attention": torch.rand(b, 14, 14, generator=generator),
            "target_map": torch.randn(b, 64, 14, 14, generator=generator) * spread,
            "touch": torch.rand(b, k, generator=generator),
            "types": torch.softmax(torch.randn(b, k, len(OBSTACLE_TYPES), generator=generator), -1)}
