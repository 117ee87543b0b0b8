"""Colours: depth and instance labels as RGB images a person can read, and the colour of each outcome kind."""

from __future__ import annotations

import cv2
import numpy as np

OUTCOME_COLOURS = {"hit": "#ffd6a5", "lands_on": "#fdffb6", "knocks": "#ffc6ff", "tips_over": "#ffadad",
                   "falls_off": "#bdb2ff", "rolls": "#a0c4ff", "pushed": "#caffbf", "safe": "#d0f4de"}
"""The one colour of each outcome kind (`bila_sim.facts.OUTCOME_KINDS`, in that order) and of "safe":
the browse site highlights a phrase that states the kind with it and lists the kinds in this order
(its style sheet's ``--KIND`` variables and ``.k-KIND`` classes are written from this table)."""


def colorize_depth(depth: np.ndarray, near: float | None = None, far: float | None = None) -> np.ndarray:
    """Depth (m) as an RGB image, near bright; pixels that hit nothing are black."""
    finite = np.isfinite(depth)
    if not finite.any():
        return np.zeros((*depth.shape, 3), np.uint8)
    lo = near if near is not None else float(depth[finite].min())
    hi = far if far is not None else float(depth[finite].max())
    scaled = np.clip((hi - np.where(finite, depth, hi)) / max(hi - lo, 1e-6), 0, 1)
    rgb = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)[..., ::-1]
    return np.where(finite[..., None], rgb, 0).astype(np.uint8)


def palette(n: int) -> np.ndarray:
    """``n`` distinct RGB colours (index 0, the background, is dark grey)."""
    hues = (np.arange(n) * 0.618034) % 1.0
    hsv = np.stack([hues * 179, np.full(n, 200), np.full(n, 235)], axis=1).astype(np.uint8)
    rgb = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]
    rgb[0] = (40, 40, 40)
    return rgb


def colorize_segmentation(labels: np.ndarray) -> np.ndarray:
    """Instance labels as an RGB image, one stable colour per label."""
    return palette(256)[labels]
