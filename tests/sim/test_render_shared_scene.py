"""The abstract scene that every renderer of the process shares draws what a scene of its own draws."""

import mujoco
import numpy as np

from bila_sim.world import render
from bila_sim.world.scene import HEAD_CAMERA, TARGET_CAMERA, make_scene


def _frames(renderer, scene) -> list[np.ndarray]:
    rgb, depth = renderer.rgbd(scene.data, HEAD_CAMERA)
    target_rgb, target_depth = renderer.rgbd(scene.data, TARGET_CAMERA)
    return [rgb, depth, renderer.segmentation(scene.data, HEAD_CAMERA), target_rgb, target_depth]


def test_a_model_drawn_after_another_in_the_shared_scene_gets_its_own_pixels():
    """One renderer at a time, as episodes use them: the shelf's many geoms are drawn first."""
    first = make_scene(1, destination="two_board_shelf", n_obstacles=6)
    second = make_scene(2, destination="desk", n_obstacles=2)
    first.observe()
    first.close()
    with render.Renderer(second.model, 96, 96) as shared:
        assert shared._scene is render._abstract_scene(first.model)  # noqa: SLF001 - the sharing under test
        drawn = _frames(shared, second)
    with render.Renderer(second.model, 96, 96) as own:
        own._scene = mujoco.MjvScene(second.model, maxgeom=render.MAX_GEOMS)  # noqa: SLF001 - a fresh one
        fresh = _frames(own, second)
    for a, b in zip(drawn, fresh, strict=True):
        assert np.array_equal(a, b)
    assert drawn[2].max() > 0 and np.isfinite(drawn[1]).any()
    second.close()
