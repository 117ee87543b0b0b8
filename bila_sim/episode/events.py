"""From per-step contacts to events, and from events and trajectories to outcomes.

An episode's physics is summarised in two layers:

* `ContactEvent`: one per body pair and contact episode, merged from the
  per-step contacts (onset and offset step, peak normal force, where it peaked,
  and the impulse: the pair's normal force summed over the event's steps times
  the timestep);
* `Outcome`: what a person would say happened: the target hits an obstacle,
  lands on top of it, an obstacle knocks another, something tips over, falls
  off the destination, rolls, or is pushed. Each outcome names its ``cause``
  (the outcome that led to it), so chains (the target pushes A, A knocks over
  B) are explicit.

Changes of state are read from each object's trajectory (`PoseTracker` samples
its centre of mass and orientation every `TRACK_EVERY` steps, so a step is exact
to that many steps; distances are horizontal, between centres of mass) and its
catalogue ``shape``, because the same numbers mean different things for
different shapes. Thresholds:

* falls off: it ends more than `FALL_DROP` below the surface it stood on (the
  target: the surface it was placed on); the step is the first sample below. An
  object that falls off is said to fall off, nothing else;
* tips over: its up axis ends more than `TIP_DEGREES` from where it pointed at
  the start (the pose it had settled in, the target's at release; not world up);
  the step is the first sample beyond. A ``sphere`` never tips over: its tilt is
  meaningless, a ball that rolls 5 cm turns about 85 degrees. A
  ``lying_cylinder`` turning about its long axis is rolling, not tipping: it tips
  over only when that axis itself turns more than `TIP_DEGREES` out of the
  horizontal (it stands up on end);
* rolls: a ``sphere`` that ends more than `ROLL_DISTANCE` from its start; a
  ``lying_cylinder`` that does and has turned about its own long axis by more
  than `ROLL_TURN_DEGREES` net (one that slid is pushed); an upright
  ``cylinder`` that tipped over, came to lie on its side (tilt beyond
  `LIE_DEGREES`) and then ends more than `ROLL_DISTANCE` from where it first
  lay, having turned about its long axis by more than `ROLL_TURN_DEGREES` since
  (both outcomes: ``tips_over`` first, ``rolls`` at a later step). The step is
  the first sample beyond the distance;
* pushed: an obstacle that did none of that and ends more than `PUSH_DISTANCE`
  from its start (a ``box`` or ``irregular`` object tips over or is pushed); the
  step is the first sample beyond.

Resting contact with the destination is support, never a collision. Only
obstacles that something reached (and the target) get changes of state.

Outcomes are listed in the order they happened: by step, then interactions
before changes of state (in `OUTCOME_KINDS` order), then in the order they were
derived (a cause before what it caused), so "then" and "after" can be read off
the list.

Causes follow the strongest push (`strongest_cause`): what befalls X at step s
(a change of state, or X knocking another obstacle) is caused by the
interaction, among those whose pair includes X, whose hardest contact that
began no later than s has the greatest impulse, so the robot's hand that shoves
a stapler after the target grazed it is the stapler's cause. Every outcome with
a cause carries its evidence: that hardest contact (`evidence_event`), with its
impulse. When no contact of X began by s (the change began before any contact
did) the cause is the interaction that first reached X, with ``evidence`` -1 and
``impulse`` 0.0: then captions join the two with a neutral word. So too when
another contact of X's before s that is no outcome (two obstacles that were both
reached brushing together) was more than `DOMINANCE` times harder than the
evidence: no stated cause explains what happened alone.

Every interaction also records ``speed``: how much faster its object moved
within `SPEED_WINDOW` steps of the contact's onset than just before
(`struck_speed`), the jolt a person sees. Degree words ("hard", "lightly") are
said from it, not from impulse, which grows with how long a contact lasts.
"""

from __future__ import annotations

import math

import numpy as np

from bila_sim.facts import (
    AGENTS,
    DESTINATION_ID,
    FIRST_OBSTACLE_ID,
    INTERACTIONS,
    OUTCOME_KINDS,
    TARGET_ID,
    ContactEvent,
    Outcome,
)
from bila_sim.world.canonical import fixed_sum, libm, matmul
from bila_sim.world.physics import TIMESTEP

