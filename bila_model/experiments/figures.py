"""Qualitative figures in the style of the NNFCM paper's figures 5-7.

One figure per episode: what the robot saw before placing (the stored
destination RGB), the frame of the first collision (re-simulated, since only
the before-images are stored; the final frame of a safe episode), the frozen
CAM's attention over the destination image, and under them each method's
sentence and the references. `figures_for_runs` picks the episodes from the
per-episode CIDEr-D of several evaluated runs (where the full model beats the
baselines most, and where it loses most) and writes an index.

Every figure has the same size (`FIGSIZE` at `DPI`): the text's font shrinks
when there are many lines rather than the figure growing, so figures line up
in a paper or a slide.

`reliability_figure` draws the reliability diagrams of probability forecasts
(`bila_model.chance.reliability`): for each kind of fact, each row's observed
frequency against its mean forecast per bin, beside the diagonal of a calibrated
forecast.
"""

from __future__ import annotations

import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import zip_longest
from pathlib import Path

import numpy as np
import torch
from matplotlib import font_manager
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from bila_model.experiments.analysis import read_evaluation
from bila_model.inference import CaptionResult
from bila_model.inputs import image_tensors, load_arrays
from bila_model.runs import load_cam
from bila_sim import ConfigError, DatasetDir, DatasetError, EpisodeRecord
from bila_sim.data import replay_frames
from bila_sim.language import display_name
from bila_sim.viz import japanese_font

FIGSIZE = (12.0, 7.0)
DPI = 100
"""Figures are FIGSIZE * DPI = 1200 x 700 pixels."""
TEXT_TOP, TEXT_BOTTOM = 0.40, 0.02
"""The text block's extent, in figure fractions (the images sit above it)."""
TEXT_LEFT = 0.19
"""Where the sentences start; the labels (method names) are left of it."""
MAX_FONT, MIN_FONT = 10.0, 5.0
LINE_SPACING = 1.45
"""Line height in font sizes."""
TEXT_WRAP, LABEL_WRAP = (120, 64), (26, 13)
"""Characters per line at `MAX_FONT` (English, Japanese: full width) in the sentence and label columns."""
NO_JA_FONT = "(Japanese text not drawn: the japanize-matplotlib font is not installed)"


# ---- the three images -----------------------------------------------------------------------


def collision_frame(data_dir: str | Path, episode: int) -> tuple[np.ndarray, str]:
    """The head camera's frame at the first collision step (the final step of a safe episode), re-simulated
    as `bila-sim show` does, and a title for it (saying so if the replay does not reproduce the record)."""
    stored = DatasetDir(data_dir).record(episode)
    hit = stored.first_hit_step
    step = hit if hit >= 0 else stored.steps - 1
    report, frames = replay_frames(data_dir, episode, [step])
    if step not in frames:
        raise DatasetError(f"the replay of episode {episode} never reached step {step}; "
                           f"check it with `bila-sim replay {data_dir} --episode {episode}`")
    title = f"first collision (step {hit})" if hit >= 0 else f"no collision: final frame (step {step})"
    return frames[step], title if report.agrees else title + ", replay DIFFERS from the record"


def cam_overlay(cam_run: str | Path, data_dir: str | Path, episode: int, rgb: np.ndarray) -> tuple[np.ndarray, float]:
    """The frozen CAM's attention over ``rgb`` (the overlay of `bila_model.inference`) and its p(collision),
    computed from the episode's stored inputs as the captioners see them."""
    cam, _ = load_cam(cam_run)
    arrays = load_arrays(data_dir, [episode], progress=False, cache=False)
    with torch.no_grad():
        batch = image_tensors(arrays, arrays.rows([episode]))
        out = cam(batch)
    p = float(torch.sigmoid(out.logit)[0])
    return CaptionResult("", p, out.attention[0].numpy(), rgb).overlay(), p  # no sentence: only its overlay


# ---- the text -------------------------------------------------------------------------------


def _is_japanese(text: str) -> bool:
    return any(ord(c) >= 0x3000 for c in text)


