"""PlacementTask: dm_env's own contract tests (EnvironmentTestMixin) on short episodes, the
dataset's scenes replayed through the task, named physics, seeds, bad input."""

import numpy as np
import pytest
from absl.testing import absltest
from dm_env import StepType, test_utils

import bila_sim
from bila_sim.data import depth_to_mm
from bila_sim.episode import MotionOptions, PlacementTask, placement_reward
from bila_sim.errors import ConfigError
from bila_sim.facts import Outcome
from bila_sim.world import SceneOptions

SMALL = SceneOptions(image_size=64, n_obstacles=(2, 3), settle_seconds=0.2)
SHORT = MotionOptions(settle_seconds=0.2, max_approach_seconds=1.0)


class PlacementTaskContractTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """reset / step / FIRST-LAST / specs, as dm_env checks every environment."""

    def make_object_under_test(self):
        return PlacementTask(seed=3, scene=SMALL, motion=SHORT)

    def make_action_sequence(self):
        # place, start the next episode, place again (at the image centre, then at a corner)
        for action in ([32.0, 32.0, 0.0], [0.0, 0.0, 0.0], [40.0, 20.0, 1.0], [0.0, 0.0, 0.0], [64.0, 64.0, 6.0]):
            yield np.array(action)


def test_the_scenes_are_the_datasets_and_its_placements_replay(tiny_data):
    """Episode k of PlacementTask(seed) is episode k of a dataset of that seed; its stored
    placement, given as the action (pixel, yaw), is the stored placement and scores as it did."""
    config = bila_sim.GeneratorConfig()
    data = bila_sim.DatasetDir(tiny_data)
    test = data.splits()["cam"]["test"]
    task = PlacementTask(seed=data.seed, scene=config.scene, motion=config.motion, episodes=test[:2])
    for index in test[:2]:
        first = task.reset()
        record = data.record(index)
        assert task.episode == index and first.step_type is StepType.FIRST
        assert np.array_equal(first.observation["rgb"], record.rgb)
        assert np.array_equal(depth_to_mm(first.observation["depth"]), depth_to_mm(record.depth))  # stored in mm
        assert np.array_equal(first.observation["segmentation"], record.segmentation)
        assert np.allclose(first.observation["head_intrinsics"], record.head_intrinsics, atol=1e-4)
        last = task.step(np.array([*record.placement_pixel, record.placement[3]]))
        assert last.step_type is StepType.LAST and last.discount == 0.0
        assert task.plan.surface == record.placement_surface
        assert np.allclose(task.plan.position, record.placement[:3], atol=1e-6)
        assert last.reward == (0.0 if record.collision else 1.0) == placement_reward(task.outcomes)
    task.close()


def test_physics_is_the_simulation_with_named_access():
    task = PlacementTask(seed=5, scene=SMALL, motion=SHORT)
    with pytest.raises(ConfigError, match="reset"):
        _ = task.physics
    task.reset()
    physics = task.physics
    assert physics.named.model.body_mass["target"] == pytest.approx(task.scene.model.body("target").mass[0])
    task.step(np.array([32.0, 32.0, 0.5]))
    assert np.array_equal(physics.named.data.xpos["target"], task.scene.data.body("target").xpos)
    assert task.physics is physics and task.result is not None and task.outcomes is task.result.outcomes
    task.reset()
    assert task.physics is not physics  # a new scene, a new Physics
    task.close()


def test_seeds_and_generators_give_the_same_episodes():
    def first_rgb(seed):
        task = PlacementTask(seed=seed, scene=SMALL, motion=SHORT)
        obs = task.reset().observation["rgb"]
        task.close()
        return obs

    generator = np.random.default_rng(7)
    assert np.array_equal(first_rgb(7), first_rgb(generator))
    assert generator.bit_generator.state == np.random.default_rng(7).bit_generator.state  # not advanced
    assert not np.array_equal(first_rgb(7), first_rgb(8))
    task = PlacementTask(seed=7)
    assert task.episode_rng(4).random() == bila_sim.episode_rng(7, 4).random()


def test_reward_is_a_function_of_the_outcomes():
    hit = Outcome("hit", 4, 5, 10, -1)
    assert placement_reward([]) == 1.0 and placement_reward([Outcome("pushed", 5, -1, 20, -1)]) == 1.0
    assert placement_reward([hit]) == 0.0 and placement_reward([Outcome("lands_on", 4, 6, 30, -1)]) == 0.0
    task = PlacementTask(seed=3, scene=SMALL, motion=SHORT, reward=lambda outcomes: -float(len(outcomes)))
    task.reset()
    step = task.step(np.array([32.0, 32.0, 0.0]))
    assert step.reward == -len(task.outcomes)
    task.close()


def test_bad_input_is_a_config_error():
    with pytest.raises(ConfigError, match="seed"):
        PlacementTask(seed=-1)
    with pytest.raises(ConfigError, match="episodes"):
        PlacementTask(episodes=[])
    with pytest.raises(ConfigError, match="image_size"):
        PlacementTask(scene=SceneOptions(image_size=8))
    task = PlacementTask(seed=3, scene=SMALL, motion=SHORT)
    task.reset()
    for action in ([100.0, 10.0, 0.0], [10.0, 10.0], "centre", [10.0, 10.0, -1.0]):
        with pytest.raises(ConfigError, match=r"not a placement \(u, v, yaw\)"):
            task.step(action)
    assert task.step([10.0, 10.0, 0.0]).last()  # the bad actions changed nothing
    task.close()
