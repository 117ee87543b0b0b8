"""From per-step contacts to events, and from events and poses to outcomes.

An episode's physics is summarised in two layers:

* `ContactEvent`: one per body pair and contact episode, merged from the
  per-step contacts (onset and offset step, peak normal force, where it peaked);
* `Outcome`: what a person would say happened: the target hits an obstacle,
  lands on top of it, an obstacle knocks another, something tips over, falls
  off the destination, rolls, or is pushed. Each outcome names its ``cause``
  (the outcome that led to it), so chains (the target pushes A, A knocks over
  B) are explicit.

Thresholds (documented, tested): tipping is a tilt of more than `TIP_DEGREES`
from the pose the object had settled in (not from world up); falling off is
ending more than `FALL_DROP` below the surface it stood on; rolling is a round
object moved more than `ROLL_DISTANCE`; pushed is anything else moved more than
`PUSH_DISTANCE`. Resting contact with the destination is support, never a
collision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bila_sim.facts import (
    AGENTS,
    DESTINATION_ID,
    FIRST_OBSTACLE_ID,
    TARGET_ID,
    ContactEvent,
    Outcome,
)

TIP_DEGREES = 45.0
FALL_DROP = 0.05
ROLL_DISTANCE = 0.05
PUSH_DISTANCE = 0.02
MERGE_GAP = 10
"""Contacts of one pair separated by at most this many steps are one event."""

def instance_pairs(data, geom_instance: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Instance ids (lo, hi) of every contact between two different instances, and its index."""
    n = data.ncon
    a = geom_instance[data.contact.geom1[:n]]
    b = geom_instance[data.contact.geom2[:n]]
    keep = np.flatnonzero((a > 0) & (b > 0) & (a != b))
    return np.minimum(a, b)[keep], np.maximum(a, b)[keep], keep


class ContactRecorder:
    """Merges per-step contacts into `ContactEvent`s, one pair at a time.

    ``geom_instance`` maps geom id to instance id (0 for the room, which is
    ignored). Only contacts that can be collisions are recorded: those of the
    target, hand or forearm with anything, and between two obstacles. An
    obstacle resting on the destination is support, not an event. Call
    `record` after every physics step.
    """

    def __init__(self, geom_instance: np.ndarray) -> None:
        # Per geom pair, precomputed once: the instance pair code (lo * 256 + hi, 0 when the
        # contact is not recorded) and whether it is the target touching something. A step
        # then costs two fancy-indexing operations, not a Python loop over contacts.
        inst = geom_instance.astype(np.int64)
        lo, hi = np.minimum.outer(inst, inst), np.maximum.outer(inst, inst)
        recorded = (lo > 0) & (lo != hi) & ((lo != DESTINATION_ID) | (hi <= TARGET_ID))
        self._code = np.where(recorded, lo * 256 + hi, 0)
        self._target = (lo != hi) & (((lo == TARGET_ID) & (hi > TARGET_ID)) |
                                     ((hi == TARGET_ID) & (lo == DESTINATION_ID)))
        self._open: dict[tuple[int, int], list] = {}
        self._closed: list[ContactEvent] = []

    def record(self, step: int, data) -> bool:
        """Take this step's contacts; returns whether the target touches anything but the robot."""
        n = data.ncon
        touching = False
        if n:
            geom = data.contact.geom[:n]
            codes = self._code[geom[:, 0], geom[:, 1]]
            rows = np.flatnonzero(codes)
            if len(rows):
                force = data.efc_force[data.contact.efc_address[rows]]
                pos = data.contact.pos[rows]
                for k, code in enumerate(codes[rows].tolist()):
                    self._touch((code >> 8, code & 255), step, float(force[k]), pos[k])
            touching = bool(self._target[geom[:, 0], geom[:, 1]].any())
        if self._open:
            self._close_stale(step)
        return touching

    def _touch(self, pair: tuple[int, int], step: int, force: float, pos: np.ndarray) -> None:
        event = self._open.get(pair)
        if event is None:
            self._open[pair] = [step, step, force, tuple(float(x) for x in pos)]
            return
        event[1] = step
        if force > event[2]:
            event[2], event[3] = force, tuple(float(x) for x in pos)

    def _close_stale(self, step: int) -> None:
        for pair in [p for p, e in self._open.items() if step - e[1] > MERGE_GAP]:
            onset, offset, force, pos = self._open.pop(pair)
            self._closed.append(ContactEvent(*pair, onset, offset, force, pos))

    def events(self) -> list[ContactEvent]:
        """All events so far (open ones end at their last contact), by onset then pair."""
        pending = [ContactEvent(*p, e[0], e[1], e[2], e[3]) for p, e in self._open.items()]
        return sorted(self._closed + pending, key=lambda e: (e.onset, e.a, e.b))


