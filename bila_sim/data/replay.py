"""Re-simulating stored episodes (``bila-sim replay``, the collision frame of ``show``).

A replay rebuilds the scene from the dataset's seed and the episode index,
checks that it is the stored model (XML) and the stored settled state, then
executes the stored plan and compares the events (pairs, steps, impulses) and
outcomes (kinds, instances, steps, causes and their evidence) with the stored
ones, at the precision the shard stores (float32). Agreement means the episode
is reproducible from what the shard holds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bila_sim.config import GeneratorConfig, config_from_dict
from bila_sim.data.generate import episode_rng
from bila_sim.data.shards import DatasetDir, EpisodeRecord
from bila_sim.episode.policy import Plan
from bila_sim.episode.run import ActionResult, act
from bila_sim.facts import ContactEvent, Outcome
from bila_sim.world.scene import HEAD_CAMERA, Scene, sample_scene


@dataclass
class ReplayReport:
    """Stored and replayed events and outcomes of one episode."""

    index: int
    model_matches: bool
    state_matches: bool
    stored_events: list[tuple]
    replayed_events: list[tuple]
    stored_outcomes: list[tuple]
    replayed_outcomes: list[tuple]

    @property
    def agrees(self) -> bool:
        return (self.model_matches and self.state_matches and self.stored_events == self.replayed_events
                and self.stored_outcomes == self.replayed_outcomes)

    def lines(self) -> list[str]:
        verdict = "events agree" if self.agrees else "events DIFFER"
        out = [f"episode {self.index}: {verdict} ({len(self.replayed_events)} contact events, "
               f"{len(self.replayed_outcomes)} outcomes)",
               f"  model XML matches: {self.model_matches}; settled state matches: {self.state_matches}"]
        if not self.model_matches:
            out.append("  the rebuilt model differs from the stored one: the code or assets changed since "
                       "generation (compare the git revision in the shard provenance)")
        if not self.agrees:
            out += [f"  stored outcomes:   {self.stored_outcomes}", f"  replayed outcomes: {self.replayed_outcomes}"]
        return out


def stored_plan(episode: EpisodeRecord) -> Plan:
    """The placement plan as the shard stores it."""
    x, y, z, yaw = (float(v) for v in episode.placement)
    return Plan(int(episode.placement_surface), np.array([x, y, z]), yaw,
                np.asarray(episode.placement_pixel, float), float(episode.placement_score),
                episode.placement_mode, episode.placement_map)


def rebuild(data: DatasetDir, index: int) -> tuple[Scene, EpisodeRecord, GeneratorConfig, bool]:
    """Episode ``index``'s scene set to the stored settled state, the stored episode, the config,
    and whether settling the rebuilt scene reproduced that state exactly."""
    episode = data.record(index)
    made_with = data.manifest["config"]
    # A dataset made before settling could stop at rest simulated the whole settle.
    config = config_from_dict({**made_with, "motion": {"stop_at_rest": False, **made_with.get("motion", {})}})
    scene = sample_scene(episode_rng(data.seed, index), config.scene)
    stored = np.asarray(episode.initial_qpos, float)
    same_state = bool(np.array_equal(scene.settled_qpos, stored))
    scene.settled_qpos = stored
    return scene, episode, config, same_state


def replay(data_dir: str | Path, index: int, observer: Callable[[Scene, int], None] | None = None
           ) -> ReplayReport:
    """Re-simulate episode ``index`` of the dataset in ``data_dir`` and compare."""
    data = DatasetDir(data_dir)
    scene, episode, config, state_matches = rebuild(data, index)
    try:
        model_matches = scene.spec.to_xml() == episode.model_xml
        watch = (lambda step: observer(scene, step)) if observer else None
        result: ActionResult = act(scene, stored_plan(episode), config.motion, watch)
    finally:
        scene.close()
    return ReplayReport(index, model_matches, state_matches, _events(episode.events), _events(result.events),
                        _outcomes(episode.outcomes), _outcomes(result.outcomes))


def _events(events: Iterable[ContactEvent]) -> list[tuple]:
    """What is compared of contact events: the pair, the steps and the impulse as stored (float32)."""
    return [(e.a, e.b, e.onset, e.offset, float(np.float32(e.impulse))) for e in events]


def _outcomes(outcomes: Iterable[Outcome]) -> list[tuple]:
    """What is compared of outcomes: kind, instances, step, cause, evidence and its impulse (float32)."""
    return [(o.kind, o.subject, o.object, o.step, o.cause, o.evidence, float(np.float32(o.impulse)))
            for o in outcomes]


def replay_frames(data_dir: str | Path, index: int, steps: Iterable[int]) -> tuple[ReplayReport, dict[int, np.ndarray]]:
    """Replay episode ``index`` and render the head camera's RGB at each of ``steps`` (those reached)."""
    wanted, frames = set(steps), {}

    def grab(scene: Scene, step: int) -> None:
        if step in wanted:
            frames[step] = scene.renderer.rgbd(scene.data, HEAD_CAMERA)[0]

    return replay(data_dir, index, grab), frames
