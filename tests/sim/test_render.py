"""Rendering under EGL: real pixels, and depth, segmentation and the camera model agree."""

import json
import subprocess
import sys

import numpy as np
import pytest

import bila_sim
from bila_sim.viz import colorize_depth, colorize_segmentation
from bila_sim.world import catalog
from bila_sim.world.cameras import CameraInfo
from bila_sim.world.physics import VISUAL_GROUP
from bila_sim.world.scene import make_scene


def _surface_point(scene, body: str) -> np.ndarray:
    """The vertex of the body's visual meshes nearest its centre of mass: a point on the object."""
    m, d = scene.model, scene.data
    body_id = m.body(body).id
    points = []
    for g in np.flatnonzero((m.geom_bodyid == body_id) & (m.geom_group == VISUAL_GROUP)):
        mesh = m.geom_dataid[g]
        verts = m.mesh_vert[m.mesh_vertadr[mesh]:m.mesh_vertadr[mesh] + m.mesh_vertnum[mesh]]
        points.append(verts @ d.geom_xmat[g].reshape(3, 3).T + d.geom_xpos[g])
    points = np.concatenate(points)
    return points[np.argmin(np.linalg.norm(points - d.body(body).xipos, axis=1))]


def _window_label(seg: np.ndarray, u: float, v: float) -> int:
    """Most common label in the 3x3 pixels around (u, v)."""
    r, c = int(v), int(u)
    patch = seg[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2].ravel()
    return int(np.bincount(patch).argmax())


def test_images_are_not_trivial():
    scene = make_scene(0, destination="desk")
    obs = scene.observe()
    assert obs.rgb.shape == (224, 224, 3) and obs.rgb.dtype == np.uint8
    assert obs.rgb.std() > 20 and len(np.unique(obs.rgb.reshape(-1, 3), axis=0)) > 500
    assert obs.depth.dtype == np.float32 and np.isfinite(obs.depth).mean() > 0.99
    assert 0.3 < np.median(obs.depth) < 3.0
    labels = set(np.unique(obs.segmentation))
    assert 1 in labels and len(labels & {i.id for i in scene.instances if i.role == "obstacle"}) >= 1
    assert obs.target_rgb.std() > 10 and np.isfinite(obs.target_depth).any()
    scene.close()


@pytest.mark.parametrize("index, name", list(enumerate(o.name for o in catalog.obstacles())))
def test_segmentation_and_depth_agree_with_the_camera_model(index, name):
    """Each obstacle alone on a destination: its centre projects onto its own label and depth."""
    dest = catalog.DESTINATIONS[index % len(catalog.DESTINATIONS)].name
    scene = make_scene(index, destination=dest, obstacles=(name,))
    obs = scene.observe()
    inst = scene.instance(name)
    point = _surface_point(scene, inst.body)
    (u, v), depth = (x[0] for x in obs.head_camera.project(point))
    assert 0 <= u < 224 and 0 <= v < 224, "obstacle outside the head camera's view"
    assert _window_label(obs.segmentation, u, v) == inst.id
    # The nearest surface in the 3x3 window (the point may lie on the silhouette).
    surface = float(obs.depth[int(v) - 1:int(v) + 2, int(u) - 1:int(u) + 2].min())
    reach = np.linalg.norm(scene.obstacles[0].size)  # the object itself may be in front of the point
    assert depth - reach <= surface <= depth + 0.005, (surface, depth)
    scene.close()


def test_target_is_seen_by_the_closeup_camera():
    scene = make_scene(1, target="plastic_bottle")
    obs = scene.observe()
    (u, v), depth = (x[0] for x in obs.target_camera.project(_surface_point(scene, "target")))
    seg = scene.instance_mask(scene.renderer.segmentation(scene.data, "target_closeup"))
    assert _window_label(seg, u, v) == scene.instance("plastic_bottle").id
    assert depth - 0.1 <= obs.target_depth[int(v), int(u)] <= depth + 0.005
    scene.close()


def test_intrinsics_and_extrinsics_are_consistent():
    scene = make_scene(2)
    cam = scene.observe().head_camera
    K, T = cam.intrinsics, cam.extrinsics
    point = np.array([0.1, -0.05, 0.75])
    p_cam = np.linalg.inv(T) @ np.append(point, 1.0)
    uvw = K @ p_cam[:3]
    uv, depth = cam.project(point)
    assert np.allclose(uvw[:2] / uvw[2], uv[0]) and np.isclose(p_cam[2], depth[0])
    assert np.isclose(np.linalg.det(T[:3, :3]), 1.0)
    back = CameraInfo.from_stored(cam.name, K.astype(np.float32), T.astype(np.float32), cam.width, cam.height)
    assert np.allclose(back.project(point)[0], uv, atol=1e-3)  # what a shard stores is the same camera


def test_observation_strip_shows_the_four_views_side_by_side():
    """`bila_sim.observation_strip` (what a notebook shows of ``scene.observe()``)."""
    scene = make_scene(0, destination="desk")
    obs = scene.observe()
    scene.close()
    strip = bila_sim.observation_strip(obs)
    assert strip.shape == (224, 4 * 224, 3) and strip.dtype == np.uint8
    rgb, depth, segmentation, target = np.split(strip, 4, axis=1)
    assert np.array_equal(rgb, obs.rgb) and np.array_equal(target, obs.target_rgb)
    assert np.array_equal(segmentation, colorize_segmentation(obs.segmentation))
    assert np.array_equal(depth, colorize_depth(obs.depth)) and depth.std() > 10


def test_building_a_scene_starts_no_gl_and_no_torch():
    """Importing bila_sim and building a scene leave the GL context unstarted (and torch unloaded); the
    first observation starts it. (The render module itself is imported with the package; it makes its
    one GL context on first use, never at import.)"""
    code = ("import json, sys, bila_sim; from bila_sim.world import render; scene = bila_sim.make_scene(0);"
            "built = [render.has_gl_context(), 'torch' in sys.modules]; scene.observe();"
            "print(json.dumps([built, render.has_gl_context()]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout) == [[False, False], True]