@dataclass(frozen=True)
class BodyState:
    """Where one instance started and ended, and the surface it started on."""

    id: int
    start_pos: np.ndarray
    start_up: np.ndarray
    end_pos: np.ndarray
    end_up: np.ndarray
    surface_z: float
    rolls: bool


def tilt_degrees(start_up: np.ndarray, end_up: np.ndarray) -> float:
    """Angle between an object's up axis at the start and at the end."""
    cos = float(np.clip(np.dot(start_up, end_up), -1.0, 1.0))
    return float(np.degrees(np.arccos(cos)))


def derive_outcomes(events: list[ContactEvent], states: dict[int, BodyState],
                    final_contacts: set[tuple[int, int]], moved_step: dict[int, int]) -> list[Outcome]:
    """Outcomes of an episode, in the order they happened.

    ``states`` holds every obstacle and the target; ``final_contacts`` the
    instance pairs (a < b) touching at the end; ``moved_step`` the first step at
    which each instance had moved more than `PUSH_DISTANCE` (absent if never).
    """
    outcomes: list[Outcome] = []

    def add(kind: str, subject: int, obj: int, step: int, cause: int) -> int:
        outcomes.append(Outcome(kind, subject, obj, step, cause))
        return len(outcomes) - 1

    first_touch: dict[int, int] = {}  # obstacle -> index of the interaction that first reached it
    for e in events:
        agent, other = (e.a, e.b) if e.a in AGENTS else (e.b, e.a)
        if agent in AGENTS and other >= FIRST_OBSTACLE_ID:
            if (agent, other) in {(o.subject, o.object) for o in outcomes if o.kind == "hit"}:
                continue
            i = add("hit", agent, other, e.onset, -1)
            first_touch.setdefault(other, i)
        elif e.a >= FIRST_OBSTACLE_ID and e.b >= FIRST_OBSTACLE_ID:
            # A knocks B when the robot had already reached A, and nothing had reached B.
            for mover, struck in ((e.a, e.b), (e.b, e.a)):
                if mover in first_touch and struck not in first_touch:
                    first_touch[struck] = add("knocks", mover, struck, e.onset, first_touch[mover])
                    break
    target = states.get(TARGET_ID)
    if target is not None:
        on_surface = (DESTINATION_ID, TARGET_ID) in final_contacts
        below = sorted(p for p in final_contacts if TARGET_ID in p and max(p) >= FIRST_OBSTACLE_ID)
        # Resting on an obstacle and not on the surface: the obstacle carries it.
        if below and not on_surface and target.end_pos[2] > target.surface_z - FALL_DROP:
            obstacle = max(below[0])
            hit = next((i for i, o in enumerate(outcomes)
                        if o.kind == "hit" and o.subject == TARGET_ID and o.object == obstacle), -1)
            i = add("lands_on", TARGET_ID, obstacle, outcomes[hit].step if hit >= 0 else 0, hit)
            first_touch.setdefault(obstacle, i)
    for body_id in sorted(states):
        s = states[body_id]
        cause = first_touch.get(body_id, -1)
        if body_id == TARGET_ID:
            cause = next((i for i, o in enumerate(outcomes) if o.subject == TARGET_ID), -1)
        elif cause < 0:
            continue  # untouched obstacles did nothing worth saying, whatever the solver did
        step = moved_step.get(body_id, outcomes[cause].step if cause >= 0 else 0)
        moved = float(np.linalg.norm(s.end_pos[:2] - s.start_pos[:2]))
        if s.end_pos[2] < s.surface_z - FALL_DROP:
            add("falls_off", body_id, DESTINATION_ID, step, cause)
        elif tilt_degrees(s.start_up, s.end_up) > TIP_DEGREES:
            add("tips_over", body_id, -1, step, cause)
        elif s.rolls and moved > ROLL_DISTANCE:
            add("rolls", body_id, -1, step, cause)
        elif moved > PUSH_DISTANCE and body_id != TARGET_ID:
            add("pushed", body_id, -1, step, cause)
    return outcomes

