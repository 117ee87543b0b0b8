"""Foresight by simulation: how risky each candidate placement of a scene is under the execution noise.

The policy draws candidate placements and picks one by attention (`bila_sim.episode.policy`); a
stored episode then shows one future of the one it picked. Here every candidate is executed ``R``
times from the same settled scene, each time moved by one draw of the declared noise model
(`bila_sim.episode.futures.FuturesOptions`, what `bila-sim futures` uses), so each candidate gets
a distribution of futures and from it a risk (`Risk`): p(collision), p(a major consequence: an
obstacle tips over, falls off or rolls) and the expected number of obstacles touched. The safest
candidate (`safest`) is what a robot that could simulate before acting would choose: the
foresee policy of the closed-loop comparison (``benchmarks/closed_loop.py``).

Everything random is keyed: candidate ``c`` (1 to M) of episode ``k`` is the policy's draw of one
candidate from ``SeedSequence(seed, spawn_key=(k, FORESEE_KEY, c))`` (`candidate_rng`,
`draw_candidates`) and its rollout ``r`` the noise drawn from ``SeedSequence(seed, spawn_key=(k,
FORESEE_KEY, c, r))`` (`candidate_noise`), so a result depends neither on the order of the work nor
on how many candidates or rollouts were asked for: asking for more adds some and keeps the rest.
Physics only: nothing is rendered.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from bila_sim.episode.futures import FutureFacts, FuturesOptions, Rollout, draw_noise, future_facts, run_rollout
from bila_sim.episode.policy import Candidates, PlacementPolicy, Plan
from bila_sim.episode.run import MotionOptions
from bila_sim.errors import ConfigError
from bila_sim.facts import FIRST_OBSTACLE_ID
from bila_sim.world.cameras import CameraInfo, camera_info
from bila_sim.world.scene import HEAD_CAMERA, Scene

FORESEE_KEY = 29_008
"""Middle spawn key of foresight's generators, distinct from an episode's own (k,) and the futures' key."""

STORED = 0
"""The candidate number of an episode's stored plan in `candidate_noise`; the policy's candidates are 1 to M."""

MAJOR_KINDS = ("tips_over", "falls_off", "rolls")
"""Consequences that count as major when an obstacle undergoes them (a pushed or landed-on obstacle is
displaced, not upset)."""


def candidate_rng(seed: int, index: int, candidate: int) -> np.random.Generator:
    """The generator of candidate placement ``candidate`` (1 to M) of episode ``index`` (dataset base ``seed``)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, FORESEE_KEY, candidate)))


def draw_candidates(policy: PlacementPolicy, scene: Scene, seed: int, index: int, count: int) -> Candidates:
    """Candidates 1 to ``count`` of episode ``index``: each one the policy's own draw of a single candidate
    (`PlacementPolicy.sample_candidates`) from its `candidate_rng`."""
    if count < 1:
        raise ConfigError(f"{count} candidates asked for: ask for at least 1")
    drawn = [policy.sample_candidates(scene, candidate_rng(seed, index, c), 1) for c in range(1, count + 1)]
    return Candidates(np.concatenate([d.surface for d in drawn]), np.concatenate([d.xy for d in drawn]),
                      np.concatenate([d.z for d in drawn]), np.concatenate([d.yaw for d in drawn]), drawn[0].half)


def candidate_noise(seed: int, index: int, candidate: int, rollout: int, options: FuturesOptions) -> np.ndarray:
    """The execution noise of rollout ``rollout`` (1 to R) of candidate ``candidate`` of episode ``index``."""
    if candidate < 0 or rollout < 1:
        raise ValueError(f"candidate {candidate}, rollout {rollout}: candidates count from 0, rollouts from 1")
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, FORESEE_KEY, candidate, rollout)))
    return draw_noise(rng, options)


def head_camera(scene: Scene) -> CameraInfo:
    """The head camera's pinhole model in the scene's settled state, without rendering anything."""
    scene.reset()
    size = scene.options.image_size
    return camera_info(scene.model, scene.data, HEAD_CAMERA, size, size)


def is_major(facts: FutureFacts) -> bool:
    """Whether some obstacle tips over, falls off or rolls in this future."""
    return any(kind in MAJOR_KINDS and subject >= FIRST_OBSTACLE_ID for kind, subject, _ in facts.consequences)


@dataclass(frozen=True, eq=False)
class Risk:
    """One candidate placement and what its noisy rollouts did: ``candidate`` its number (`STORED` for the
    episode's own plan), the risk measured over the rollouts whose physics was accepted (NaN without any)."""

    candidate: int
    plan: Plan
    rollouts: tuple[Rollout, ...]

    @cached_property
    def facts(self) -> tuple[FutureFacts, ...]:
        return tuple(future_facts(r.outcomes) for r in self.rollouts if r.ok)

    @property
    def rejected(self) -> int:
        """Rollouts whose physics was rejected (`bila_sim.episode.run.EpisodeRejected`): not counted."""
        return sum(not r.ok for r in self.rollouts)

    def _mean(self, values: Iterable[float]) -> float:
        values = list(values)
        return sum(values) / len(values) if values else math.nan

    @property
    def p_collision(self) -> float:
        return self._mean(float(f.collision) for f in self.facts)

    @property
    def p_major(self) -> float:
        """p(some obstacle tips over, falls off or rolls)."""
        return self._mean(float(is_major(f)) for f in self.facts)

    @property
    def touched(self) -> float:
        """The expected number of obstacles touched."""
        return self._mean(float(len(f.touched)) for f in self.facts)

    @property
    def key(self) -> tuple[float, float, float, int]:
        """What `safest` minimises: p(collision), then p(major), then the obstacles touched, then the
        candidate number (a candidate without accepted rollouts sorts last)."""
        if not self.facts:
            return (math.inf, math.inf, math.inf, self.candidate)
        return (self.p_collision, self.p_major, self.touched, self.candidate)


def simulate(scene: Scene, candidate: int, plan: Plan, motion: MotionOptions, noises: Sequence[np.ndarray],
             tick: Callable[[], None] | None = None) -> Risk:
    """Execute ``plan`` once under each of ``noises`` from the scene's settled state (physics only)."""
    rollouts = []
    for r, noise in enumerate(noises, 1):
        rollouts.append(run_rollout(scene, plan, motion, r, noise))
        if tick is not None:
            tick()
    return Risk(candidate, plan, tuple(rollouts))


def safest(risks: Iterable[Risk]) -> Risk | None:
    """The candidate of least risk (`Risk.key`) among those with accepted rollouts; None if none has any."""
    known = [r for r in risks if r.facts]
    return min(known, key=lambda r: r.key) if known else None
