"""Scenes: sampling, determinism, settling, the hand and its grasp, bad requests."""

import mujoco
import numpy as np
import pytest

from bila_sim.errors import ConfigError, SceneSamplingError, UnknownNameError
from bila_sim.world import catalog
from bila_sim.world.scene import SceneOptions, make_scene, sample_scene


@pytest.fixture(scope="module", params=[d.name for d in catalog.DESTINATIONS])
def scene(request):
    s = make_scene(11, destination=request.param)
    yield s
    s.close()


def test_obstacles_rest_on_the_workspace(scene):
    assert 2 <= len(scene.obstacles) <= 10
    obstacles = [i for i in scene.instances if i.role == "obstacle"]
    for inst, place in zip(obstacles, scene.placements, strict=True):
        pos, quat = scene.body_pose(inst.body)
        surface = scene.surfaces[place.surface]
        assert abs(pos[2] - surface.center[2]) < 0.005, inst.name
        assert np.all(np.abs(pos[:2] - np.asarray(surface.center[:2])) <= np.asarray(surface.half) + 0.01)
        assert abs(quat[0] ** 2 + quat[3] ** 2 - 1.0) < 1e-3, f"{inst.name} tipped while settling"
        assert np.linalg.norm(scene.data.body(inst.body).cvel) < 1e-9  # settled state has zero velocity


def test_hand_holds_the_target_until_released(scene):
    scene.reset()
    start, _ = scene.body_pose("target")
    scene.step(250)
    held, _ = scene.body_pose("target")
    assert np.linalg.norm(held - start) < 0.005
    scene.release()
    scene.step(100)
    dropped, _ = scene.body_pose("target")
    assert dropped[2] < held[2] - 0.03
    scene.reset()
    assert np.allclose(scene.body_pose("target")[0], start)


def test_approach_direction_follows_the_destination(scene):
    forearm, _ = scene.body_pose("forearm")
    hand, _ = scene.body_pose("hand")
    axis = (forearm - hand) / np.linalg.norm(forearm - hand)
    if scene.destination.approach == "above":
        assert axis[2] > 0.99  # forearm above the hand, fingers down
    else:
        assert axis[1] < -0.99  # forearm towards the robot, fingers into the shelf


def _contact_bodies(scene) -> set[frozenset[str]]:
    body = lambda g: scene.model.body(scene.model.geom_bodyid[g]).name  # noqa: E731
    return {frozenset((body(c.geom1), body(c.geom2))) for c in scene.data.contact}


@pytest.mark.parametrize("part, lift", [("hand", 0.0), ("forearm", -0.172)])
def test_hand_and_forearm_collide_with_obstacles(part, lift):
    """Put the hand (or the forearm) through the bear: MuJoCo must report that contact."""
    scene = make_scene(3, destination="desk", obstacles=("teddy_bear",))
    bear = scene.instance("teddy_bear").body
    centre = scene.data.body(bear).xipos.copy()
    scene.move_hand(centre + np.array([0.0, 0.0, lift]))
    mujoco.mj_forward(scene.model, scene.data)
    assert frozenset((part, bear)) in _contact_bodies(scene)


def test_same_seed_same_scene_different_seed_different_scene():
    a, b, c = make_scene(5), make_scene(5), make_scene(6)
    assert a.spec.to_xml() == b.spec.to_xml()
    assert np.array_equal(a.settled_qpos, b.settled_qpos)
    assert a.spec.to_xml() != c.spec.to_xml()
    pixels_a, pixels_b = a.observe().rgb, b.observe().rgb
    assert np.array_equal(pixels_a, pixels_b)
    assert not np.array_equal(pixels_a, c.observe().rgb)
    for s in (a, b, c):
        s.close()


def test_seed_zero_is_a_seed():
    assert make_scene(0).spec.to_xml() != make_scene(1).spec.to_xml()


def test_explicit_choices_are_respected():
    s = make_scene(2, room="kitchen", destination="low_table", target="hourglass",
                   obstacles=("apple", "camera", "apple"))
    assert (s.room.name, s.destination.name, s.target.name) == ("kitchen", "low_table", "hourglass")
    assert [o.name for o in s.obstacles] == ["apple", "camera", "apple"]


def test_crowded_scenes_are_possible():
    s = make_scene(4, destination="desk", n_obstacles=12)
    assert len(s.obstacles) == 12


@pytest.mark.parametrize("options, error, text", [
    (dict(room="garage"), UnknownNameError, "valid room names are"),
    (dict(destination="bed"), UnknownNameError, "side_table"),
    (dict(target="apple"), UnknownNameError, "valid target names are"),
    (dict(obstacles=("apple", "spoon")), UnknownNameError, "valid obstacle names are"),
    (dict(n_obstacles=-1), ConfigError, "n_obstacles"),
    (dict(n_obstacles=(5, 2)), ConfigError, "n_obstacles"),
    (dict(image_size=4), ConfigError, "image_size"),
    (dict(destination="side_table", n_obstacles=30), SceneSamplingError, "fewer obstacles"),
])
def test_bad_requests_raise_clear_errors(options, error, text):
    with pytest.raises(error, match=text):
        sample_scene(np.random.default_rng(0), SceneOptions(**options))
