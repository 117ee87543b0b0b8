"""The episode sheet of ``bila-sim show``: one stored episode on one picture, for a person to look at.

Top row: what the robot saw before acting (destination RGB, depth,
segmentation, the target in the hand). Middle row: the plan (placement map and
attention over the RGB), the frame at the first collision (re-simulated, since
only the before-images are stored) and the final frame. Bottom: the captions
in both languages and a timeline of the contact events and outcomes.
"""

from __future__ import annotations

import textwrap
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.figure import Figure

from bila_sim.errors import BilaError
from bila_sim.viz.colours import colorize_depth, colorize_segmentation
from bila_sim.viz.fonts import japanese_font

if TYPE_CHECKING:
    from bila_sim.data import EpisodeRecord


def _overlay(rgb: np.ndarray, mask: np.ndarray, color: tuple[int, int, int], alpha: float = 0.5) -> np.ndarray:
    """``rgb`` tinted with ``color`` where ``mask`` (in [0, 1]) is high."""
    weight = mask.astype(np.float32)[..., None] * alpha
    return (rgb * (1 - weight) + np.array(color) * weight).astype(np.uint8)


def episode_sheet(episode: EpisodeRecord, frames: dict[int, np.ndarray], replay_agrees: bool,
                  out: str | Path) -> None:
    """Draw the sheet of a stored ``episode`` to PNG ``out``; ``frames`` are the replay's head-camera
    images at its first hit step and its last step (`bila_sim.data.replay.replay_frames`)."""
    out = Path(out)
    if not out.parent.is_dir():
        raise BilaError(f"cannot write {out}: folder {out.parent} does not exist; create it first")
    index, hit, last = episode.index, episode.first_hit_step, episode.steps - 1
    frames = {str(k): v for k, v in frames.items()}
    names = episode.names
    rgb = episode.rgb
    panels = [
        ("destination RGB", rgb), ("depth", colorize_depth(episode.depth)),
        ("instance segmentation", colorize_segmentation(episode.segmentation)),
        ("target in the hand", episode.target_rgb),
        ("planned placement", _overlay(rgb, episode.placement_map / 255.0, (255, 40, 40))),
        ("policy attention", _overlay(rgb, episode.attention, (255, 200, 0), 0.7)),
        (f"first collision (step {hit})" if hit >= 0 else "no collision", frames.get(str(hit), frames[str(last)])),
        (f"after {last + 1} steps", frames[str(last)]),
    ]
    fig = Figure(figsize=(13, 11), dpi=100)  # no pyplot: no global backend, no figure to close
    grid = fig.add_gridspec(4, 4, height_ratios=[1, 1, 1.0, 0.8], hspace=0.3, left=0.12, right=0.98,
                            top=0.97, bottom=0.05)
    for i, (title, image) in enumerate(panels):
        ax = fig.add_subplot(grid[i // 4, i % 4])
        ax.imshow(image)
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    text = fig.add_subplot(grid[2, :])
    text.axis("off")
    ja = japanese_font()
    header = (f"episode {index}: {episode.target} onto the {episode.destination} in the {episode.room}; "
              f"collision: {episode.collision}; replay: {'agrees' if replay_agrees else 'DIFFERS'}")
    text.text(0, 1.0, header, fontsize=10, weight="bold", va="top")
    lines = []
    for lang in ("en", "ja"):
        shown = episode.texts(lang)[:3]
        if lang == "ja" and ja is None:
            shown = ["(Japanese captions not drawn: the japanize-matplotlib font is not installed)"]
        for caption in shown:
            width = 165 if lang == "en" else 85
            wrapped = textwrap.wrap(caption, width) if lang == "en" else [
                caption[i:i + width] for i in range(0, len(caption), width)]
            lines += [(lang, ("- " if i == 0 else "  ") + part) for i, part in enumerate(wrapped)]
    for row, (lang, line) in enumerate(lines[:14]):
        text.text(0, 0.88 - row * 0.065, line, fontsize=8, va="top", fontproperties=ja if lang == "ja" else None)
    _timeline(fig.add_subplot(grid[3, :]), episode, names)
    fig.savefig(out, format="png", metadata={"Software": None})


def _timeline(ax, episode: EpisodeRecord, names: dict[int, str]) -> None:
    """Contact events as bars (step on x), outcomes as labelled markers."""
    pairs = sorted({(e.a, e.b) for e in episode.events})
    for row, pair in enumerate(pairs):
        for e in episode.events:
            if (e.a, e.b) == pair:
                ax.barh(row, max(e.offset - e.onset, 1), left=e.onset, height=0.6, color="tab:blue")
    ax.set_yticks(range(len(pairs)), [f"{names.get(a, a)} / {names.get(b, b)}" for a, b in pairs], fontsize=7)
    for o in episode.outcomes:
        kind, subject, obj, step = o.kind, o.subject, o.object, o.step
        ax.axvline(step, color="tab:red", lw=0.8, alpha=0.6)
        label = f"{names.get(subject, subject)} {kind}" + (f" {names.get(obj, obj)}" if obj >= 0 else "")
        ax.text(step, len(pairs) - 0.4, label, rotation=20, fontsize=7, color="tab:red")
    ax.axvline(episode.release_step, color="black", ls="--", lw=0.8)
    ax.set_xlabel("physics step (2 ms) after the approach starts; dashed: grasp released", fontsize=8)
    ax.set_xlim(0, max(episode.steps, 1))
    ax.set_ylim(-0.6, max(len(pairs), 1) + 0.8)
