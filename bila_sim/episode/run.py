"""One episode: observe, plan, place, watch what happens, describe it.

Order of events (everything random comes from the episode's generator):

1. sample and settle a scene; take the *before* observations (destination
   RGB-D, segmentation and instance boxes from the head camera; target RGB-D);
2. compute the attention map and plan the placement (`bila_sim.episode.policy`);
3. bring the hand to the pre-placement pose: above the placement, clear of
   every obstacle on that surface (from the front for shelves). The travel
   there is collision-free by construction, so it is not simulated;
4. move in along the approach direction; on the first contact of the target,
   hand or forearm with anything, or at the release height, stop and open the
   grasp; retract the hand; let the scene settle (until every object has been
   at rest for a while, `REST_SAMPLES`, or ``settle_seconds`` have passed);
5. merge contacts into events, derive outcomes, write captions.

A physics glitch (NaN, exploding velocities, deep penetration at the start)
rejects the episode with a reason instead of producing garbage.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import mujoco
import numpy as np

from bila_sim.episode.events import TRACK_EVERY, ContactRecorder, PoseTracker, derive_outcomes, instance_pairs
from bila_sim.episode.policy import AttentionProvider, GeometricAttention, PlacementPolicy, Plan
from bila_sim.errors import ConfigError
from bila_sim.facts import FIRST_OBSTACLE_ID, TARGET_ID, ContactEvent, Outcome, Thing, is_collision
from bila_sim.language import grammar as captioning
from bila_sim.world import physics
from bila_sim.world.canonical import fixed_sum, matmul, norm
from bila_sim.world.scene import Observation, Scene, SceneOptions, instance_boxes, sample_scene
from bila_sim.world.view import scene_things

MAX_SPEED = 15.0
"""Any body faster than this (m/s) means the solver exploded: nothing that falls off
a piece of furniture comes near it (a 1 m fall ends at 4.4 m/s)."""

MAX_SPIN = 300.0
"""Any joint velocity above this (rad/s) means the solver exploded: a tennis ball
rolling at 5 m/s spins at 150 rad/s."""

MAX_START_PENETRATION = 0.005
"""Deeper overlap (m) than this when the hand arrives means a broken start."""

REST_SPEED = 0.005
"""An object whose centre of mass moves slower than this (m/s) is at rest. Sustained over
`REST_SAMPLES`, it is far below what an outcome needs: in the at most 0.7 s of settling
left it would move 3.5 mm, against the 2 cm of `bila_sim.episode.events.PUSH_DISTANCE`
and the 5 cm of rolling (and friction slows it down). A ball rolling at 5 mm/s turns at
0.1-0.3 rad/s, above `REST_SPIN`, so it is never taken for resting."""

REST_SPIN = 0.05
"""An object turning slower than this (rad/s) is at rest: in 0.7 s it turns 2 degrees,
against 45 degrees of tipping over or rolling about its axis. Resting objects measure
about 0.001-0.003 rad/s (the solver's soft contacts)."""

REST_SAMPLES = 5
"""Consecutive pose samples (`TRACK_EVERY` steps apart: 0.1 s) at which every object (the
obstacles and the target) must be at rest, after the hand has retracted, for the
simulation to stop. One sample is not enough: a bouncing object is still at the top
of its bounce and a tipping one at its balance point, but neither stays still for
0.1 s (a bounce of 1 mm lasts 30 ms; a tip away from balance speeds up within 0.1 s)."""


@dataclass(frozen=True)
class MotionOptions:
    """How the hand moves in and out (speeds in m/s, distances in m, times in s).

    The hand moves along the approach direction to the release pose (the target's
    bottom ``release_height`` above the surface), then back by ``retract_distance``;
    the scene then settles for ``settle_seconds``, or less with ``stop_at_rest``."""

    approach_speed: float = 0.4
    clearance: float = 0.03
    release_height: float = 0.01
    retract_distance: float = 0.08
    retract_speed: float = 0.4
    settle_seconds: float = 0.7
    max_approach_seconds: float = 2.0
    release_on_contact: bool = True
    """Open the grasp at the target's first contact (default), or only at the release
    pose, driving the target through whatever is in the way."""
    stop_at_rest: bool = True
    """End the settling early once every object is at rest (`REST_SPEED`, `REST_SPIN`,
    `REST_SAMPLES`): nothing would happen in the steps left (`benchmarks/gen_rest.py` compares
    the outcomes and captions both ways). False simulates the whole ``settle_seconds``, as
    every dataset made before this option did."""

    def __post_init__(self) -> None:
        for name in ("approach_speed", "retract_speed"):
            if not 0.01 <= getattr(self, name) <= 2.0:
                raise ConfigError(f"motion.{name}={getattr(self, name)} must be in [0.01, 2] m/s")
        for name in ("clearance", "release_height", "retract_distance"):
            if not 0.0 <= getattr(self, name) <= 0.5:
                raise ConfigError(f"motion.{name}={getattr(self, name)} must be in [0, 0.5] m")
        for name in ("settle_seconds", "max_approach_seconds"):
            if not 0.0 < getattr(self, name) <= 10.0:
                raise ConfigError(f"motion.{name}={getattr(self, name)} must be in (0, 10] s")


@dataclass
class Episode:
    """Everything one episode produced (what a shard stores, before encoding)."""

    index: int
    scene: Scene
    observation: Observation
    attention: np.ndarray
    plan: Plan
    boxes: dict[int, tuple[float, float, float, float]]
    events: list[ContactEvent]
    outcomes: list[Outcome]
    captions: list[captioning.Caption]
    things: tuple[Thing, ...]
    collision: bool
    first_hit_step: int
    steps: int
    release_step: int
    initial_qpos: np.ndarray = field(repr=False)


class EpisodeRejected(Exception):
    """The episode's physics went wrong; ``reason`` is a short tag for the summary."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def run_episode(index: int, rng: np.random.Generator, scene_options: SceneOptions,
                policy: PlacementPolicy, motion: MotionOptions,
                attention: AttentionProvider | None = None, n_captions: int = 5) -> Episode:
    """Run episode ``index``; raises `EpisodeRejected` or `SceneSamplingError` when it cannot."""
    provider = attention or GeometricAttention()
    scene = sample_scene(rng, scene_options)
    try:
        obs = scene.observe()
        attention_map = np.clip(provider(scene, obs), 0.0, 1.0).astype(np.float32)
        plan = policy.plan(scene, obs, attention_map, rng)
        result = act(scene, plan, motion)
        things = scene_things(scene, obs)
        texts = captioning.describe(result.outcomes, things, scene.destination.name, plan.surface, rng, n_captions)
        return Episode(index, scene, obs, attention_map, plan, instance_boxes(obs.segmentation),
                       result.events, result.outcomes, texts, things, is_collision(result.outcomes),
                       result.first_hit_step, result.steps, result.release_step,
                       scene.settled_qpos.copy())
    finally:
        scene.close()


@dataclass
class ActionResult:
    """What executing a plan produced."""

    events: list[ContactEvent]
    outcomes: list[Outcome]
    first_hit_step: int
    steps: int
    release_step: int


def approach_path(scene: Scene, plan: Plan, motion: MotionOptions) -> tuple[np.ndarray, np.ndarray]:
    """Start and end of the target origin's straight approach (in the settled scene).

    From above: from clear of every obstacle on the surface straight down to the
    release height. From the front (shelves): from in front of the board,
    ``release_height`` above it, straight in to the placement.
    """
    surface = scene.surfaces[plan.surface]
    if scene.destination.approach == "front":
        front = surface.center[1] - surface.half[1]
        z = surface.center[2] + motion.release_height
        start = np.array([plan.position[0], front - scene.target.size[1] / 2 - motion.clearance, z])
        return start, np.array([plan.position[0], plan.position[1], z])
    obstacles = [i for i in scene.instances if i.role == "obstacle"]
    tops = [scene.settled_qpos_of(i.body)[2] + o.size[2] for i, o in zip(obstacles, scene.obstacles, strict=True)
            if scene.placements[i.id - FIRST_OBSTACLE_ID].surface == plan.surface]
    height = max([surface.center[2] + 0.05, *[t + motion.clearance for t in tops]])
    return (np.array([plan.position[0], plan.position[1], height]),
            plan.position + np.array([0.0, 0.0, motion.release_height]))


def act(scene: Scene, plan: Plan, motion: MotionOptions, observer: Callable[[int], None] | None = None,
        path: tuple[np.ndarray, np.ndarray] | None = None) -> ActionResult:
    """Execute ``plan`` in ``scene`` from its settled state and record what happens.

    ``observer(step)`` is called after every physics step (to render frames);
    ``path`` (start, end of the target's straight approach) replaces the one
    the plan implies, for constructed experiments.
    """
    m, d = scene.model, scene.data
    scene.reset()
    start, end = path if path is not None else approach_path(scene, plan, motion)
    direction = (end - start) / norm(end - start)
    hand_start, hand_q = scene.grasp.hand_for_target(start, plan.yaw)
    _teleport(scene, hand_start, hand_q)
    if d.ncon and np.min(d.contact.dist[: d.ncon]) < -MAX_START_PENETRATION:
        raise EpisodeRejected("start_penetration", "the hand arrived inside something")
    dt = m.opt.timestep
    recorder = ContactRecorder(scene.geom_instance, dt)
    tracker = _tracker(scene, float(plan.position[2]))
    tracker.sample(0, d)  # every obstacle's start: the settled scene, before the hand moves
    travel = float(matmul(end - start, direction))
    approach = int(np.ceil(min(travel / motion.approach_speed, motion.max_approach_seconds) / dt))
    retract = int(np.ceil(motion.retract_distance / motion.retract_speed / dt))
    settle = int(np.ceil(motion.settle_seconds / dt))
    release_step = -1
    rest = _RestWatch(d, tracker.bodies) if motion.stop_at_rest else None
    # The arm executes its plan blindly (that is why it must predict): the hand
    # moves on to the release pose whatever it meets; the grasp opens on the
    # target's first contact, or at the release pose; then the hand retracts.
    hands = _hand_path(hand_start, direction, travel, approach, retract, dt, motion)
    for step in range(approach + retract + settle):
        if step <= approach + retract:  # then the hand stays where it retracted to
            scene.move_hand(hands[step])
        mujoco.mj_step(m, d)
        touching = recorder.record(step, d, release_step < 0 and motion.release_on_contact)
        if release_step < 0 and (step >= approach or touching):
            release_step = step
            d.eq_active[m.equality("grasp").id] = 0
            # The target's own outcomes are measured from where it was let go.
            tracker.sample(step, d)
            tracker.start(TARGET_ID)
        at_rest = False
        if step % TRACK_EVERY == 0:
            _check_glitch(d)
            tracker.sample(step, d)
            at_rest = rest is not None and rest.still(step > approach + retract)
        if observer is not None:
            observer(step)
        if at_rest:
            break
    _check_glitch(d)
    tracker.sample(step, d)
    events = recorder.events()
    lo, hi, _ = instance_pairs(d, scene.geom_instance)
    contacts = set(zip(lo.tolist(), hi.tolist(), strict=True))
    outcomes = derive_outcomes(events, tracker, contacts)
    first_hit = next((o.step for o in outcomes if o.kind == "hit"), -1)
    return ActionResult(events, outcomes, first_hit, step + 1, release_step)


def _hand_path(hand_start: np.ndarray, direction: np.ndarray, travel: float, approach: int, retract: int,
               dt: float, motion: MotionOptions) -> np.ndarray:
    """The hand's position (approach + retract + 1, 3) at every step until it has retracted: in along
    ``direction`` at the approach speed up to ``travel``, then back at the retract speed (the same
    floating-point operations per step as computing each step's position on its own)."""
    steps = np.arange(approach + retract + 1, dtype=np.float64)
    along = np.where(steps <= approach, np.minimum(steps * dt * motion.approach_speed, travel),
                     travel - (steps - approach) * dt * motion.retract_speed)
    return hand_start + along[:, None] * direction


def _teleport(scene: Scene, hand_pos: np.ndarray, hand_q: np.ndarray) -> None:
    """Put the hand, and the target in its grasp, at a pose (the collision-free travel)."""
    d = scene.data
    scene.move_hand(hand_pos, hand_q)
    target_pos, target_q = scene.grasp.target_world(hand_pos, hand_q)
    adr = scene.model.jnt_qposadr[scene.model.joint("target/free").id]
    d.qpos[adr:adr + 3] = target_pos
    d.qpos[adr + 3:adr + 7] = target_q
    d.qvel[:] = 0.0
    mujoco.mj_forward(scene.model, d)


class _RestWatch:
    """Counts the consecutive pose samples at which every tracked object is at rest."""

    def __init__(self, d: mujoco.MjData, bodies: np.ndarray) -> None:
        self._d = d
        self._bodies = bodies
        self._calm = 0

    def still(self, counting: bool) -> bool:
        """Take this sample (counted only when ``counting``: the hand has retracted); whether the
        objects have now been at rest for `REST_SAMPLES` samples in a row."""
        if not counting:
            return False
        vel = self._d.cvel[self._bodies]  # (rotation, translation) about each centre of mass
        speed, spin = fixed_sum(vel[:, 3:] ** 2, axis=1), fixed_sum(vel[:, :3] ** 2, axis=1)
        calm = bool(np.all(speed < REST_SPEED ** 2) and np.all(spin < REST_SPIN ** 2))
        self._calm = self._calm + 1 if calm else 0
        return self._calm >= REST_SAMPLES


def _check_glitch(d: mujoco.MjData) -> None:
    qvel = d.qvel
    if not (np.isfinite(d.qpos).all() and np.isfinite(qvel).all()):
        raise EpisodeRejected("nan", "the state became NaN")
    if np.abs(qvel).max(initial=0.0) > MAX_SPIN or np.abs(d.cvel[:, 3:]).max(initial=0.0) > MAX_SPEED:
        raise EpisodeRejected("exploded", "a body moved faster than physically plausible")
    if d.warning.number.any():  # names only when there are some (the check runs every TRACK_EVERY steps)
        raise EpisodeRejected("warning", ", ".join(physics.collision_warnings(d)))


def _tracker(scene: Scene, target_z: float) -> PoseTracker:
    """A tracker of every obstacle (from its settled pose) and the target (placed at ``target_z``)."""
    ids, bodies, shapes, heights = [], [], [], []
    for inst in scene.instances:
        if inst.role == "obstacle":
            k = inst.id - FIRST_OBSTACLE_ID
            shape, z = scene.obstacles[k].shape, scene.surfaces[scene.placements[k].surface].center[2]
        elif inst.role == "target":
            shape, z = scene.target.shape, target_z
        else:
            continue
        ids.append(inst.id)
        bodies.append(scene.model.body(inst.body).id)
        shapes.append(shape)
        heights.append(float(z))
    return PoseTracker(ids, bodies, shapes, heights)
