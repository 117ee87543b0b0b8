"""Episodes in constructed scenes: the outcomes that must follow from a placement."""

import mujoco
import numpy as np
import pytest

from bila_sim.episode.policy import Plan
from bila_sim.episode.run import MotionOptions, act, approach_path
from bila_sim.facts import DESTINATION_ID, TARGET_ID
from bila_sim.world.scene import make_scene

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


def _outcomes(result, scene) -> set[tuple[str, str, str]]:
    names = {i.id: i.name for i in scene.instances}
    return {(o.kind, names.get(o.subject, "-"), names.get(o.object, "-")) for o in result.outcomes}


def test_released_above_an_obstacle_hits_it():
    scene = make_scene(0, destination="desk", target="toy_block", obstacles=("tissue_box",))
    box = scene.body_pose(scene.instance("tissue_box").body)[0]
    result = act(scene, _plan(scene, box[0], box[1]), MOTION)
    assert ("hit", "toy_block", "tissue_box") in _outcomes(result, scene)
    scene.close()


def test_released_in_empty_space_collides_with_nothing():
    scene = make_scene(0, destination="desk", target="soda_can", obstacles=("apple",))
    surface = scene.surfaces[0]
    _move_obstacle(scene, "apple", surface.center[0] + 0.25, surface.center[1])
    result = act(scene, _plan(scene, surface.center[0] - 0.2, surface.center[1]), MOTION)
    assert result.outcomes == []
    assert all(TARGET_ID not in (e.a, e.b) or DESTINATION_ID in (e.a, e.b) for e in result.events)
    scene.close()


def test_obstacle_pushed_over_the_edge_falls_off():
    scene = make_scene(1, destination="desk", target="milk_carton", obstacles=("apple",))
    surface = scene.surfaces[0]
    front = surface.center[1] - surface.half[1] - 0.03 + 0.035  # apple centre 3.5 cm inside the edge
    _move_obstacle(scene, "apple", surface.center[0], front)
    # Sweep the target along the desk, towards the robot, through the apple.
    z = surface.center[2] + 0.01
    path = (np.array([surface.center[0], front + 0.12, z]), np.array([surface.center[0], front - 0.05, z]))
    result = act(scene, _plan(scene, *path[1][:2]), PUSH, path=path)
    assert ("falls_off", "apple", "desk") in _outcomes(result, scene)
    scene.close()


@pytest.mark.parametrize("obstacle", ["pepper_mill", "book"])
def test_obstacle_knocked_over_tips_over(obstacle):
    scene = make_scene(2, destination="low_table", target="milk_carton", obstacles=(obstacle,))
    pos = scene.body_pose(scene.instance(obstacle).body)[0]
    result = act(scene, _plan(scene, pos[0] + 0.045, pos[1]), PUSH)
    outcomes = _outcomes(result, scene)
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