def _font(text: str) -> font_manager.FontProperties | None:
    """The Japanese font for Japanese text (`japanese_font`), matplotlib's default otherwise."""
    return japanese_font() if _is_japanese(text) else None


def _wrap(text: str, scale: float, english: int, japanese: int) -> list[str]:
    """Lines of at most ``english * scale`` characters (at spaces) or, for Japanese, ``japanese * scale``
    (anywhere: Japanese has no spaces)."""
    if _is_japanese(text):
        width = int(japanese * scale)
        return [text[i:i + width] for i in range(0, len(text), width)] or [""]
    return textwrap.wrap(text, int(english * scale)) or [""]


def _text_lines(entries: list[tuple[str, str]], scale: float) -> list[tuple[int, str, str]]:
    """(entry number, label part, text part) of every line of the text block at font `MAX_FONT` / ``scale``:
    labels wrap in their column, sentences in theirs. Without the Japanese font, Japanese text is a notice."""
    has_font = japanese_font() is not None
    lines = []
    for k, (label, text) in enumerate(entries):
        shown = NO_JA_FONT if _is_japanese(text) and not has_font else text
        labels = _wrap(label, scale, *LABEL_WRAP)
        texts = _wrap(shown, scale, *TEXT_WRAP)
        lines += [(k, label_part, text_part) for label_part, text_part in zip_longest(labels, texts, fillvalue="")]
    return lines


def _layout(entries: list[tuple[str, str]]) -> tuple[float, list[tuple[int, str, str]]]:
    """The largest font size (from `MAX_FONT` down in half points) at which the wrapped text fits the block,
    and its lines: a smaller font also fits more characters on a line."""
    height_pt = (TEXT_TOP - TEXT_BOTTOM) * FIGSIZE[1] * 72
    size = MAX_FONT
    while size >= MIN_FONT:
        lines = _text_lines(entries, MAX_FONT / size)
        if len(lines) * size * LINE_SPACING <= height_pt:
            return size, lines
        size -= 0.5
    raise ConfigError(f"the sentences and references do not fit one figure even at {MIN_FONT} pt; "
                     "pass fewer references or shorter sentences")


def _draw_text(fig, size: float, lines: list[tuple[int, str, str]], methods: int) -> None:
    """The `_layout` lines: each method's sentence (bold label), a rule, then each reference."""
    step = size * LINE_SPACING / (FIGSIZE[1] * 72)
    for row, (k, label, line) in enumerate(lines):
        y = TEXT_TOP - row * step
        if k == methods and lines[row - 1][0] != k:  # the first reference (row 0 is a method's)
            fig.add_artist(Line2D([0.02, 0.98], [y + 0.15 * step] * 2, color="0.6", lw=0.6))
        fig.text(0.02, y, label, fontsize=size, va="top", fontproperties=_font(label),
                 weight="bold" if k < methods else "normal")
        fig.text(TEXT_LEFT, y, line, fontsize=size, va="top", fontproperties=_font(line))


# ---- one figure -----------------------------------------------------------------------------


def _draw_images(fig, episode: int, stored: EpisodeRecord, panels: list[tuple[str, np.ndarray]]) -> None:
    """The header line and the three image panels above the text block."""
    header = (f"episode {episode}: the {display_name(stored.target, 'en')} onto the "
              f"{display_name(stored.destination, 'en')} in the {stored.room.replace('_', ' ')} "
              f"({'collision' if stored.collision else 'no collision'})")
    fig.text(0.02, 0.985, header, fontsize=11, weight="bold", va="top")
    for i, (title, image) in enumerate(panels):
        ax = fig.add_axes((0.02 + i * 0.33, TEXT_TOP + 0.05, 0.3, 0.91 - TEXT_TOP - 0.05))
        ax.imshow(image)
        ax.set_title(title, fontsize=10)
        ax.axis("off")


