"""Futures: what a placement leads to under the robot's execution noise.

A stored episode is one sample of its future: the nominal plan, executed exactly. A
real arm does not place to better than a few millimetres, and the consequences of a
contact can hinge on them. A *rollout* executes the episode's plan moved by one draw
of the declared noise model (`FuturesOptions`: the placement's position and yaw, the
release height) from the same settled scene, physics only (no renders), stopped at
rest like the episode itself. Rollout 0 is the nominal plan without noise: it must
reproduce the stored outcome, which checks that the futures were made by the code
that made the episode.

Rollout ``r`` of episode ``k`` draws from ``SeedSequence(seed, spawn_key=(k, FUTURES_KEY, r))``,
so it is the same whoever runs it and however many rollouts are asked for: asking for
more later only adds rollouts. `future_facts` reduces a rollout's outcome list to the
facts whose probabilities the benchmark scores (`probabilities`). docs/futures.md argues
the noise model's defaults.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from bila_sim.episode.policy import Plan
from bila_sim.episode.run import EpisodeRejected, MotionOptions, act
from bila_sim.errors import ConfigError
from bila_sim.facts import (
    FIRST_OBSTACLE_ID,
    STATES,
    Outcome,
    is_collision,
    primary_interaction,
    touched_obstacles,
)
from bila_sim.language import Caption

FUTURES_KEY = 29_029
"""Middle spawn key of every rollout's SeedSequence, distinct from the episode's own (k,)."""

CONSEQUENCE_KINDS = (*STATES, "lands_on")
"""What a future's consequence facts are: a change of state of an instance, or the target landing on one."""


@dataclass(frozen=True)
class FuturesOptions:
    """The declared execution-noise model and how many rollouts `bila-sim futures` runs.

    Each rollout moves the planned placement by independent Gaussian draws: ``position_sd``
    (m) along each horizontal axis, ``yaw_sd`` (degrees) about the vertical, and the release
    height by ``release_sd`` (m; never below the surface). Noisy rollouts per episode:
    ``rollouts`` for the validation and test parts of the ``cam`` split (which hold those of
    ``caption`` and ``caption_mixed``), ``other_rollouts`` for those of the other splits,
    ``train_rollouts`` for the rest; an episode given none gets no futures at all, and one
    given some also gets rollout 0, the nominal plan."""

    rollouts: int = 8
    other_rollouts: int = 2
    train_rollouts: int = 0
    position_sd: float = 0.003
    yaw_sd: float = 2.0
    release_sd: float = 0.002

    def __post_init__(self) -> None:
        for name in ("rollouts", "other_rollouts", "train_rollouts"):
            if not 0 <= getattr(self, name) <= 256:
                raise ConfigError(f"futures.{name}={getattr(self, name)} must be in [0, 256]")
        for name, top in (("position_sd", 0.05), ("release_sd", 0.05), ("yaw_sd", 30.0)):
            if not 0.0 <= getattr(self, name) <= top:
                unit = "degrees" if name == "yaw_sd" else "m"
                raise ConfigError(f"futures.{name}={getattr(self, name)} must be in [0, {top}] {unit}")


def rollout_rng(seed: int, index: int, rollout: int) -> np.random.Generator:
    """The generator of rollout ``rollout`` of episode ``index`` of a dataset with base ``seed``."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(index, FUTURES_KEY, rollout)))


def draw_noise(rng: np.random.Generator, options: FuturesOptions) -> np.ndarray:
    """One draw of the execution noise: (dx, dy in m, dyaw in rad, d release height in m), float64."""
    dx, dy, dyaw, dz = rng.standard_normal(4)
    return np.array([dx * options.position_sd, dy * options.position_sd,
                     dyaw * math.radians(options.yaw_sd), dz * options.release_sd])


def rollout_noise(seed: int, index: int, rollout: int, options: FuturesOptions) -> np.ndarray:
    """The noise of rollout ``rollout`` of episode ``index``: zero for the nominal rollout 0."""
    if rollout == 0:
        return np.zeros(4)
    return draw_noise(rollout_rng(seed, index, rollout), options)


def noisy_plan(plan: Plan, motion: MotionOptions, noise: np.ndarray) -> tuple[Plan, MotionOptions]:
    """The plan and motion options as executed under ``noise`` (`draw_noise`): the placement moved
    and turned, the release height changed (kept within [0, 0.5] m)."""
    dx, dy, dyaw, dz = (float(v) for v in noise)
    moved = replace(plan, position=np.asarray(plan.position, float) + np.array([dx, dy, 0.0]),
                    yaw=float(plan.yaw) + dyaw)
    height = min(max(motion.release_height + dz, 0.0), 0.5)
    return moved, replace(motion, release_height=height)


@dataclass(frozen=True)
class Rollout:
    """What one rollout produced: ``status`` "ok", or the reason its physics was rejected (then no
    outcomes); the steps simulated."""

    index: int
    noise: np.ndarray
    status: str
    outcomes: tuple[Outcome, ...]
    steps: int

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def run_rollout(scene, plan: Plan, motion: MotionOptions, rollout: int, noise: np.ndarray) -> Rollout:
    """Execute ``plan`` moved by ``noise`` in ``scene`` from its settled state (physics only)."""
    moved, moved_motion = noisy_plan(plan, motion, noise)
    try:
        result = act(scene, moved, moved_motion)
    except EpisodeRejected as error:
        return Rollout(rollout, noise, error.reason, (), 0)
    return Rollout(rollout, noise, "ok", tuple(result.outcomes), result.steps)


@dataclass(frozen=True)
class FutureFacts:
    """What one rollout's outcome list says about the future, as the benchmark scores it."""

    collision: bool
    touched: frozenset[int]
    """Obstacles something touched (`bila_sim.facts.touched_obstacles`)."""
    primary: int
    """The obstacle of the primary interaction (the one every caption names); -1 when none."""
    consequences: frozenset[tuple[str, int, int]]
    """(kind, subject, object) of every change of state and landing; object -1 for states."""
    interactions: frozenset[tuple[str, int, int]] = frozenset()
    """(kind, subject, object) of every hit and knock: who touches what, which a caption's hit says."""

    @property
    def key(self) -> tuple:
        """What `stable` compares: the collision label, the touched obstacles, the primary obstacle and the
        consequence set (not who touched what)."""
        return self.collision, self.touched, self.primary, self.consequences


