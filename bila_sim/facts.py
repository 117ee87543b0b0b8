"""What an episode's record says happened: the vocabulary every layer shares.

The simulator records these facts (`bila_sim.episode`), the grammar says them
and the parser reads them back (`bila_sim.language`), the shards store them
(`bila_sim.data`) and the models' metrics check them (`bila_model`). They live
here, below all of those, so that none of them imports another to learn what
an outcome is.

Instance ids are the labels of the instance segmentation: 0 is the room, then
the destination, the hand, the forearm, the target, and the obstacles in order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

DESTINATION_ID, HAND_ID, FOREARM_ID, TARGET_ID = 1, 2, 3, 4
FIRST_OBSTACLE_ID = 5
AGENTS = (TARGET_ID, HAND_ID, FOREARM_ID)
"""Instances whose touching an obstacle is a collision caused by the robot."""

OUTCOME_KINDS = ("hit", "lands_on", "knocks", "tips_over", "falls_off", "rolls", "pushed")
"""``hit``: an agent (target, hand, forearm) touches an obstacle; ``lands_on``: the
target ends on top of an obstacle; ``knocks``: a moved obstacle touches another;
the rest are what became of the subject by the end of the episode."""

INTERACTIONS = ("hit", "lands_on", "knocks")
"""Kinds in which one instance touches another (the rest are changes of state)."""
COLLISION_KINDS = frozenset({"hit", "lands_on"})
"""Kinds that make an episode a collision: the robot touches an obstacle."""
STATES = ("tips_over", "falls_off", "rolls", "pushed")
"""Changes of state: what became of an instance by the end of the episode."""
OUTCOME_VERBS = {"hit": "hits", "lands_on": "lands on", "knocks": "knocks", "tips_over": "tips over",
                 "falls_off": "falls off", "rolls": "rolls", "pushed": "is pushed"}
"""The one label of each outcome kind, as it reads between its subject and its object ("mug tips
over", "toy_block hits vase") in the tables, timelines and pages made for people; captions
have their own words in each language's lexicon."""


@dataclass(frozen=True)
class ContactEvent:
    """Contact between instances ``a`` < ``b`` from step ``onset`` to ``offset`` (inclusive)."""

    a: int
    b: int
    onset: int
    offset: int
    peak_force: float
    location: tuple[float, float, float]
    impulse: float
    """Normal force summed over the event's steps times the timestep (N s): how hard the
    contact was, the evidence a causal word ("so", ので) stands on."""


@dataclass(frozen=True)
class Outcome:
    """One thing that happened. ``object`` is -1 for changes of state; ``cause`` is the
    index (in the episode's outcome list) of the interaction that led to it, or -1.

    ``evidence`` is the index (in the episode's contact events) of the contact that
    shows the cause: it begins no later than ``step`` and involves ``subject``; its
    impulse is copied to ``impulse``. -1 and 0.0 when no contact shows it: then the
    captions join the two with a neutral word, never a causal one.

    ``speed`` (interactions only, else 0.0): how much faster the touched object moved
    just after the contact began than before it (m/s), what degree words are said from."""

    kind: str
    subject: int
    object: int
    step: int
    cause: int
    evidence: int = -1
    impulse: float = 0.0
    speed: float = 0.0

    @property
    def evidenced(self) -> bool:
        """Whether its cause is recorded with a contact that shows it (see the class)."""
        return self.cause >= 0 and self.evidence >= 0 and self.impulse > 0.0


@dataclass(frozen=True)
class Thing:
    """What the head camera shows of one object before the robot acts: the geometry that
    spatial words ("left of", "behind", "at the edge") are computed from.

    ``position`` is the centre of the object's bounding box in the head camera's frame
    (x right, y down, z forward along the optical axis; metres). ``board`` is the
    destination board it stands on (0 the lowest; -1 for the target, in the hand);
    ``edge_distance`` the distance from its footprint to the nearest open side of the
    board's top, where it could fall off (metres; inf for the target); ``pixels`` how many
    pixels of it the head camera sees; ``footprint`` where it stands on the board, in the
    world (x, y of its base's centre in metres, yaw in radians; its extent is the
    catalogue size): "next to" and "between" are said from the gaps between footprints.
    """

    id: int
    name: str
    position: tuple[float, float, float]
    board: int
    edge_distance: float
    pixels: int
    footprint: tuple[float, float, float]


def is_collision(outcomes: Sequence[Outcome]) -> bool:
    """An episode collides when the robot (target, hand or forearm) touches an obstacle."""
    return any(o.kind in COLLISION_KINDS for o in outcomes)


def primary_interaction(outcomes: Sequence[Outcome]) -> int | None:
    """Index of the interaction a collision caption is about (every caption states it): the
    first ``lands_on``, else the target's first ``hit``, else the hand's or forearm's first
    ``hit``; None when nothing is touched."""
    for test in (lambda o: o.kind == "lands_on",
                 lambda o: o.kind == "hit" and o.subject == TARGET_ID,
                 lambda o: o.kind == "hit"):
        for i, o in enumerate(outcomes):
            if test(o):
                return i
    return None


def touched_obstacles(outcomes: Sequence[Outcome]) -> set[int]:
    """Instance ids of the obstacles that something touched (hit, landed on, knocked)."""
    return {o.object for o in outcomes if o.kind in INTERACTIONS and o.object >= FIRST_OBSTACLE_ID}
