"""Captioning one episode, stored or live: the sentence, p(collision) and the attention overlay.

`Captioner.load(run)` loads a captioner run and its CAM once; then
`caption_episode(data_dir, k)` captions a stored episode and `caption_scene(...)`
a live bila_sim scene (in a notebook), planning the placement with bila_sim's
policy when no plan is given.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from bila_model.devices import resolve
from bila_model.evaluate import predict
from bila_model.features import caption_data
from bila_model.inputs import EpisodeArrays, as_arrays, episode_inputs, image_tensors, load_arrays
from bila_model.models import DecodeOptions
from bila_model.runs import load_cam, load_captioner
from bila_sim import ConfigError, DatasetDir, GeometricAttention, PlacementPolicy, instance_boxes
from bila_sim.viz import label, write_png


@dataclass
class CaptionResult:
    """A caption, and what the CAM says (None for a captioner without one: the "w/o CAM" ablation)."""

    sentence: str
    p_collision: float | None
    attention: np.ndarray | None
    rgb: np.ndarray

    def overlay(self) -> np.ndarray:
        """The destination RGB with the CAM's attention as a heat map over it (the RGB alone without a CAM)."""
        if self.attention is None:
            return self.rgb.copy()
        h, w = self.rgb.shape[:2]
        heat = cv2.resize(self.attention.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
        heat = (np.clip(heat / max(float(heat.max()), 1e-6), 0, 1) * 255).astype(np.uint8)
        colour = cv2.applyColorMap(heat, cv2.COLORMAP_JET)[..., ::-1]
        return (0.55 * self.rgb + 0.45 * colour).astype(np.uint8)

    def save(self, path: str | Path) -> None:
        """The overlay with the sentence and p(collision) under it, as PNG."""
        image = cv2.resize(self.overlay(), (448, 448), interpolation=cv2.INTER_LINEAR)
        if self.p_collision is not None:
            image = label(image, f"p(collision) = {self.p_collision:.2f}")
        write_png(path, label(image, self.sentence))


class Captioner:
    """A trained captioner and its CAM, ready to caption one episode at a time, on ``device``
    (``auto``: CUDA when available; the CAM, the captioner and the datastore's search all run there).

    ``index`` is how the datastore is searched: ``exact`` (what evaluation uses) or, for interactive
    captioning, where exact search over every key is most of a caption's time, ``faiss-ivf``
    (approximate, the optional ``faiss`` package; its captions and exact search's are compared in
    ``benchmarks/inference.py``).
    """

    def __init__(self, run: str | Path, device: str | torch.device | None = "auto", index: str = "exact") -> None:
        self.device = resolve(device)
        self.model, self.vocab, self.config, self.store = load_captioner(run, self.device)
        if self.store is not None and index != self.store.index:
            self.store = self.store.with_index(index)
        self.cam = load_cam(self.config["cam_run"], self.device)[0] if self.config["cam_run"] else None
        self.options = DecodeOptions(**self.config["decode"])

    def _caption(self, arrays: EpisodeArrays, rgb: np.ndarray) -> CaptionResult:
        k = [int(arrays.index[0])]
        data = caption_data(arrays, self.cam, k, self.vocab, self.config["lang"])
        sentence = predict(self.model, self.vocab, data, self.options, self.store, self.config["lang"])[0]
        if self.cam is None:
            return CaptionResult(sentence, None, None, rgb)
        with torch.no_grad():
            batch = image_tensors(arrays, arrays.rows(k), self.device)
            out = self.cam(batch)
        return CaptionResult(sentence, float(torch.sigmoid(out.logit)[0]), out.attention[0].float().cpu().numpy(), rgb)

    def caption_episode(self, data_dir: str | Path, index: int) -> CaptionResult:
        """Caption stored episode ``index`` of the dataset in ``data_dir``."""
        rgb = DatasetDir(data_dir).record(index).rgb
        return self._caption(load_arrays(data_dir, [index], progress=False, cache=False), rgb)

    def caption_scene(self, scene, plan=None, rng: np.random.Generator | None = None) -> CaptionResult:
        """Caption a live `bila_sim.Scene` before acting; without ``plan``, bila_sim's policy
        plans one with the geometric attention (``rng`` required then)."""
        obs = scene.observe()
        if plan is None:
            if rng is None:
                raise ConfigError("caption_scene needs a plan, or an rng to plan one with")
            plan = PlacementPolicy().plan(scene, obs, GeometricAttention()(scene, obs), rng)
        boxes = instance_boxes(obs.segmentation)
        obstacles = [(i.id, boxes.get(i.id)) for i in scene.instances if i.role == "obstacle"]
        inputs = episode_inputs(obs.rgb, obs.depth, obs.segmentation, obs.target_rgb, obs.target_depth,
                                plan.placement_map, obstacles)
        return self._caption(as_arrays(inputs), obs.rgb)