def qualitative_figure(data_dir: str | Path, episode: int, cam_run: str | Path, sentences: dict[str, str],
                       references: list[str], out_png: str | Path) -> Path:
    """Draw episode ``episode``'s figure to ``out_png``: the destination before placement, the collision
    frame, the CAM attention, then ``sentences`` (method name -> sentence) and ``references``."""
    out_png = Path(out_png)
    if not out_png.parent.is_dir():
        raise ConfigError(f"cannot write {out_png}: folder {out_png.parent} does not exist; create it first")
    if not sentences:
        raise ConfigError("no sentences: pass at least one {method name: sentence}")
    if isinstance(references, str):
        raise ConfigError("references must be a list of sentences, not one string")
    size, lines = _layout([*sentences.items(), *((f"reference {i}", r) for i, r in enumerate(references, 1))])
    stored = DatasetDir(data_dir).record(episode)
    frame, frame_title = collision_frame(data_dir, episode)
    overlay, p = cam_overlay(cam_run, data_dir, episode, stored.rgb)
    panels = [("destination before placement", stored.rgb), (frame_title, frame),
              (f"CAM attention, p(collision) = {p:.2f}", overlay)]
    fig = Figure(figsize=FIGSIZE, dpi=DPI)  # no pyplot: no global backend, nothing to close
    _draw_images(fig, episode, stored, panels)
    _draw_text(fig, size, lines, len(sentences))
    fig.savefig(out_png, format="png", dpi=DPI, metadata={"Software": None})
    return out_png


# ---- reliability diagrams ------------------------------------------------------------------


def reliability_figure(curves: Mapping[str, Mapping[str, Mapping]], out_png: str | Path, title: str) -> Path:
    """One panel per kind of fact (collision, touched, consequence): for each row of ``curves`` (row -> kind ->
    `bila_model.chance.Reliability.to_dict`), the observed frequency against the mean forecast of each of its
    non-empty bins (a marker's area grows with the bin's weight) and its ECE in the legend; the diagonal is a
    calibrated forecast. Rows without a kind are left out of its panel; a kind no row forecasts has no panel."""
    kinds = [k for k in ("collision", "touched", "consequence") if any(k in c for c in curves.values())]
    if not kinds:
        raise ConfigError("no row forecasts anything: there is no reliability diagram to draw")
    fig = Figure(figsize=(4.2 * len(kinds), 4.6), dpi=DPI)
    fig.suptitle(title, fontsize=10)
    for n, kind in enumerate(kinds):
        ax = fig.add_subplot(1, len(kinds), n + 1)
        ax.plot([0, 1], [0, 1], color="0.6", lw=0.8, ls="--")
        for row, by_kind in curves.items():
            if kind not in by_kind:
                continue
            bins = by_kind[kind]["bins"]
            total = sum(b["weight"] for b in bins)
            ax.plot([b["predicted"] for b in bins], [b["observed"] for b in bins], marker="o", lw=1.0, ms=3,
                    label=f"{row} (ECE {by_kind[kind]['ece']:.3f})")
            ax.scatter([b["predicted"] for b in bins], [b["observed"] for b in bins],
                       s=[4 + 200 * b["weight"] / total for b in bins], alpha=0.25)
        ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="forecast probability", ylabel="observed frequency", title=kind)
        ax.legend(fontsize=6, loc="upper left")
    out_png = Path(out_png)
    fig.savefig(out_png, format="png", dpi=DPI, metadata={"Software": None})
    return out_png


# ---- choosing episodes from several runs ----------------------------------------------------


@dataclass(frozen=True)
class Pick:
    """An episode chosen for a figure: the full model's CIDEr-D minus the best baseline's, and why."""

    episode: int
    margin: float
    group: str


def margins(scores: Mapping[str, Mapping[int, float]], full: str) -> dict[int, float]:
    """Per episode, method ``full``'s CIDEr-D minus the best other method's. ``scores``: method -> episode
    id -> per-item CIDEr-D, every method scored on the same episodes (a paired comparison)."""
    if full not in scores:
        raise ConfigError(f"the full model {full!r} has no scores; methods are: {', '.join(scores)}")
    baselines = [m for m in scores if m != full]
    if not baselines:
        raise ConfigError("only the full model is given; pass at least one baseline to compare with")
    episodes = set(scores[full])
    for m in baselines:
        if set(scores[m]) != episodes:
            raise ConfigError(f"{m!r} and {full!r} were scored on different episodes; evaluate both on one split")
    return {k: scores[full][k] - max(scores[m][k] for m in baselines) for k in sorted(episodes)}


