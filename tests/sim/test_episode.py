"""Episodes in constructed scenes: the outcomes that must follow from a placement.

Each outcome test builds one scene (no random sampling), drives the target along a known
path and checks the outcome kinds, their subjects, their order in time and their causes
with the contact that shows each cause, as a person would say what happened.
"""

from types import SimpleNamespace

import mujoco
import numpy as np
import pytest

from bila_sim.episode.events import MERGE_GAP, ContactRecorder
from bila_sim.episode.policy import GeometricAttention, PlacementPolicy, Plan
from bila_sim.episode.run import REST_SPEED, REST_SPIN, MotionOptions, act, approach_path
from bila_sim.facts import DESTINATION_ID, FIRST_OBSTACLE_ID, STATES, TARGET_ID
from bila_sim.world.scene import SceneOptions, make_scene, sample_scene

MOTION = MotionOptions()
PUSH = MotionOptions(release_on_contact=False)
"""The hand drives the target down to the release height through whatever is there."""


def _move_obstacle(scene, name: str, x: float, y: float) -> None:
    """Put obstacle ``name`` at (x, y) on its surface and let it settle there."""
    inst = scene.instance(name)
    adr = scene.model.jnt_qposadr[scene.model.joint(f"{inst.body}/free").id]
    scene.reset()
    scene.data.qpos[adr:adr + 2] = (x, y)
    mujoco.mj_forward(scene.model, scene.data)
    scene.step(250)
    scene.data.qvel[:] = 0.0
    scene.settled_qpos = scene.data.qpos.copy()


def _plan(scene, x: float, y: float) -> Plan:
    surface = scene.surfaces[0]
    return Plan(0, np.array([x, y, surface.center[2]]), 0.0, np.zeros(2), 0.0, "low",
                np.zeros((scene.options.image_size,) * 2, np.uint8))


def _sweep(scene, x0: float, x1: float, y: float, height: float, motion: MotionOptions = PUSH):
    """Drive the target along x from ``x0`` to ``x1`` at ``height`` above the surface."""
    z = scene.surfaces[0].center[2] + height
    path = (np.array([x0, y, z]), np.array([x1, y, z]))
    return act(scene, _plan(scene, x1, y), motion, path=path)


def _named(result, scene) -> list[tuple[str, str, str]]:
    """The outcomes as (kind, subject, object) names, in list order."""
    names = {i.id: i.name for i in scene.instances}
    return [(o.kind, names[o.subject], names.get(o.object, "-")) for o in result.outcomes]


def _index(result, scene, kind: str, subject: str, obj: str = "-") -> int:
    return _named(result, scene).index((kind, subject, obj))


def _check_record(result) -> None:
    """What every outcome list promises: time order, and evidence for a cause that is the
    causing interaction's own contact, involves the subject and began no later than it."""
    steps = [o.step for o in result.outcomes]
    assert steps == sorted(steps)
    for o in result.outcomes:
        assert -1 <= o.cause < len(result.outcomes)
        if o.evidence >= 0:
            event = result.events[o.evidence]
            cause = result.outcomes[o.cause]
            assert {event.a, event.b} == {cause.subject, cause.object}
            assert o.subject in (event.a, event.b) and event.onset <= o.step
            assert o.impulse == event.impulse > 0.0 and o.evidenced
        else:
            assert o.impulse == 0.0 and not o.evidenced


def _assert_caused_by(result, consequence: int, cause: int) -> None:
    o = result.outcomes[consequence]
    assert o.cause == cause and o.evidenced
    assert o.step >= result.outcomes[cause].step


def test_released_in_empty_space_collides_with_nothing():
    scene = make_scene(0, destination="desk", target="soda_can", obstacles=("apple",))
    surface = scene.surfaces[0]
    _move_obstacle(scene, "apple", surface.center[0] + 0.25, surface.center[1])
    result = act(scene, _plan(scene, surface.center[0] - 0.2, surface.center[1]), MOTION)
    assert result.outcomes == []
    assert all(TARGET_ID not in (e.a, e.b) or DESTINATION_ID in (e.a, e.b) for e in result.events)
    scene.close()


