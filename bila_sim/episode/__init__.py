"""One episode: plan a placement from an attention map, execute it, turn contacts into outcomes."""

from bila_sim.episode.events import ContactRecorder, derive_outcomes
from bila_sim.episode.futures import FutureFacts, Futures, FuturesOptions, Rollout, future_facts, run_rollout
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
    # futures under the execution noise (bila_sim/episode/futures.py, docs/futures.md)
    "FutureFacts", "Futures", "FuturesOptions", "Rollout", "future_facts", "run_rollout",
    # the dm_env task (bila_sim/episode/task.py, docs/loading.md), imported on first use: it needs dm_env
    "PlacementTask", "placement_reward", "plan_from_pixel",
]

_TASK = ("PlacementTask", "placement_reward", "plan_from_pixel")


def __getattr__(name: str):
    if name in _TASK:  # `import bila_sim` stays free of dm_env and dm_control
        from bila_sim.episode import task

        return getattr(task, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
