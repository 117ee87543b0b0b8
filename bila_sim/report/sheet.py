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

import numpy as np
from matplotlib.figure import Figure

from bila_sim.data.shards import EpisodeRecord
from bila_sim.errors import BilaError
from bila_sim.facts import OUTCOME_VERBS
from bila_sim.report.views import distinct_labels
from bila_sim.viz.colours import colorize_depth, colorize_segmentation
from bila_sim.viz.fonts import japanese_font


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
    sheet_figure(episode, frames, replay_agrees).savefig(out, format="png", metadata={"Software": None})


def sheet_figure(episode: EpisodeRecord, frames: dict[int, np.ndarray], replay_agrees: bool) -> Figure:
    """The figure `episode_sheet` saves (1300 x 1100 pixels)."""
    index, hit, last = episode.index, episode.first_hit_step, episode.steps - 1
    frames = {str(k): v for k, v in frames.items()}
    names = distinct_labels(episode.names)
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
    grid = fig.add_gridspec(4, 4, height_ratios=[1, 1, 0.9, 1.0], hspace=0.3, left=0.12, right=0.98,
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
    _timeline(fig, grid[3, :], episode, names)
    return fig


def outcome_text(kind: str, subject: str, obj: str | None) -> str:
    """One outcome as a short clause ("toy_block hits vase", "vase tips over")."""
    return f"{subject} {OUTCOME_VERBS.get(kind, kind)}" + (f" {obj}" if obj else "")


def timeline_rows(episode: EpisodeRecord, names: dict[int, str]) -> list[tuple[str, str, list[tuple[int, int]]]]:
    """The timeline's rows, top to bottom: ("contact", "a / b", [(onset, offset), ...]) per pair of instances
    in contact, then ("outcome", "n. what happened", [(step, step)]) per outcome, each on its own row so
    that no two annotations share a line. An outcome with a cause names it ("after 1."), and the impulse
    of the contact that shows it when there is one ("after 1., 0.12 N s")."""
    rows = []
    for a, b in sorted({(e.a, e.b) for e in episode.events}):
        spans = [(e.onset, e.offset) for e in episode.events if (e.a, e.b) == (a, b)]
        rows.append(("contact", f"{names.get(a, a)} / {names.get(b, b)}", spans))
    for n, o in enumerate(episode.outcomes, 1):
        text = outcome_text(o.kind, str(names.get(o.subject, o.subject)),
                            str(names.get(o.object, o.object)) if o.object >= 0 else None)
        if o.cause >= 0:
            text += f" (after {o.cause + 1}." + (f", {o.impulse:.2f} N s)" if o.evidenced else ")")
        rows.append(("outcome", f"{n}. {text}", [(o.step, o.step)]))
    return rows


def _timeline(fig: Figure, area, episode: EpisodeRecord, names: dict[int, str]) -> None:
    """Contact events as bars and outcomes as markers, one row each, with the rows' labels in a column
    of their own at the left, in a font small enough that the longest fits (and the rows don't touch)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    box = area.get_position(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=[0.26, 0.74], wspace=0.01, left=0.02, right=box.x1,
                            bottom=box.y0, top=box.y1)
    labels, ax = fig.add_subplot(grid[0]), fig.add_subplot(grid[1])
    rows = timeline_rows(episode, names)
    n = max(len(rows), 1)
    for row, (kind, _, spans) in enumerate(rows):
        y = n - 1 - row
        for onset, offset in spans:
            if kind == "contact":
                ax.barh(y, max(offset - onset, 1), left=onset, height=0.6, color="tab:blue")
            else:
                ax.plot([onset], [y], marker="D", ms=5, color="tab:red")
                ax.axhline(y, color="tab:red", lw=0.3, alpha=0.3)
    ax.axvline(episode.release_step, color="black", ls="--", lw=0.8)
    ax.set_yticks([])
    ax.set_xlabel("physics step (2 ms) after the approach starts; dashed: grasp released; "
                  "bars: contacts; diamonds: outcomes", fontsize=8)
    ax.set_xlim(0, max(episode.steps, 1))
    ax.set_ylim(-0.6, n - 0.4)
    labels.axis("off")
    labels.set_ylim(-0.6, n - 0.4)
    labels.set_xlim(0, 1)
    canvas = FigureCanvasAgg(fig)  # a renderer to measure text with; no global backend is chosen
    renderer = canvas.get_renderer()
    column = labels.get_window_extent(renderer)
    row_points = column.height / n * 72 / fig.dpi
    size = min(7.0, 0.8 * row_points)
    texts = [labels.text(0, n - 1 - row, text, fontsize=size, va="center", ha="left",
                         color="tab:red" if kind == "outcome" else "black")
             for row, (kind, text, _) in enumerate(rows)]
    widest = max((t.get_window_extent(renderer).width for t in texts), default=0.0)
    if widest > column.width:
        for t in texts:
            t.set_fontsize(size * column.width / widest * 0.98)