@pytest.mark.parametrize("obstacle", ["pepper_mill", "book"])
def test_obstacle_knocked_over_tips_over(obstacle):
    scene = make_scene(2, destination="low_table", target="milk_carton", obstacles=(obstacle,))
    pos = scene.body_pose(scene.instance(obstacle).body)[0]
    result = act(scene, _plan(scene, pos[0] + 0.045, pos[1]), PUSH)
    _check_record(result)
    outcomes = set(_named(result, scene))
    assert ("hit", "milk_carton", obstacle) in outcomes
    assert {("tips_over", obstacle, "-"), ("falls_off", obstacle, "low_table")} & outcomes
    scene.close()


def test_approach_starts_clear_of_every_obstacle():
    scene = make_scene(3, destination="desk", n_obstacles=6)
    plan = _plan(scene, *scene.surfaces[0].center[:2])
    start, end = approach_path(scene, plan, MOTION)
    tallest = max(scene.body_pose(i.body)[0][2] + o.size[2]
                  for i, o in zip([i for i in scene.instances if i.role == "obstacle"], scene.obstacles,
                                  strict=True))
    assert start[2] >= tallest + MOTION.clearance - 1e-9
    assert np.allclose(start[:2], end[:2]) and np.isclose(end[2], plan.position[2] + MOTION.release_height)
    scene.close()


def test_contact_events_store_their_impulse():
    scene = make_scene(0, destination="desk", target="milk_carton", obstacles=("tissue_box",))
    c = scene.surfaces[0].center
    _move_obstacle(scene, "tissue_box", c[0], c[1])
    # The whole settle: the longer the carton stands, the less its landing weighs in the impulse.
    whole_settle = MotionOptions(release_on_contact=False, stop_at_rest=False)
    result = _sweep(scene, c[0] - 0.2, c[0] + 0.02, c[1], 0.01, whole_settle)
    dt = scene.model.opt.timestep
    for e in result.events:
        # the pair's normal force over all its steps: at least its peak for one step
        assert e.peak_force * dt <= e.impulse + 1e-12
        assert e.impulse > 0.0
    # Once let go the carton stands on the desk to the end: the desk carries its weight
    # (plus the small landing), so the event's impulse is about m g t.
    resting = next(e for e in result.events if {e.a, e.b} == {DESTINATION_ID, TARGET_ID})
    weight = scene.target.mass * -scene.model.opt.gravity[2] * (resting.offset - resting.onset + 1) * dt
    assert weight <= resting.impulse <= 1.1 * weight
    scene.close()


@pytest.mark.parametrize("sphere", ["apple", "lemon"])
def test_sphere_pushed_rolls_and_never_tips_over(sphere):
    scene = make_scene(0, destination="desk", target="milk_carton", obstacles=(sphere,))
    c = scene.surfaces[0].center
    _move_obstacle(scene, sphere, c[0], c[1])
    result = _sweep(scene, c[0] - 0.15, c[0] + 0.05, c[1], 0.02)
    _check_record(result)
    named = _named(result, scene)
    assert named[0] == ("hit", "milk_carton", sphere)
    assert ("rolls", sphere, "-") in named
    assert not any(kind == "tips_over" and subject == sphere for kind, subject, _ in named)
    _assert_caused_by(result, _index(result, scene, "rolls", sphere), 0)
    scene.close()


def test_tennis_ball_released_onto_an_apple_rolls_off_it():
    scene = make_scene(0, destination="desk", target="tennis_ball", obstacles=("apple",))
    c = scene.surfaces[0].center
    _move_obstacle(scene, "apple", c[0], c[1])
    apple = scene.body_pose(scene.instance("apple").body)[0]
    result = act(scene, _plan(scene, apple[0] + 0.03, apple[1]), MOTION)  # just off its top
    _check_record(result)
    named = _named(result, scene)
    assert named[0] == ("hit", "tennis_ball", "apple")
    rolls = _index(result, scene, "rolls", "tennis_ball")
    _assert_caused_by(result, rolls, 0)
    assert not [kind for kind, subject, _ in named if kind == "tips_over"]
    scene.close()


