"""Splits: which episodes train, validate and test each model.

All splits are stratified by (room, destination), in the paper's proportions
4186 : 474 : 657 (of 5317), with exact totals (largest remainder over strata):

* ``caption``: collision episodes only, as in the paper (the first
  ``captioned`` of them by episode index when that count is set);
* ``cam``: every episode, safe and colliding, also stratified by collision;
* ``unseen_room``: caption episodes; the held-out room is the whole test set;
* ``unseen_objects``: caption episodes; those with a held-out obstacle type
  are the test set, and no training or validation scene contains one.

Each episode is its own scene (its own seed), so no scene can leak across
splits.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from bila_sim.errors import ConfigError

PROPORTIONS = (4186, 474, 657)
PARTS = ("train", "val", "test")
SPLIT_SEED_KEY = 7_777
"""Spawn key of the split shuffle's SeedSequence, distinct from every episode index."""


@dataclass(frozen=True)
class EpisodeInfo:
    """What the splits need to know of an episode."""

    index: int
    collision: bool
    room: str
    destination: str
    obstacles: tuple[str, ...]


def _allocate(total: int, weights: tuple[int, ...]) -> list[int]:
    """Split ``total`` into integer parts proportional to ``weights`` (largest remainder)."""
    raw = np.array(weights, float) / sum(weights) * total
    counts = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - counts), kind="stable")[: total - counts.sum()]:
        counts[i] += 1
    return counts.tolist()


def stratified(episodes: list[EpisodeInfo], weights: tuple[int, ...], key, rng: np.random.Generator
               ) -> list[list[int]]:
    """Partition episode indices by ``weights``, each stratum (``key``) split alike.

    Every stratum's members are shuffled and spread evenly over [0, 1) (with a
    random phase); all episodes are then ordered by that position and cut at the
    exact totals. So each stratum lands in each part within one episode of its
    proportional share, and the totals are exact.
    """
    strata: dict[tuple, list[int]] = defaultdict(list)
    for e in episodes:
        strata[key(e)].append(e.index)
    positions = []
    for k in sorted(strata):
        members = rng.permutation(strata[k])
        phase = rng.random()
        positions.extend(((rank + phase) / len(members), int(i)) for rank, i in enumerate(members))
    order = [i for _, i in sorted(positions)]
    parts, start = [], 0
    for count in _allocate(len(order), weights):
        parts.append(sorted(order[start:start + count]))
        start += count
    return parts


def make_splits(episodes: list[EpisodeInfo], seed: int, captioned: int | None, unseen_room: str,
                unseen_obstacles: tuple[str, ...]) -> dict[str, dict[str, list[int]]]:
    """Every split of ``episodes`` (sorted by index), as {split: {part: [episode indices]}}."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SPLIT_SEED_KEY,)))
    episodes = sorted(episodes, key=lambda e: e.index)
    colliding = [e for e in episodes if e.collision]
    if captioned is not None:
        if len(colliding) < captioned:
            raise ConfigError(f"only {len(colliding)} collision episodes for the {captioned} captioned "
                              "ones asked for; generate more episodes or raise policy.risk_mix")
        colliding = colliding[:captioned]
    by_scene = lambda e: (e.room, e.destination)  # noqa: E731
    out = {"caption": dict(zip(PARTS, stratified(colliding, PROPORTIONS, by_scene, rng), strict=True)),
           "cam": dict(zip(PARTS, stratified(episodes, PROPORTIONS,
                                              lambda e: (e.room, e.destination, e.collision), rng),
                           strict=True))}
    seen_room = [e for e in colliding if e.room != unseen_room]
    train, val = stratified(seen_room, PROPORTIONS[:2], by_scene, rng)
    out["unseen_room"] = {"train": train, "val": val,
                          "test": [e.index for e in colliding if e.room == unseen_room]}
    held = set(unseen_obstacles)
    seen = [e for e in colliding if not held & set(e.obstacles)]
    train, val = stratified(seen, PROPORTIONS[:2], by_scene, rng)
    out["unseen_objects"] = {"train": train, "val": val,
                             "test": [e.index for e in colliding if held & set(e.obstacles)]}
    return out
