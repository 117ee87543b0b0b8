"""One episode: plan a placement from an attention map, execute it, turn contacts into outcomes."""

from bila_sim.episode.events import ContactRecorder, derive_outcomes
from bila_sim.episode.policy import (
    ATTENTION_ENTRY_POINTS,
    AttentionProvider,
    GeometricAttention,
    PlacementPolicy,
    Plan,
    attention_providers,
    make_attention,
)
from bila_sim.episode.run import ActionResult, Episode, EpisodeRejected, MotionOptions, act, approach_path, run_episode

__all__ = [
    "ATTENTION_ENTRY_POINTS", "ActionResult", "AttentionProvider", "ContactRecorder", "Episode", "EpisodeRejected",
    "GeometricAttention", "MotionOptions", "PlacementPolicy", "Plan", "act", "approach_path", "attention_providers",
    "derive_outcomes", "make_attention", "run_episode",
]
