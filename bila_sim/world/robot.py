"""The robot's hand: a two-finger gripper on a forearm, driven by a mocap body.

The hand is kinematic: a mocap body follows the commanded pose exactly, like a
stiff position-controlled arm, and pushes whatever it meets. The forearm is a
child body so that contacts name it separately ("the arm will hit the teddy
bear"). The target hangs from the hand by a weld equality that the episode
switches off to release it.

Hand frame: the palm's centre is the origin, the fingers point along local -z
(the approach direction) and open along local x. From above, local -z is world
down; from the front (shelves), local -z is world +y, into the shelf.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

from bila_sim.world import physics
from bila_sim.world.catalog import ObjectType

PALM_HALF = (0.045, 0.03, 0.012)
FINGER_HALF_X = 0.008
FINGER_HALF_Y = 0.015
FOREARM_RADIUS = 0.035
FOREARM_HALF_LENGTH = 0.16
HAND_RGBA = (0.85, 0.85, 0.88, 1.0)
FOREARM_RGBA = (0.3, 0.32, 0.36, 1.0)

Approach = Literal["above", "front"]


def yaw_quat(yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a rotation by ``yaw`` radians about world z."""
    return np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, np.asarray(a, float), np.asarray(b, float))
    return out


def quat_conj(q: np.ndarray) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, float), np.asarray(q, float))
    return out


_FRONT = np.array([np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0])
"""Rotation by +90 degrees about x: local -z becomes world +y, local +y world up."""


def hand_quat(approach: Approach, yaw: float) -> np.ndarray:
    """World orientation of the hand for an approach direction and a yaw about world z."""
    base = _FRONT if approach == "front" else np.array([1.0, 0.0, 0.0, 0.0])
    return quat_mul(yaw_quat(yaw), base)


@dataclass(frozen=True)
class Grasp:
    """How the target sits in the hand: its pose in the hand frame, and the finger geometry."""

    approach: Approach
    target_pos: np.ndarray
    target_quat: np.ndarray
    finger_gap: float
    finger_half_length: float

    def target_world(self, hand_pos: np.ndarray, hand_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World pose of the target origin when the hand is at (``hand_pos``, ``hand_q``)."""
        return hand_pos + rotate(hand_q, self.target_pos), quat_mul(hand_q, self.target_quat)

    def hand_for_target(self, target_pos: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Hand pose that puts the (upright) target origin at ``target_pos`` with ``yaw``."""
        q = hand_quat(self.approach, yaw)
        return target_pos - rotate(q, self.target_pos), q


def make_grasp(target: ObjectType, approach: Approach) -> Grasp:
    """The grasp of ``target``: fingers close on its x sides, palm on its top or its front."""
    w, d, h = target.size
    palm = PALM_HALF[2]
    if approach == "above":
        pos, grip = np.array([0.0, 0.0, -palm - h]), h
    else:  # palm against the target's robot-facing side, centred on its height
        pos, grip = np.array([0.0, -h / 2, -palm - d / 2]), d
    upright = quat_conj(hand_quat(approach, 0.0))
    return Grasp(approach, pos, upright, w / 2 + 0.002, min(0.035, 0.35 * grip))


def target_center_local(grasp: Grasp, target: ObjectType) -> np.ndarray:
    """Centre of the target's bounding box in the hand frame."""
    return grasp.target_pos + rotate(grasp.target_quat, np.array([0.0, 0.0, target.size[2] / 2]))


def attach_hand(spec: mujoco.MjSpec, grasp: Grasp, pos: np.ndarray, quat: np.ndarray) -> mujoco.MjsBody:
    """Add the mocap hand (bodies ``hand`` and ``forearm``) at the given pose; returns the hand."""
    hand = spec.worldbody.add_body(name="hand", mocap=True, pos=pos, quat=quat)
    common = dict(type=mujoco.mjtGeom.mjGEOM_BOX, solref=physics.CONTACT_SOLREF,
                  friction=(1.0, physics.TORSIONAL_FRICTION, physics.ROLLING_FRICTION))
    hand.add_geom(name="hand/palm", size=PALM_HALF, rgba=HAND_RGBA, **common)
    fl = grasp.finger_half_length
    for side, sign in (("left", -1), ("right", 1)):
        hand.add_geom(name=f"hand/finger_{side}",
                      size=(FINGER_HALF_X, FINGER_HALF_Y, fl),
                      pos=(sign * (grasp.finger_gap + FINGER_HALF_X), 0.0, -PALM_HALF[2] - fl),
                      rgba=HAND_RGBA, **common)
    forearm = hand.add_body(name="forearm", pos=(0.0, 0.0, PALM_HALF[2] + FOREARM_HALF_LENGTH))
    forearm.add_geom(name="forearm/link", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                     size=(FOREARM_RADIUS, FOREARM_HALF_LENGTH, 0.0), rgba=FOREARM_RGBA,
                     solref=physics.CONTACT_SOLREF)
    return hand


def attach_weld(spec: mujoco.MjSpec, grasp: Grasp, target_body: str) -> None:
    """Weld ``target_body`` to the hand at the grasp pose.

    The relative pose is written explicitly: MjSpec leaves ``data`` zero, which
    would weld the target wherever qpos0 happens to put it.
    """
    data = np.zeros(mujoco.mjNEQDATA)
    data[3:6] = grasp.target_pos
    data[6:10] = grasp.target_quat
    data[10] = 1.0
    spec.add_equality(name="grasp", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                      name1="hand", name2=target_body, data=data, solref=(0.01, 1.0))
    spec.add_exclude(bodyname1="hand", bodyname2=target_body)
    spec.add_exclude(bodyname1="forearm", bodyname2=target_body)