@pytest.mark.parametrize("bottle", ["black_soy_sauce_bottle", "pepper_mill"])
def test_bottle_hit_high_tips_over_and_any_roll_comes_after(bottle):
    scene = make_scene(0, destination="desk", target="milk_carton", obstacles=(bottle,))
    c = scene.surfaces[0].center
    _move_obstacle(scene, bottle, c[0], c[1])
    result = _sweep(scene, c[0] - 0.15, c[0] + 0.05, c[1], 0.10)  # 10 cm up a 15-18 cm bottle
    _check_record(result)
    named = _named(result, scene)
    assert named[0] == ("hit", "milk_carton", bottle)
    tip = _index(result, scene, "tips_over", bottle)
    _assert_caused_by(result, tip, 0)
    assert result.outcomes[tip].step > result.outcomes[0].step
    assert not any(subject == bottle and kind in ("pushed", "falls_off") for kind, subject, _ in named)
    if ("rolls", bottle, "-") in named:  # on its side it may roll on, never before it tipped
        roll = _index(result, scene, "rolls", bottle)
        assert roll > tip and result.outcomes[roll].step > result.outcomes[tip].step
        assert result.outcomes[roll].cause == 0
    scene.close()


def test_upright_cylinder_tips_over_then_rolls():
    scene = make_scene(0, destination="desk", target="milk_carton", obstacles=("black_soy_sauce_bottle",))
    c = scene.surfaces[0].center
    _move_obstacle(scene, "black_soy_sauce_bottle", c[0], c[1])
    # 5 mm beside the bottle's axis: pushed exactly head-on it falls straight along the push, and
    # whether it then rolls is decided by the last bits of the physics (4-8 mm off, it rolls).
    result = _sweep(scene, c[0] - 0.15, c[0] + 0.05, c[1] + 0.005, 0.12)
    _check_record(result)
    tip = _index(result, scene, "tips_over", "black_soy_sauce_bottle")
    roll = _index(result, scene, "rolls", "black_soy_sauce_bottle")
    assert tip < roll and result.outcomes[tip].step < result.outcomes[roll].step
    scene.close()


def test_lying_cylinder_swept_across_does_not_tip_over():
    scene = make_scene(0, destination="desk", target="milk_carton", obstacles=("flashlight",))
    c = scene.surfaces[0].center
    _move_obstacle(scene, "flashlight", c[0], c[1])
    body = scene.data.body(scene.instance("flashlight").body)
    axis = body.xmat.reshape(3, 3)[:2, 0] / np.linalg.norm(body.xmat.reshape(3, 3)[:2, 0])
    across = np.array([-axis[1], axis[0], 0.0])  # horizontal, square to its long axis
    z = np.array([0.0, 0.0, c[2] + 0.01 - body.xpos[2]])
    path = (body.xpos + z - 0.17 * across, body.xpos + z + 0.03 * across)
    result = act(scene, _plan(scene, *path[1][:2]), PUSH, path=path)
    _check_record(result)
    named = _named(result, scene)
    assert named[0] == ("hit", "milk_carton", "flashlight")
    moved = [kind for kind, subject, _ in named[1:] if subject == "flashlight"]
    assert len(moved) == 1 and moved[0] in ("rolls", "pushed")  # rolled or slid, never tipped
    _assert_caused_by(result, _index(result, scene, moved[0], "flashlight"), 0)
    scene.close()


@pytest.mark.parametrize("box", ["tissue_box", "book"])
def test_heavy_box_is_pushed_not_tipped(box):
    scene = make_scene(0, destination="desk", target="milk_carton", obstacles=(box,))
    c = scene.surfaces[0].center
    _move_obstacle(scene, box, c[0], c[1])
    result = _sweep(scene, c[0] - 0.2, c[0] + 0.02, c[1], 0.01)
    _check_record(result)
    named = _named(result, scene)
    assert named[0][0] == "hit" and named[0][2] == box  # the target, or the hand for the low book
    pushed = _index(result, scene, "pushed", box)
    _assert_caused_by(result, pushed, 0)
    assert not any(subject == box and kind != "pushed" for kind, subject, _ in named[1:])
    scene.close()


def test_obstacle_near_the_edge_is_pushed_off_and_falls_off():
    scene = make_scene(1, destination="desk", target="milk_carton", obstacles=("apple",))
    surface = scene.surfaces[0]
    front = surface.center[1] - surface.half[1] - 0.03 + 0.035  # apple centre 3.5 cm inside the edge
    _move_obstacle(scene, "apple", surface.center[0], front)
    z = surface.center[2] + 0.01
    path = (np.array([surface.center[0], front + 0.12, z]), np.array([surface.center[0], front - 0.05, z]))
    result = act(scene, _plan(scene, *path[1][:2]), PUSH, path=path)
    _check_record(result)
    named = _named(result, scene)
    assert named[0] == ("hit", "milk_carton", "apple")
    falls = _index(result, scene, "falls_off", "apple", "desk")
    _assert_caused_by(result, falls, 0)
    assert [subject for kind, subject, _ in named].count("apple") == 1  # falls off, nothing else
    scene.close()


