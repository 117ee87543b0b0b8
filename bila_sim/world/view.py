"""What the head camera shows of each object before the robot acts, as `bila_sim.facts.Thing`s.

The captions' spatial words (`bila_sim.language.relations`) are computed from
these, so they are the viewer's: positions in the head camera frame, visibility
from the segmentation the camera rendered. Everything comes from the settled
scene and the observation already taken, so it costs a few matrix products.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from bila_sim.facts import FIRST_OBSTACLE_ID, Thing
from bila_sim.world.assets import outline_at
from bila_sim.world.canonical import matmul
from bila_sim.world.furniture import board_tops
from bila_sim.world.scene import Observation, Scene


def scene_things(scene: Scene, observation: Observation) -> tuple[Thing, ...]:
    """The target and every obstacle, in instance-id order, as the head camera sees them settled."""
    world_from_cam = observation.head_camera.extrinsics
    rot, origin = world_from_cam[:3, :3], world_from_cam[:3, 3]
    pixels = np.bincount(observation.segmentation.ravel(), minlength=256)
    out = []
    for inst in scene.instances:
        if inst.role == "target":
            kind, board, edge = scene.target, -1, math.inf
        elif inst.role == "obstacle":
            kind = scene.obstacles[inst.id - FIRST_OBSTACLE_ID]
            board = scene.placements[inst.id - FIRST_OBSTACLE_ID].surface
        else:
            continue
        qpos = scene.settled_qpos_of(inst.body)
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, qpos[3:])
        mat = mat.reshape(3, 3)
        centre = qpos[:3] + matmul(mat, np.array([0.0, 0.0, kind.size[2] / 2]))
        yaw = math.atan2(mat[1, 0], mat[0, 0])
        if board >= 0:
            edge = _edge_distance(scene, board, inst.name, qpos[:2], yaw)
        # Rounded to float32, as the shards store them: a stored episode re-captioned from its
        # record then states exactly the relations the live run stated.
        cam = matmul(rot.T, centre - origin).astype(np.float32)
        foot = np.array([qpos[0], qpos[1], yaw], np.float32)
        out.append(Thing(inst.id, inst.name, (float(cam[0]), float(cam[1]), float(cam[2])), board,
                         float(np.float32(edge)), int(pixels[inst.id]), tuple(float(v) for v in foot)))
    return tuple(out)


def _edge_distance(scene: Scene, board: int, name: str, xy: np.ndarray, yaw: float) -> float:
    """Metres from the footprint (`outline_at`: the object's outline seen from above) to the nearest
    open side of the board's whole top (`board_tops`: where it could fall off); 0 if over it."""
    top = board_tops(scene.destination)[board]
    pts = outline_at(name, float(xy[0]), float(xy[1]), yaw)
    inward = {"front": pts[:, 1] - top.y[0], "back": top.y[1] - pts[:, 1],
              "left": pts[:, 0] - top.x[0], "right": top.x[1] - pts[:, 0]}
    return max(0.0, float(min(inward[side].min() for side in top.open_sides)))
