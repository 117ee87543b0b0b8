"""Splits: which episodes train, validate and test each model, nested so that none leaks.

A captioner reads the features of a frozen CAM, so a captioner's evaluation
episode must never be one the CAM was trained on: each captioning split is
*nested* in the CAM split whose model feeds it (`PIPELINES`): its train, val
and test parts are subsets of that CAM split's train, val and test parts.

All parts come in the paper's proportions 4186 : 474 : 657 (of 5317), stratified
(`stratified`: each stratum spread evenly over the parts, exact totals by largest
remainder). Each nested pair is built inner part first (`nested`): the
captioning split is cut exactly, then the CAM split's remaining episodes are
cut so that each CAM part's total stays that of the proportions over the whole
CAM split (within one episode where largest remainder is not monotone):

* ``caption``: the first ``captioned`` collision episodes by index (all of
  them when that count is not set), by (room, destination), as in the paper;
* ``cam``: every episode, by (room, destination, collision); ``caption`` is
  nested in it;
* ``caption_mixed``: safe and collision episodes, every episode up to the last
  ``caption`` one, each in its ``cam`` part (so it is nested in ``cam``, and
  ``caption`` in it): the split that measures saying "no collision" when none
  happens;
* ``cam_unseen_room`` / ``unseen_room``: the held-out room is the whole test
  set (every episode of it / its ``caption`` episodes); train and val from the
  other rooms, the captioning parts nested in the CAM parts;
* ``cam_unseen_objects`` / ``unseen_objects``: episodes with a held-out
  obstacle type are the test set, and no train or val scene holds one.

Each episode is its own scene (its own seed), so no scene can leak across
splits. docs/schema.md describes the same.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Callable, Hashable
from dataclasses import dataclass

import numpy as np

from bila_sim.errors import ConfigError

PROPORTIONS = (4186, 474, 657)
PARTS = ("train", "val", "test")
SPLIT_SEED_KEY = 7_777
"""Spawn key of the split shuffle's SeedSequence, distinct from every episode index."""

PIPELINES = {"caption": "cam", "caption_mixed": "cam", "unseen_room": "cam_unseen_room",
             "unseen_objects": "cam_unseen_objects"}
"""Captioning split -> the CAM split whose model feeds it: train the CAM on that split's
train part, and the captioner's val and test episodes are none of the CAM's training ones."""

COLLISION_ONLY = ("caption", "unseen_room", "unseen_objects")
"""The splits that hold collision episodes only (the paper's captioning splits)."""


@dataclass(frozen=True)
class EpisodeInfo:
    """What the splits need to know of an episode."""

    index: int
    collision: bool
    room: str
    destination: str
    obstacles: tuple[str, ...]


Key = Callable[[EpisodeInfo], Hashable]


def _allocate(total: int, weights: tuple[int, ...]) -> list[int]:
    """Split ``total`` into integer parts proportional to ``weights`` (largest remainder)."""
    raw = np.array(weights, float) / sum(weights) * total if sum(weights) else np.zeros(len(weights))
    counts = np.floor(raw).astype(int)
    for i in np.argsort(-(raw - counts), kind="stable")[: total - counts.sum()]:
        counts[i] += 1
    return counts.tolist()


def stratified(episodes: list[EpisodeInfo], weights: tuple[int, ...], key: Key, rng: np.random.Generator
               ) -> list[list[int]]:
    """Partition episode indices by ``weights``, each stratum (``key``) split alike.

    Every stratum's members are shuffled and spread evenly over [0, 1) (with a
    random phase); all episodes are then ordered by that position and cut at the
    exact totals. So each stratum lands in each part within one episode of its
    proportional share, and the totals are exact.
    """
    strata: dict[Hashable, list[int]] = defaultdict(list)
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


def nested(inner: list[EpisodeInfo], outer: list[EpisodeInfo], weights: tuple[int, ...], inner_key: Key,
           outer_key: Key, rng: np.random.Generator) -> tuple[list[list[int]], list[list[int]]]:
    """Parts of ``inner`` (a subset of ``outer``) and of ``outer``, each inner part inside the outer one.

    The inner parts are cut exactly (`stratified`); the outer episodes not in
    ``inner`` then fill each outer part up to its total for ``weights`` over all
    of ``outer``. Where largest remainder gives the inner set more of a part
    than the whole (it is not monotone, rarely, for tiny leftovers), the
    leftovers are cut by ``weights`` themselves instead.
    """
    inner_parts = stratified(inner, weights, inner_key, rng)
    members = {e.index for e in inner}
    rest = [e for e in outer if e.index not in members]
    fill = [total - len(part) for total, part in zip(_allocate(len(outer), weights), inner_parts, strict=True)]
    if min(fill) < 0:
        fill = _allocate(len(rest), weights)
    rest_parts = stratified(rest, tuple(fill), outer_key, rng)
    return inner_parts, [sorted(a + b) for a, b in zip(inner_parts, rest_parts, strict=True)]


def _held_out(inner: list[EpisodeInfo], outer: list[EpisodeInfo], held: Callable[[EpisodeInfo], bool],
              rng: np.random.Generator, inner_key: Key, outer_key: Key) -> tuple[dict, dict]:
    """A captioning split and its CAM split whose test sets are the ``held`` episodes; train and val
    (of the others, nested) in the paper's 4186 : 474."""
    inner_parts, outer_parts = nested([e for e in inner if not held(e)], [e for e in outer if not held(e)],
                                      PROPORTIONS[:2], inner_key, outer_key, rng)
    return ({"train": inner_parts[0], "val": inner_parts[1], "test": [e.index for e in inner if held(e)]},
            {"train": outer_parts[0], "val": outer_parts[1], "test": [e.index for e in outer if held(e)]})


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
    by_kind = lambda e: (e.room, e.destination, e.collision)  # noqa: E731
    caption, cam = nested(colliding, episodes, PROPORTIONS, by_scene, by_kind, rng)
    out = {"caption": dict(zip(PARTS, caption, strict=True)), "cam": dict(zip(PARTS, cam, strict=True))}
    last = max((e.index for e in colliding), default=-1)
    out["caption_mixed"] = {part: [i for i in members if i <= last] for part, members in out["cam"].items()}
    out["unseen_room"], out["cam_unseen_room"] = _held_out(
        colliding, episodes, lambda e: e.room == unseen_room, rng, by_scene, by_kind)
    held = set(unseen_obstacles)
    out["unseen_objects"], out["cam_unseen_objects"] = _held_out(
        colliding, episodes, lambda e: bool(held & set(e.obstacles)), rng, by_scene, by_kind)
    return out


def leaks(splits: dict[str, dict[str, list[int]]]) -> list[str]:
    """What breaks the nesting of `PIPELINES` in ``splits``: one line per captioning part not inside
    its CAM part (naming up to three of the episodes out of place); empty when nothing leaks."""
    out = []
    for caption, cam in PIPELINES.items():
        for part in PARTS:
            if stray := sorted(set(splits[caption][part]) - set(splits[cam][part]))[:3]:
                out.append(f"{caption}/{part} holds episodes outside {cam}/{part}: {stray}")
    return out