def test_target_released_above_an_obstacle_lands_on_it():
    scene = make_scene(0, destination="desk", target="toy_block", obstacles=("tissue_box",))
    box = scene.body_pose(scene.instance("tissue_box").body)[0]
    result = act(scene, _plan(scene, box[0], box[1]), MOTION)
    _check_record(result)
    hit = _index(result, scene, "hit", "toy_block", "tissue_box")
    lands = _index(result, scene, "lands_on", "toy_block", "tissue_box")
    assert hit < lands and result.outcomes[lands].step == result.outcomes[hit].step
    _assert_caused_by(result, lands, hit)
    assert not any(subject == "toy_block" and kind != "hit" and kind != "lands_on"
                   for kind, subject, _ in _named(result, scene))
    scene.close()


def test_chain_target_hits_a_which_knocks_b():
    scene = make_scene(0, destination="desk", target="milk_carton",
                       obstacles=("tissue_box", "black_soy_sauce_bottle"))
    c = scene.surfaces[0].center
    _move_obstacle(scene, "tissue_box", c[0], c[1])
    _move_obstacle(scene, "black_soy_sauce_bottle", c[0] + 0.17, c[1])
    result = _sweep(scene, c[0] - 0.2, c[0] + 0.05, c[1], 0.01)
    _check_record(result)
    named = _named(result, scene)
    hit = _index(result, scene, "hit", "milk_carton", "tissue_box")
    knocks = _index(result, scene, "knocks", "tissue_box", "black_soy_sauce_bottle")
    assert hit < knocks and result.outcomes[hit].step < result.outcomes[knocks].step
    _assert_caused_by(result, knocks, hit)
    # The knock's evidence is how the target moved the box: their contact, begun before the knock.
    evidence = result.events[result.outcomes[knocks].evidence]
    ids = {scene.instance("milk_carton").id, scene.instance("tissue_box").id}
    assert {evidence.a, evidence.b} == ids and evidence.impulse > 0.0
    assert ("hit", "milk_carton", "black_soy_sauce_bottle") not in named
    # What became of the bottle was caused by the knock, shown by the box-bottle contact.
    bottle = next(i for i, (kind, subject, _) in enumerate(named)
                  if subject == "black_soy_sauce_bottle" and kind != "knocks")
    _assert_caused_by(result, bottle, knocks)
    scene.close()


def test_random_episodes_with_spheres_never_tip_them_over():
    """Real sampled scenes of apples and lemons, placements by the real policy (risky ones, to
    touch them): a sphere may roll, be pushed or fall off, never tip over. Seed 7's orange
    rolls away turning 69 degrees, which the tilt test alone called tipping over."""
    policy = PlacementPolicy(risk_mix=1.0)
    moved = []
    for seed in range(8):
        rng = np.random.default_rng(seed)
        scene = sample_scene(rng, SceneOptions(destination="desk", obstacle_pool=("apple", "lemon"),
                                               n_obstacles=4, image_size=64))
        obs = scene.observe()
        plan = policy.plan(scene, obs, GeometricAttention()(scene, obs), rng)
        result = act(scene, plan, MOTION)
        _check_record(result)
        spheres = {i.id for i in scene.instances if i.id >= FIRST_OBSTACLE_ID}
        if scene.target.shape == "sphere":
            spheres.add(scene.instance(scene.target.name).id)
        assert not [o for o in result.outcomes if o.kind == "tips_over" and o.subject in spheres]
        moved += [o.kind for o in result.outcomes if o.kind in STATES and o.subject in spheres]
        scene.close()
    assert "rolls" in moved and "falls_off" in moved


def _resting(scene) -> bool:
    """Whether every obstacle and the target move slower than the rest thresholds now."""
    bodies = [scene.model.body(i.body).id for i in scene.instances if i.role in ("obstacle", "target")]
    vel = scene.data.cvel[bodies]
    return bool(np.all(np.linalg.norm(vel[:, 3:], axis=1) < REST_SPEED)
                and np.all(np.linalg.norm(vel[:, :3], axis=1) < REST_SPIN))


