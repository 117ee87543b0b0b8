"""Hand-made situations for caption tests: outcome lists and things, without a simulation.

Importable from every test folder (pytest puts ``tests/`` on the path for its
conftest). The grammar needs the scene's geometry (`bila_sim.facts.Thing`) to
choose its spatial words; these give a plain, unambiguous layout.
"""

from __future__ import annotations

import numpy as np

from bila_sim.facts import AGENTS, FIRST_OBSTACLE_ID, TARGET_ID, Outcome, Thing
from bila_sim.world import catalog


def things_of(names: dict[int, str], seed: int = 0) -> tuple[Thing, ...]:
    """The target in the hand and the obstacles spread over the board, all visible, 15 cm apart in x."""
    rng = np.random.default_rng(seed)
    out = [Thing(TARGET_ID, names[TARGET_ID], (-0.8, 0.0, 0.7), -1, float("inf"), 0, (-0.8, 0.7, 0.0))]
    for k, i in enumerate(sorted(i for i in names if i >= FIRST_OBSTACLE_ID)):
        x, z = -0.4 + 0.15 * k, float(rng.uniform(0.7, 1.1))  # the board's x, y are the camera's x, z
        out.append(Thing(i, names[i], (x, 0.1, z), 0, float(rng.uniform(0.0, 0.2)), 900, (x, z, 0.0)))
    return tuple(out)


def with_evidence(outcomes: list[Outcome], impulse: float = 0.5) -> list[Outcome]:
    """The outcomes with every cause evidenced (as the simulator records it when contacts show it)."""
    return [Outcome(o.kind, o.subject, o.object, o.step, o.cause, 0 if o.cause >= 0 else -1,
                    impulse if o.cause >= 0 else 0.0, o.speed) for o in outcomes]


def _jolt(rng: np.random.Generator) -> float:
    """A struck object's speed change (m/s), from still to a hard knock."""
    return float(rng.choice([0.0, 0.02, 0.15, 0.3, 0.9]))


def random_episode(rng: np.random.Generator) -> tuple[list[Outcome], dict[int, str]]:
    """A valid outcome list, built by `derive_outcomes`' rules: hits and knocks in time order
    (a knock only from an obstacle the robot reached, to one it had not), maybe a lands_on,
    then at most one change of state per reached obstacle and for the target."""
    pool = [o.name for o in catalog.obstacles()][: int(rng.integers(3, 26))]  # small pools repeat types
    ids = list(range(FIRST_OBSTACLE_ID, FIRST_OBSTACLE_ID + int(rng.integers(1, 8))))
    destination = catalog.DESTINATIONS[int(rng.integers(len(catalog.DESTINATIONS)))].name
    target = catalog.targets()[int(rng.integers(len(catalog.targets())))].name
    names = {1: destination, 2: "hand", 3: "forearm", 4: target,
             **{i: pool[int(rng.integers(len(pool)))] for i in ids}}
    outcomes: list[Outcome] = []
    first_touch: dict[int, int] = {}
    for step in range(int(rng.integers(0, 7))):
        untouched = [i for i in ids if i not in first_touch]
        if first_touch and untouched and rng.random() < 0.4:
            mover = sorted(first_touch)[int(rng.integers(len(first_touch)))]
            struck = untouched[int(rng.integers(len(untouched)))]
            first_touch[struck] = len(outcomes)
            outcomes.append(Outcome("knocks", mover, struck, step, first_touch[mover], speed=_jolt(rng)))
            continue
        agent, other = AGENTS[int(rng.integers(3))], ids[int(rng.integers(len(ids)))]
        if any(o.kind == "hit" and (o.subject, o.object) == (agent, other) for o in outcomes):
            continue
        first_touch.setdefault(other, len(outcomes))
        outcomes.append(Outcome("hit", agent, other, step, -1, speed=_jolt(rng)))
    if rng.random() < 0.3:
        under = ids[int(rng.integers(len(ids)))]
        hit = next((i for i, o in enumerate(outcomes) if o.kind == "hit" and o.subject == TARGET_ID
                    and o.object == under), -1)
        first_touch.setdefault(under, len(outcomes))
        outcomes.append(Outcome("lands_on", TARGET_ID, under, 9, hit))
    target_cause = next((i for i, o in enumerate(outcomes) if o.subject == TARGET_ID), -1)
    for body in sorted({TARGET_ID, *first_touch}):
        kinds = ["tips_over", "falls_off", "rolls"] + ([] if body == TARGET_ID else ["pushed"])
        kind = (kinds + ["none", "none"])[int(rng.integers(len(kinds) + 2))]
        if kind != "none":
            cause = target_cause if body == TARGET_ID else first_touch[body]
            outcomes.append(Outcome(kind, body, 1 if kind == "falls_off" else -1, 50, cause))
    return outcomes, names


PROBABILITIES = (0.1, 0.29, 0.3, 0.45, 0.59, 0.6, 0.75, 0.89, 0.9, 1.0)
"""Probabilities on both sides of every band's limit (`bila_sim.language.bands`)."""


def random_likelihood(outcomes: list[Outcome], rng: np.random.Generator,
                      ids: list[int] | None = None) -> dict[tuple[str, int, int], float]:
    """A likelihood (as `bila_sim.episode.futures.Futures.probabilities` keys it) for an episode's
    outcomes: each outcome's key a probability from `PROBABILITIES`, p(collision) at least that of
    any touch, and maybe a consequence of one of ``ids`` that the outcomes lack."""
    likelihood: dict[tuple[str, int, int], float] = {}
    for o in outcomes:
        if o.kind in ("hit", "knocks", "lands_on"):
            key = (o.kind, o.subject, o.object)
        else:
            key = (o.kind, o.subject, -1)
        likelihood[key] = float(rng.choice(PROBABILITIES))
    touched = [p for (kind, _, _), p in likelihood.items() if kind in ("hit", "lands_on")]
    likelihood[("collision", -1, -1)] = max([*touched, float(rng.choice(PROBABILITIES))])
    if ids and rng.random() < 0.5:
        kind = str(rng.choice(["tips_over", "falls_off", "rolls", "pushed"]))
        likelihood.setdefault((kind, int(rng.choice(ids)), -1), float(rng.choice(PROBABILITIES)))
    return likelihood
