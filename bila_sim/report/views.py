"""What `bila_sim.report.browse` hands the site writer (`bila_sim.report.site.SiteWriter`): one view per
episode and one per model evaluation, holding what the reader worked out so that the writer reads nothing."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bila_sim.data.foresee import Foresight
from bila_sim.data.shards import EpisodeRecord


@dataclass(frozen=True)
class CaptionView:
    """A sentence and its highlights: ``spans`` are (start, end, class) character ranges, class an outcome
    kind of `bila_sim.viz.colours.OUTCOME_COLOURS` (the phrase states it) or ``"object"`` (an object's
    name); ``stated`` indexes the episode's outcomes (a reference's; a prediction has none)."""

    lang: str
    text: str
    stated: tuple[int, ...] = ()
    spans: tuple[tuple[int, int, str], ...] = ()


@dataclass(frozen=True)
class ModelOutput:
    """One evaluation's outputs for one episode."""

    evaluation: str
    """`Evaluation.id` of the evaluation these come from."""
    caption: CaptionView | None
    p_collision: float | None = None
    attention: np.ndarray | None = None
    """The CAM's attention map (any size, values >= 0), drawn over the episode's RGB."""
    scores: dict[str, float] = field(default_factory=dict)
    category: str | None = None
    reason: str | None = None


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of one captioner run (a ``predictions-NAME.json`` of its folder)."""

    id: str
    """A slug, unique in the site: the name of its ranking page."""
    label: str
    run: str
    name: str
    method: str
    lang: str
    corpus: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    """What is missing (CAM outputs, error categories), and how to make it."""


@dataclass(frozen=True)
class EpisodeView:
    """One episode as the site shows it."""

    record: EpisodeRecord
    splits: tuple[str, ...]
    """The split parts it belongs to, "caption/test" etc."""
    names: dict[int, str]
    """How the facts name every instance (display names)."""
    captions: tuple[CaptionView, ...]
    clip: str | None = None
    """The clip's file name in the site's ``clips/`` folder, or None."""
    recording: str | None = None
    """The Rerun recording's file name in the site's ``rerun/`` folder (made with the clip), or None."""
    replay_agrees: bool | None = None
    outputs: tuple[ModelOutput, ...] = ()
    foresight: Foresight | None = None
    """The candidate placements simulated for the page (``bila-sim browse --foresee M``), or None."""


@dataclass(frozen=True)
class SiteSummary:
    """What `SiteWriter.finish` wrote."""

    out: Path
    episodes: int
    evaluations: int
    files: int
    bytes: int


def distinct_labels(names: dict[int, str]) -> dict[int, str]:
    """``names`` with the instance id added where two instances share a name ("candle #7",
    "candle #8"), so that a timeline or a contact list of a scene with two candles says which."""
    counts: dict[str, int] = {}
    for name in names.values():
        counts[name] = counts.get(name, 0) + 1
    return {i: f"{name} #{i}" if counts[name] > 1 else name for i, name in names.items()}