def test_the_settling_stops_once_everything_rests_and_nothing_else_changes():
    """A can let go in empty space stands still well before the 0.7 s of settling are over:
    the early stop ends there, at rest, with the outcomes and contacts of the whole settle
    (the can's resting contact with the desk just ends earlier)."""
    scene = make_scene(0, destination="desk", target="soda_can", obstacles=("apple",))
    surface = scene.surfaces[0]
    _move_obstacle(scene, "apple", surface.center[0] + 0.25, surface.center[1])
    plan = _plan(scene, surface.center[0] - 0.2, surface.center[1])
    whole = act(scene, plan, MotionOptions(stop_at_rest=False))
    early = act(scene, plan, MOTION)
    assert _resting(scene)
    settle = int(np.ceil(MOTION.settle_seconds / scene.model.opt.timestep))
    assert early.steps < whole.steps - settle / 2
    assert early.outcomes == whole.outcomes == [] and early.release_step == whole.release_step
    assert [(e.a, e.b, e.onset) for e in early.events] == [(e.a, e.b, e.onset) for e in whole.events]
    assert all(e.offset < early.steps for e in early.events)
    scene.close()


def test_a_rolling_ball_is_not_cut_off():
    """The pushed apple rolls on after the hand has stopped: the simulation goes on until it
    rests, so it ends where the whole settle leaves it (within what `REST_SPEED` allows)."""
    scene = make_scene(0, destination="desk", target="milk_carton", obstacles=("apple",))
    c = scene.surfaces[0].center
    _move_obstacle(scene, "apple", c[0], c[1])
    z = c[2] + 0.02
    path = (np.array([c[0] - 0.15, c[1], z]), np.array([c[0] + 0.05, c[1], z]))
    apple = scene.model.body(scene.instance("apple").body).id
    whole = act(scene, _plan(scene, c[0] + 0.05, c[1]), MotionOptions(release_on_contact=False, stop_at_rest=False),
                path=path)
    at_end = scene.data.xipos[apple].copy()
    early = act(scene, _plan(scene, c[0] + 0.05, c[1]), PUSH, path=path)
    assert _resting(scene)
    assert early.outcomes == whole.outcomes and ("rolls", "apple", "-") in _named(early, scene)
    assert np.linalg.norm(scene.data.xipos[apple] - at_end) < REST_SPEED * MOTION.settle_seconds
    scene.close()


def test_contact_events_merge_gaps_as_the_step_by_step_rule_did():
    """Contacts of one pair at most MERGE_GAP + 1 steps apart are one event (the per-step rule
    closed an event only after a step with no contact more than MERGE_GAP steps after its last),
    and an event's impulse is its forces times the timestep, added in order."""
    geom_instance = np.array([0, TARGET_ID, FIRST_OBSTACLE_ID], np.uint8)
    recorder = ContactRecorder(geom_instance, 0.002)
    touching_steps = [0, 1, 1 + MERGE_GAP + 1, 40, 40 + MERGE_GAP + 2]
    forces = [1.0, 3.0, 2.0, 0.5, 0.25]
    for step in range(60):
        hit = step in touching_steps
        force = forces[touching_steps.index(step)] if hit else 0.0
        data = SimpleNamespace(
            ncon=1 if hit else 0, efc_force=np.array([force]),
            contact=SimpleNamespace(geom=np.array([[1, 2]]), efc_address=np.array([0]),
                                    pos=np.array([[0.1 * step, 0.0, 0.0]])))
        assert recorder.record(step, data) is hit
    events = recorder.events()
    assert [(e.a, e.b, e.onset, e.offset) for e in events] == [
        (TARGET_ID, FIRST_OBSTACLE_ID, 0, 1 + MERGE_GAP + 1), (TARGET_ID, FIRST_OBSTACLE_ID, 40, 40),
        (TARGET_ID, FIRST_OBSTACLE_ID, 40 + MERGE_GAP + 2, 40 + MERGE_GAP + 2)]
    assert events[0].peak_force == 3.0 and events[0].location == (0.1, 0.0, 0.0)
    assert events[0].impulse == (1.0 * 0.002 + 3.0 * 0.002) + 2.0 * 0.002
