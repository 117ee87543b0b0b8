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
from types import SimpleNamespace

import numpy as np

from bila_sim.config import GeneratorConfig, config_from_dict
from bila_sim.data.generate import episode_rng
from bila_sim.data.shards import DatasetDir, DatasetError, EpisodeRecord
from bila_sim.episode.futures import noisy_plan, rollout_noise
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
    rollout: int | None = None
    """The rollout of the episode's futures replayed; None for the episode itself."""

    @property
    def agrees(self) -> bool:
        return (self.model_matches and self.state_matches and self.stored_events == self.replayed_events
                and self.stored_outcomes == self.replayed_outcomes)

    def lines(self) -> list[str]:
        if self.rollout is None:
            verdict = "events agree" if self.agrees else "events DIFFER"
            what = f"episode {self.index}: {verdict} ({len(self.replayed_events)} contact events, "
        else:
            verdict = "outcomes agree" if self.agrees else "outcomes DIFFER"
            what = f"episode {self.index}, rollout {self.rollout}: {verdict} ("
        out = [f"{what}{len(self.replayed_outcomes)} outcomes)",
               f"  model XML matches: {self.model_matches}; settled state matches: {self.state_matches}"]
        if not self.model_matches:
            out.append("  the rebuilt model differs from the stored one: the code or assets changed since "
                       "generation (compare the git revision in the shard provenance)")
        if not self.agrees:
            out += [f"  stored outcomes:   {self.stored_outcomes}", f"  replayed outcomes: {self.replayed_outcomes}"]
        return out


PLAN_FIELDS = ("placement", "placement_surface", "placement_pixel", "placement_score", "placement_mode",
               "placement_map")
"""The `EpisodeRecord` fields a plan is rebuilt from (`stored_plan`)."""


def stored_plan(episode: EpisodeRecord | SimpleNamespace) -> Plan:
    """The placement plan as the shard stores it (from a record, or a namespace of `PLAN_FIELDS`)."""
    x, y, z, yaw = (float(v) for v in episode.placement)
    return Plan(int(episode.placement_surface), np.array([x, y, z]), yaw,
                np.asarray(episode.placement_pixel, float), float(episode.placement_score),
                episode.placement_mode, episode.placement_map)


def made_with(data: DatasetDir) -> GeneratorConfig:
    """The configuration the dataset was generated with."""
    made = data.manifest["config"]
    # A dataset made before settling could stop at rest simulated the whole settle.
    return config_from_dict({**made, "motion": {"stop_at_rest": False, **made.get("motion", {})}})


def settled_scene(seed: int, index: int, config: GeneratorConfig, stored_qpos: np.ndarray) -> tuple[Scene, bool]:
    """Episode ``index``'s scene set to its stored settled state, and whether settling the rebuilt scene
    reproduced that state exactly."""
    scene = sample_scene(episode_rng(seed, index), config.scene)
    stored = np.asarray(stored_qpos, float)
    same_state = bool(np.array_equal(scene.settled_qpos, stored))
    scene.settled_qpos = stored
    return scene, same_state


def rebuild(data: DatasetDir, index: int) -> tuple[Scene, EpisodeRecord, GeneratorConfig, bool]:
    """Episode ``index``'s scene set to the stored settled state, the stored episode, the config,
    and whether settling the rebuilt scene reproduced that state exactly."""
    episode = data.record(index)
    config = made_with(data)
    scene, same_state = settled_scene(data.seed, index, config, episode.initial_qpos)
    return scene, episode, config, same_state


def replay(data_dir: str | Path, index: int, observer: Callable[[Scene, int], None] | None = None,
           rollout: int | None = None) -> ReplayReport:
    """Re-simulate episode ``index`` of the dataset in ``data_dir`` and compare; with ``rollout``, that
    rollout of its futures (`bila_sim.data.futures`), whose outcomes are compared without impulses (the
    futures do not store a rollout's contact events)."""
    data = DatasetDir(data_dir)
    scene, episode, config, state_matches = rebuild(data, index)
    plan, motion = stored_plan(episode), config.motion
    if rollout is not None:
        futures = episode.futures
        if futures is None or not 0 <= rollout < len(futures.rollouts):
            have = f"rollouts 0 to {len(futures.rollouts) - 1}" if futures else "no futures"
            scene.close()
            raise DatasetError(f"episode {index} has {have}: ask for one of those, or run `bila-sim futures "
                               f"{data_dir} --rollouts K` first")
        plan, motion = noisy_plan(plan, motion, rollout_noise(data.seed, index, rollout, config.futures))
    try:
        model_matches = scene.spec.to_xml() == episode.model_xml
        watch = (lambda step: observer(scene, step)) if observer else None
        result: ActionResult = act(scene, plan, motion, watch)
    finally:
        scene.close()
    if rollout is not None:
        stored = futures.rollouts[rollout].outcomes
        return ReplayReport(index, model_matches, state_matches, [], [], rollout_outcomes(stored),
                            rollout_outcomes(result.outcomes), rollout)
    return ReplayReport(index, model_matches, state_matches, _events(episode.events), _events(result.events),
                        _outcomes(episode.outcomes), _outcomes(result.outcomes))


def rollout_outcomes(outcomes: Iterable[Outcome]) -> list[tuple]:
    """What a futures file keeps of outcomes: kind, instances, step, cause and evidence."""
    return [(o.kind, o.subject, o.object, o.step, o.cause, o.evidence) for o in outcomes]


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
