"""What a captioner is given: the scene's inputs and, through a frozen CAM, its outputs.

Above the models (it runs a trained `CollisionAttentionModel`), below training and evaluation,
which build a `CaptionData` per split here and batch it with `bila_model.inputs.captioner_batch`.
"""

from __future__ import annotations

import numpy as np
import torch

from bila_model.devices import module_device
from bila_model.inputs import CaptionData, EpisodeArrays, batches, image_tensors, pixel_inputs, scene_inputs
from bila_model.models.cam import CAM_INPUTS, CollisionAttentionModel
from bila_model.vocab import Vocabulary
from bila_sim.language import tokenize


@torch.no_grad()
def cam_features(cam: CollisionAttentionModel, arrays: EpisodeArrays, rows: np.ndarray,
                 batch_size: int = 64) -> dict[str, torch.Tensor]:
    """The frozen CAM's `CAM_INPUTS` for ``rows`` (float16, in CPU memory), computed in fp32 on the CAM's
    device (`CollisionAttentionModel.captioner_inputs`)."""
    device = module_device(cam)
    out: dict[str, list] = {k: [] for k in CAM_INPUTS}
    for r in batches(len(rows), batch_size, None):
        for key, value in cam.captioner_inputs(image_tensors(arrays, rows[r], device)).items():
            out[key].append(value.half().cpu())
    return {k: torch.cat(v) for k, v in out.items()}


def caption_data(arrays: EpisodeArrays, cam: CollisionAttentionModel | None, indices: list[int],
                 vocab: Vocabulary, lang: str) -> CaptionData:
    """The captioner inputs of ``indices``: through the frozen ``cam``, or (None, the "w/o CAM"
    captioner) the images themselves."""
    rows = arrays.rows(indices)
    refs = [arrays.captions[int(arrays.index[r])][lang] for r in rows]
    inputs = {**scene_inputs(arrays, rows),
              **(cam_features(cam, arrays, rows) if cam is not None else pixel_inputs(arrays, rows))}
    return CaptionData(indices, inputs, refs,
                       [[vocab.encode(tokenize(t, lang)) for t in episode_refs] for episode_refs in refs])
