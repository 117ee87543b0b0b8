"""The rules that learn nothing, decided once per episode, and the hard split they define.

Three rules, each from inputs stored before the placement is executed:

* the *placement-mode prior*: the policy drew its "high" attention mode (a risky placement) or
  its "low" one, known before acting (`bila_sim.PlacementPolicy`): collision iff "high";
* the *overlap rule*: the obstacles on whose pixels of the head camera's segmentation the planned
  placement's map (the target's planned box projected into the image) falls are touched, the one
  under most of the map first; collision iff any (the CAM report's overlap rule; with true names
  it is the base rates' ``geometric`` row);
* the *swept-volume rule* (`bila_model.experiments.swept`): the obstacles whose back-projected depth
  points the target's box meets along its approach.

`read_rules` reads what they need of a split's episodes in one pass over the shards (with the crop
of the obstacle the overlap rule picks, for its perceived name). The *hard split* of a test split
(`hard_reasons`) is its episodes where one of the rules gets the nominal (stored) outcome wrong (the
collision label, or in a colliding episode the primary obstacle: the instance of the primary
interaction, `bila_sim.language.primary_object`'s), or where the future hinges on the noise:
`HARD_P` [0] <= p(collision) <= `HARD_P` [1] over the noisy rollouts.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from bila_model.experiments.perceived import obstacle_crop
from bila_model.experiments.swept import SweptResult, swept_obstacles
from bila_sim import DatasetDir, Outcome, is_collision
from bila_sim.facts import primary_interaction

SWEPT_MARGIN = 0.005
"""Metres the swept volume is grown by: about the depth's millimetre steps and the catalogue box's
rounding, chosen among 0, 5, 10 and 20 mm on the training and validation episodes of the cam split
(never on a test split)."""
HARD_P = (0.2, 0.8)
"""p(collision) in this closed range puts an episode in the hard split."""
HARD_REASONS = ("mode_prior", "overlap", "swept", "uncertain")
"""Why an episode is hard: which rule gets its nominal outcome wrong, or that its collision is uncertain."""
RULE_FIELDS = ("depth", "segmentation", "rgb", "head_intrinsics", "head_extrinsics", "placement", "placement_map",
               "placement_mode", "target", "destination", "instances")


def overlap_weights(placement_map: np.ndarray, segmentation: np.ndarray, obstacles: Sequence[int]) -> dict[int, float]:
    """The placement map's total on each obstacle's pixels (instance id -> weight)."""
    return {i: float(placement_map[segmentation == i].sum()) for i in obstacles}


def first_by_weight(weights: dict[int, float]) -> int | None:
    """The instance carrying the most weight (the lowest id of a tie); None when none carries any."""
    best = max(weights, key=lambda i: (weights[i], -i), default=None)
    return None if best is None or weights[best] == 0 else best


def overlap_obstacle(placement_map: np.ndarray, segmentation: np.ndarray, obstacles: dict[int, str]) -> str | None:
    """The catalogue name of the obstacle whose pixels carry the most of the placement map (``None`` when no
    obstacle pixel has any): the geometric rule, reading names from the segmentation ids."""
    best = first_by_weight(overlap_weights(placement_map, segmentation, list(obstacles)))
    return None if best is None else obstacles[best]


@dataclass(frozen=True)
class RuleView:
    """What the rules decide of one episode, and the crop of the obstacle the overlap rule picks."""

    index: int
    mode: str
    overlap: dict[int, float]
    """Obstacle instance id -> the placement map's weight on its pixels (`overlap_weights`)."""
    swept: SweptResult
    names: dict[int, str]
    crop: np.ndarray | None
    """`bila_model.experiments.perceived.obstacle_crop` of `overlap_first`; None without one."""

    @property
    def overlap_first(self) -> int | None:
        return first_by_weight(self.overlap)

    @property
    def overlap_touched(self) -> set[int]:
        return {i for i, w in self.overlap.items() if w > 0}


def read_rules(data_dir: str | Path, indices: Sequence[int], margin: float = SWEPT_MARGIN,
               progress: bool = True) -> dict[int, RuleView]:
    """The `RuleView` of each episode ``indices`` of the dataset, from its shards (the swept box released
    at the dataset's ``motion.release_height``)."""
    data = DatasetDir(data_dir)
    release = float(data.manifest["config"]["motion"]["release_height"])
    wanted, out = set(indices), {}
    bar = tqdm(total=len(wanted), unit="ep", desc="rules", disable=not progress)
    for k, f in data.read_episodes(wanted, RULE_FIELDS):
        obstacles = {i.id: i for i in f["instances"] if i.role == "obstacle"}
        weights = overlap_weights(f["placement_map"], f["segmentation"], list(obstacles))
        first = first_by_weight(weights)
        box = obstacles[first].box if first is not None else None
        crop = obstacle_crop(f["rgb"], f["segmentation"], first, box) if box is not None else None
        swept = swept_obstacles(f["depth"], f["segmentation"], f["head_intrinsics"], f["head_extrinsics"],
                                f["placement"], f["target"], f["destination"], release, margin)
        out[k] = RuleView(k, f["placement_mode"], weights, swept, {i.id: i.name for i in f["instances"]}, crop)
        bar.update(1)
    bar.close()
    return out


def primary_instance(outcomes: Sequence[Outcome]) -> int | None:
    """The obstacle instance of the primary interaction (the one every caption names); None when none."""
    i = primary_interaction(list(outcomes))
    return None if i is None else outcomes[i].object


def _wrong(collides: bool, first: int | None, outcomes: Sequence[Outcome]) -> bool:
    """Whether a rule that predicts ``collides`` with ``first`` as its primary obstacle misses the nominal outcome."""
    truth = is_collision(outcomes)
    return collides != truth or (truth and first != primary_instance(outcomes))


def hard_reasons(view: RuleView, outcomes: Sequence[Outcome], p_collision: float | None) -> list[str]:
    """Why the episode is in the hard split (`HARD_REASONS`, in that order; empty: it is not);
    ``p_collision`` is over its noisy rollouts, None without futures."""
    truth = is_collision(outcomes)
    reasons = []
    if (view.mode == "high") != truth:
        reasons.append("mode_prior")
    if _wrong(view.overlap_first is not None, view.overlap_first, outcomes):
        reasons.append("overlap")
    if _wrong(view.swept.collision, view.swept.first, outcomes):
        reasons.append("swept")
    if p_collision is not None and HARD_P[0] <= p_collision <= HARD_P[1]:
        reasons.append("uncertain")
    return reasons