def future_facts(outcomes: Sequence[Outcome]) -> FutureFacts:
    """The facts of one rollout's outcomes."""
    primary = primary_interaction(list(outcomes))
    return FutureFacts(is_collision(outcomes), frozenset(touched_obstacles(outcomes)),
                       outcomes[primary].object if primary is not None else -1,
                       frozenset((o.kind, o.subject, o.object if o.kind == "lands_on" else -1)
                                 for o in outcomes if o.kind in CONSEQUENCE_KINDS),
                       frozenset((o.kind, o.subject, o.object) for o in outcomes if o.kind in ("hit", "knocks")))


PROBABILITY_KINDS = ("collision", "touched", "primary", "hit", "knocks", *CONSEQUENCE_KINDS)
"""The kinds of probability a future stores: p(collision) (subject and object -1), p(touched)
and p(primary) of each obstacle (subject the obstacle), p(hit) of each agent and obstacle and
p(knocks) of each pair of obstacles (subject, object), p(subject, kind[, object]) of the consequences."""


def fact_keys(facts: FutureFacts) -> set[tuple[str, int, int]]:
    """Every (kind, subject, object) fact of `PROBABILITY_KINDS` that holds in one rollout."""
    keys = {("touched", i, -1) for i in facts.touched} | set(facts.consequences) | set(facts.interactions)
    if facts.collision:
        keys.add(("collision", -1, -1))
    if facts.primary >= FIRST_OBSTACLE_ID:
        keys.add(("primary", facts.primary, -1))
    return keys


def probabilities(rollouts: Iterable[FutureFacts]) -> dict[tuple[str, int, int], float]:
    """How often each fact holds over ``rollouts`` (the noisy ones), in sorted key order; p(collision)
    is always present. Facts of no rollout are absent (probability 0)."""
    facts = list(rollouts)
    if not facts:
        return {}
    counts = Counter(key for f in facts for key in fact_keys(f))
    counts.setdefault(("collision", -1, -1), 0)
    return {key: counts[key] / len(facts) for key in sorted(counts)}


def stable(nominal: FutureFacts, rollouts: Iterable[FutureFacts]) -> bool:
    """Whether every rollout has the nominal's facts: the same collision label, touched obstacles,
    primary obstacle and consequence set (the future does not hinge on the noise; `FutureFacts.key`)."""
    return all(f.key == nominal.key for f in rollouts)


@dataclass(frozen=True, eq=False)
class Futures:
    """Every rollout of one episode (rollout 0 the nominal plan, then the noisy ones in order) and what
    they make likely: `probabilities` over the noisy rollouts whose physics was accepted, whether all of
    those have the nominal's facts (`stable`), and the hedged references that say so (`captions`)."""

    index: int
    rollouts: tuple[Rollout, ...]
    captions: tuple[Caption, ...] = ()
    """The references that say what the rollouts make likely, each outcome with its probability's band
    (`bila_sim.language.grammar.describe` with ``likelihood=`` `probabilities`); none without noisy rollouts."""

    @cached_property
    def noisy(self) -> tuple[Rollout, ...]:
        """The noisy rollouts whose physics was accepted: the samples of the distribution."""
        return tuple(r for r in self.rollouts[1:] if r.ok)

    @cached_property
    def facts(self) -> tuple[FutureFacts, ...]:
        """`future_facts` of every `noisy` rollout."""
        return tuple(future_facts(r.outcomes) for r in self.noisy)

    @property
    def nominal(self) -> FutureFacts:
        return future_facts(self.rollouts[0].outcomes)

    @cached_property
    def probabilities(self) -> dict[tuple[str, int, int], float]:
        return probabilities(self.facts)

    @property
    def stable(self) -> bool:
        """Whether there are noisy rollouts and every one has the nominal's facts."""
        return bool(self.noisy) and stable(self.nominal, self.facts)

    def p(self, kind: str, subject: int = -1, obj: int = -1) -> float:
        """The probability of one fact (0.0 when no noisy rollout has it; NaN without noisy rollouts)."""
        if not self.noisy:
            return math.nan
        return self.probabilities.get((kind, subject, obj), 0.0)