def pick_episodes(scores: Mapping[str, Mapping[int, float]], full: str, n_best: int = 3,
                  n_worst: int = 3) -> list[Pick]:
    """The ``n_best`` episodes where method ``full`` beats the other methods by the most CIDEr-D (`margins`),
    then the ``n_worst`` others where it loses the most; ties by episode id."""
    if n_best < 0 or n_worst < 0 or n_best + n_worst < 1:
        raise ConfigError(f"n_best={n_best}, n_worst={n_worst}: pass non-negative counts, at least one figure")
    margin = margins(scores, full)
    best = sorted(margin, key=lambda k: (-margin[k], k))[:n_best]
    worst = [k for k in sorted(margin, key=lambda k: (margin[k], k)) if k not in best][:n_worst]
    return ([Pick(k, margin[k], "full model wins most") for k in best]
            + [Pick(k, margin[k], "full model loses most") for k in worst])


def figures_for_runs(data_dir: str | Path, cam_run: str | Path, runs: Mapping[str, str | Path], full: str,
                     out_dir: str | Path, name: str | Mapping[str, str] = "test-beam1", n_best: int = 3,
                     n_worst: int = 3, episodes: Sequence[int] | None = None) -> list[Path]:
    """One figure per chosen episode of evaluated captioner ``runs`` (method name -> run folder) and
    ``index.md`` listing them, in ``out_dir``; returns the PNG paths.

    ``name`` is the evaluation to read (see `bila_model.experiments.analysis.read_evaluation`), one for all runs or
    one per method. Episodes are chosen by `pick_episodes` from the runs' per-item CIDEr-D, or given as
    ``episodes``. The references shown are the full model's run's.
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise ConfigError(f"{out_dir} is not a folder; create it first")
    names = {m: name for m in runs} if isinstance(name, str) else dict(name)
    read = {m: read_evaluation(run, names[m]) for m, run in runs.items()}
    scores = {m: cider for m, (_, cider) in read.items()}
    if episodes is None:
        picks = pick_episodes(scores, full, n_best, n_worst)
    else:
        margin = margins(scores, full)
        missing = [k for k in episodes if k not in margin]
        if missing:
            raise ConfigError(f"episode {missing[0]} is not in the {names[full]} predictions of {full!r}; "
                             "pick episodes of that split")
        picks = [Pick(k, margin[k], "asked for") for k in episodes]
    rows = {m: {int(p["episode"]): p for p in predictions} for m, (predictions, _) in read.items()}
    paths = []
    for pick in picks:
        path = out_dir / f"episode-{pick.episode}.png"
        qualitative_figure(data_dir, pick.episode, cam_run, {m: rows[m][pick.episode]["prediction"] for m in runs},
                           rows[full][pick.episode]["references"], path)
        paths.append(path)
    _write_index(out_dir / "index.md", picks, scores, full, names[full])
    return paths


def _write_index(path: Path, picks: list[Pick], scores: Mapping[str, Mapping[int, float]], full: str,
                 name: str) -> None:
    """The figures with why each was chosen and every method's CIDEr-D on it."""
    methods = list(scores)
    lines = ["# Qualitative figures", "",
             f"Evaluation {name}. Margin: {full}'s per-item CIDEr-D minus the best other method's.", "",
             "| figure | episode | chosen because | margin | " + " | ".join(f"CIDEr-D {m}" for m in methods) + " |",
             "|---|---:|---|---:|" + "---:|" * len(methods)]
    lines += [f"| [episode-{p.episode}.png](episode-{p.episode}.png) | {p.episode} | {p.group} | {p.margin:+.3f} | "
              + " | ".join(f"{scores[m][p.episode]:.3f}" for m in methods) + " |" for p in picks]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