TIP_DEGREES = 45.0
FALL_DROP = 0.05
ROLL_DISTANCE = 0.05
PUSH_DISTANCE = 0.02
LIE_DEGREES = 75.0
"""A tipped cylinder lies on its side from this tilt on (its fall there moves its centre
of mass 3-5 cm, which is not rolling)."""
ROLL_TURN_DEGREES = 45.0
"""A cylinder on its side has rolled, not slid or spun round, when it turned about its own
long axis this much in all (rolling `ROLL_DISTANCE` turns the 10 cm vase 57 degrees, the
4.5 cm flashlight 127)."""
TRACK_EVERY = 10
"""Poses are sampled every this many steps (20 ms): an outcome's step is that exact."""
MERGE_GAP = 10
"""Contacts of one pair separated by at most this many steps are one event."""
DOMINANCE = 5.0
"""A cause is evidenced only when no other contact of its subject before it was this many times harder."""
SPEED_WINDOW = 50
"""Steps (0.1 s) after a contact's onset in which the struck object's speed change is measured."""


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
    `record` after every physics step of ``timestep`` seconds.

    A step only copies its recorded contact rows (pair code, normal force, point);
    `events` merges them, pair by pair, in one pass at the end. The merge is the
    per-step rule exactly: a pair's contact joins its open event when it comes at
    most ``MERGE_GAP + 1`` steps after the event's last one (an event is closed at
    the first step more than `MERGE_GAP` steps after its last contact, after that
    step's contacts were taken), and an event's impulse is its normal forces times
    the timestep added up in step and contact order, so the sums are the same floats.
    """

    def __init__(self, geom_instance: np.ndarray, timestep: float) -> None:
        # Per geom pair, precomputed once: the instance pair code (lo * 256 + hi, 0 when the
        # contact is not recorded) and whether it is the target touching something. A step
        # then costs two fancy-indexing operations, not a Python loop over contacts.
        inst = geom_instance.astype(np.int64)
        lo, hi = np.minimum.outer(inst, inst), np.maximum.outer(inst, inst)
        recorded = (lo > 0) & (lo != hi) & ((lo != DESTINATION_ID) | (hi <= TARGET_ID))
        self._code = np.where(recorded, lo * 256 + hi, 0)
        self._target = (lo != hi) & (((lo == TARGET_ID) & (hi > TARGET_ID)) |
                                     ((hi == TARGET_ID) & (lo == DESTINATION_ID)))
        self._dt = float(timestep)
        self._steps: list[np.ndarray] = []
        self._codes: list[np.ndarray] = []
        self._force: list[np.ndarray] = []
        self._pos: list[np.ndarray] = []

    def record(self, step: int, data, touching: bool = True) -> bool:
        """Take this step's contacts; returns whether the target touches anything but the robot
        (only computed when ``touching`` asks for it: False otherwise)."""
        n = data.ncon
        if not n:
            return False
        contact = data.contact
        geom = contact.geom[:n]
        codes = self._code[geom[:, 0], geom[:, 1]]
        if codes.any():
            rows = codes.nonzero()[0]
            self._steps.append(np.full(len(rows), step, np.int64))
            self._codes.append(codes[rows])
            self._force.append(data.efc_force[contact.efc_address[rows]])
            self._pos.append(contact.pos[rows])
        return touching and bool(self._target[geom[:, 0], geom[:, 1]].any())

    def events(self) -> list[ContactEvent]:
        """All events so far (open ones end at their last contact), by onset then pair."""
        if not self._steps:
            return []
        steps, codes = np.concatenate(self._steps), np.concatenate(self._codes)
        force, pos = np.concatenate(self._force), np.concatenate(self._pos)
        order = np.argsort(codes, kind="stable")  # pair by pair, each in step and contact order
        steps, codes, force, pos = steps[order], codes[order], force[order], pos[order]
        new = np.flatnonzero((np.diff(codes) != 0) | (np.diff(steps) > MERGE_GAP + 1)) + 1
        bounds = np.concatenate([[0], new, [len(codes)]]).tolist()
        impulse = force * self._dt
        out = []
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            code = int(codes[a])
            peak = a + int(np.argmax(force[a:b]))  # the first of equal peaks, as the running maximum kept
            out.append(ContactEvent(code >> 8, code & 255, int(steps[a]), int(steps[b - 1]), float(force[peak]),
                                    tuple(float(x) for x in pos[peak]), _running_sum(impulse[a:b])))
        return sorted(out, key=lambda e: (e.onset, e.a, e.b))


def _running_sum(values: np.ndarray) -> float:
    """``values`` added one after the other, left to right (not numpy's pairwise sum)."""
    return float(np.add.accumulate(values)[-1])


class PoseTracker:
    """Samples where the tracked instances are and how they are turned, for outcomes.

    ``bodies`` are the MuJoCo body ids of instances ``ids`` (every obstacle and the
    target), ``shapes`` their catalogue shapes and ``surface_z`` the height of the
    surface each stood on (the target: where it is placed). Call `sample` every
    `TRACK_EVERY` steps (one copy of two small arrays for all bodies at once), and
    `start` to make the latest sample an instance's reference pose (the target's,
    at release; the others' is the first sample).
    """

    def __init__(self, ids: list[int], bodies: list[int], shapes: list[str], surface_z: list[float]) -> None:
        self.ids = list(ids)
        self.shapes = list(shapes)
        self.surface_z = np.asarray(surface_z, float)
        self.bodies = np.asarray(bodies, np.int64)
        """The MuJoCo body ids, in ``ids`` order (what is sampled)."""
        self._first = dict.fromkeys(self.ids, 0)
        self._steps: list[int] = []
        self._pos: list[np.ndarray] = []
        self._rot: list[np.ndarray] = []

    def sample(self, step: int, data) -> None:
        """Take the poses at ``step`` (once per step: a second call for the same step is ignored).

        Positions are centres of mass: a body's origin is the centre of the face it rests on,
        which for a ball moves sideways as it turns in place, and for a bottle lying on its side
        swings round whenever it turns on the spot."""
        if self._steps and self._steps[-1] == step:
            return
        self._steps.append(step)
        self._pos.append(data.xipos[self.bodies])
        self._rot.append(data.xmat[self.bodies])

    def start(self, instance_id: int) -> None:
        """Measure ``instance_id``'s changes from the latest sample on."""
        self._first[instance_id] = len(self._steps) - 1

    def track(self, instance_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Steps (T,), positions (T, 3) and rotation matrices (T, 3, 3) of one instance, from its start."""
        k, first = self.ids.index(instance_id), self._first[instance_id]
        pos = np.stack(self._pos[first:])[:, k]
        rot = np.stack(self._rot[first:])[:, k].reshape(-1, 3, 3)
        return np.asarray(self._steps[first:]), pos, rot

    def samples(self, instance_id: int) -> tuple[np.ndarray, np.ndarray]:
        """Steps (T,) and centre-of-mass positions (T, 3) of one instance at every sample."""
        k = self.ids.index(instance_id)
        return np.asarray(self._steps), np.stack(self._pos)[:, k]

    def end_position(self, instance_id: int) -> np.ndarray:
        """Where ``instance_id`` was at the last sample."""
        return self._pos[-1][self.ids.index(instance_id)].copy()


def _first(mask: np.ndarray) -> int:
    return int(np.argmax(mask))


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Degrees between unit vectors, row by row."""
    return np.degrees(libm(math.acos, np.clip(fixed_sum(a * b), -1.0, 1.0)))


def _roll(rot: np.ndarray, axis: int) -> float:
    """Net turn (degrees) about the body's own ``axis`` (0 x, 2 z) over the samples: the sum
    of the signed turn between consecutive samples, so that wobbling cancels and rolling,
    which goes one way, adds up. Turning about the vertical is not rolling and not counted."""
    rel = matmul(np.swapaxes(rot[:-1], 1, 2), rot[1:])  # each sample's rotation in the previous frame
    a, b = (2, 1) if axis == 0 else (1, 0)
    return abs(float(fixed_sum(np.degrees(libm(math.atan2, rel[:, a, b], rel[:, b, b])), axis=0)))


def changes_of_state(shape: str, steps: np.ndarray, pos: np.ndarray, rot: np.ndarray,
                     surface_z: float) -> list[tuple[str, int]]:
    """What became of one object, as (kind, step) in order, from its samples (the first is its
    start; positions are centres of mass) and its shape, by the rules in the module docstring."""
    if pos[-1, 2] < surface_z - FALL_DROP:
        return [("falls_off", int(steps[_first(pos[:, 2] < surface_z - FALL_DROP)]))]
    up = rot[:, :, 2]
    if shape == "sphere":
        tilt = np.zeros(len(steps))
    elif shape == "lying_cylinder":
        elevation = np.degrees(libm(math.asin, np.clip(rot[:, 2, 0], -1.0, 1.0)))  # of the long (x) axis
        tilt = np.abs(elevation - elevation[0])
    else:
        tilt = _angle(up, up[0])
    if tilt[-1] > TIP_DEGREES:
        k = _first(tilt > TIP_DEGREES)
        out = [("tips_over", int(steps[k]))]
        lying = tilt > LIE_DEGREES
        if shape == "cylinder" and lying.any():
            k = _first(lying)  # rolling is measured from where it came to lie, not the fall there
            rolled = np.linalg.norm(pos[k:, :2] - pos[k, :2], axis=1) > ROLL_DISTANCE
            if rolled[-1] and _roll(rot[k:], 2) > ROLL_TURN_DEGREES:
                out.append(("rolls", int(steps[k + _first(rolled)])))
        return out
    moved = np.linalg.norm(pos[:, :2] - pos[0, :2], axis=1)
    if moved[-1] > ROLL_DISTANCE and (shape == "sphere" or
                                      (shape == "lying_cylinder" and _roll(rot, 0) > ROLL_TURN_DEGREES)):
        return [("rolls", int(steps[_first(moved > ROLL_DISTANCE)]))]
    if moved[-1] > PUSH_DISTANCE:
        return [("pushed", int(steps[_first(moved > PUSH_DISTANCE)]))]
    return []


_RANK = {kind: n for n, kind in enumerate(OUTCOME_KINDS)}


def derive_outcomes(events: list[ContactEvent], tracker: PoseTracker,
                    final_contacts: set[tuple[int, int]]) -> list[Outcome]:
    """Outcomes of an episode, in the order they happened, each cause with its evidence.

    ``tracker`` holds the trajectories of every obstacle and the target;
    ``final_contacts`` the instance pairs (a < b) touching at the end.
    """
    found: list[tuple[str, int, int, int, int]] = []  # kind, subject, object, step, cause (index in found)

    def add(kind: str, subject: int, obj: int, step: int, cause: int) -> int:
        found.append((kind, subject, obj, step, cause))
        return len(found) - 1

    first_touch: dict[int, int] = {}  # obstacle -> index of the interaction that first reached it
    hits: set[tuple[int, int]] = set()
    for e in events:
        agent, other = (e.a, e.b) if e.a in AGENTS else (e.b, e.a)
        if agent in AGENTS and other >= FIRST_OBSTACLE_ID:
            if (agent, other) in hits:
                continue
            hits.add((agent, other))
            i = add("hit", agent, other, e.onset, -1)
            first_touch.setdefault(other, i)
        elif e.a >= FIRST_OBSTACLE_ID and e.b >= FIRST_OBSTACLE_ID:
            # A knocks B when the robot had already reached A, and nothing had reached B.
            for mover, struck in ((e.a, e.b), (e.b, e.a)):
                if mover in first_touch and struck not in first_touch:
                    cause = strongest_cause(found, events, mover, e.onset, first_touch[mover])
                    first_touch[struck] = add("knocks", mover, struck, e.onset, cause)
                    break
    if TARGET_ID in tracker.ids:
        on_surface = (DESTINATION_ID, TARGET_ID) in final_contacts
        below = sorted(p for p in final_contacts if TARGET_ID in p and max(p) >= FIRST_OBSTACLE_ID)
        surface_z = tracker.surface_z[tracker.ids.index(TARGET_ID)]
        # Resting on an obstacle and not on the surface: the obstacle carries it.
        if below and not on_surface and tracker.end_position(TARGET_ID)[2] > surface_z - FALL_DROP:
            obstacle = max(below[0])
            hit = next((i for i, o in enumerate(found) if o[:3] == ("hit", TARGET_ID, obstacle)), -1)
            i = add("lands_on", TARGET_ID, obstacle, found[hit][3] if hit >= 0 else 0, hit)
            first_touch.setdefault(obstacle, i)
    interactions = len(found)
    for body_id, shape, surface_z in sorted(zip(tracker.ids, tracker.shapes, tracker.surface_z, strict=True)):
        first = first_touch.get(body_id, -1)
        if body_id == TARGET_ID:
            first = next((i for i, o in enumerate(found) if o[1] == TARGET_ID), -1)
        elif first < 0:
            continue  # untouched obstacles did nothing worth saying, whatever the solver did
        for kind, step in changes_of_state(shape, *tracker.track(body_id), float(surface_z)):
            if kind != "pushed" or body_id != TARGET_ID:
                cause = strongest_cause(found[:interactions], events, body_id, step, first)
                add(kind, body_id, -1 if kind != "falls_off" else DESTINATION_ID, step, cause)
    speeds = [struck_speed(tracker, o[2], o[3]) if o[0] in INTERACTIONS and o[2] in tracker.ids else 0.0
              for o in found]
    return _in_order(found, events, speeds)


def strongest_cause(found: list[tuple[str, int, int, int, int]], events: list[ContactEvent], instance: int,
                    step: int, fallback: int) -> int:
    """The cause of something that befell ``instance`` at ``step``: of the interactions so far whose
    pair includes ``instance`` (the robot's hand, forearm or the target touching it, another obstacle
    knocking it, or it knocking one), the one whose hardest contact that began no later than ``step``
    has the greatest impulse (the earliest of equals). A person blames the push that moved it, not
    the first touch: a hand that shoves the stapler after the cube grazed it is the cause. When no
    such contact began by ``step``, ``fallback`` (the interaction that first reached it)."""
    best, best_impulse = fallback, -1.0
    for i, (kind, subject, obj, _, _) in enumerate(found):
        if kind not in INTERACTIONS or instance not in (subject, obj):
            continue
        k = evidence_event(events, subject, obj, instance, step)
        if k >= 0 and events[k].impulse > best_impulse:
            best, best_impulse = i, events[k].impulse
    return best


def struck_speed(tracker: PoseTracker, instance: int, step: int) -> float:
    """How much faster ``instance`` moves within `SPEED_WINDOW` steps after a contact that began at
    ``step`` than just before it (m/s, centre of mass, from the pose samples; 0 if slower): the jolt
    a person sees, which a long resting contact does not give however much impulse it adds up."""
    steps, pos = tracker.samples(instance)
    if len(steps) < 2:
        return 0.0
    speed = np.sqrt(fixed_sum(np.diff(pos, axis=0) ** 2, axis=1)) / (np.diff(steps) * TIMESTEP)
    end = steps[1:]  # speed[k] is the speed over the samples (k, k + 1], dated at its end
    before = speed[end <= step]
    after = speed[(end > step) & (end <= step + SPEED_WINDOW)]
    if not len(after):
        return 0.0
    return max(0.0, float(after.max()) - (float(before[-1]) if len(before) else 0.0))


def _in_order(found: list[tuple[str, int, int, int, int]], events: list[ContactEvent],
              speeds: list[float]) -> list[Outcome]:
    """``found`` sorted by (step, kind, derivation order), causes re-indexed, evidence attached."""
    order = sorted(range(len(found)), key=lambda i: (found[i][3], _RANK[found[i][0]], i))
    new_index = {old: new for new, old in enumerate(order)}
    outcomes = []
    for old in order:
        kind, subject, obj, step, cause = found[old]
        speed = float(np.float32(speeds[old]))  # as the shards store it, so a re-caption says the same
        if cause < 0:
            outcomes.append(Outcome(kind, subject, obj, step, -1, speed=speed))
            continue
        evidence = evidence_event(events, found[cause][1], found[cause][2], subject, step)
        if evidence >= 0 and _outweighed(events, evidence, subject, step):
            evidence = -1
        outcomes.append(Outcome(kind, subject, obj, step, new_index[cause], evidence,
                                events[evidence].impulse if evidence >= 0 else 0.0, speed))
    return outcomes


def _outweighed(events: list[ContactEvent], evidence: int, subject: int, step: int) -> bool:
    """Whether another contact of ``subject`` (not with the furniture) that began by ``step`` was more
    than `DOMINANCE` times harder than the evidence: then no outcome explains it alone, and a caption
    must not say "so" (two obstacles that were both reached brushing together is no outcome)."""
    limit = DOMINANCE * events[evidence].impulse
    return any(subject in (e.a, e.b) and DESTINATION_ID not in (e.a, e.b) and e.onset <= step and e.impulse > limit
               for e in events)


def evidence_event(events: list[ContactEvent], a: int, b: int, subject: int, step: int) -> int:
    """Index of the hardest contact between ``a`` and ``b`` (the causing interaction's pair) that
    involves ``subject`` and began no later than ``step``; -1 if there is none."""
    pair = (min(a, b), max(a, b))
    if subject not in pair:
        return -1
    best = -1
    for k, e in enumerate(events):
        if (e.a, e.b) == pair and e.onset <= step and (best < 0 or e.impulse > events[best].impulse):
            best = k
    return best
