"""Cameras: where the head camera looks from, and the pinhole model of every camera.

MuJoCo cameras look along their local -z with +y up (the OpenGL convention).
`CameraInfo` exposes both that pose and the OpenCV convention most vision code
expects (x right, y down, z forward), with the intrinsic matrix for the
rendered image size, so that pixels, depth and world points can be converted
exactly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from bila_sim.world.canonical import matmul, norm
from bila_sim.world.catalog import DestinationType

HEAD_RANGES = {
    "above": {"azimuth_deg": (-20.0, 20.0), "distance": (0.55, 0.75),
              "height": (0.55, 0.75), "fovy_deg": (48.0, 54.0), "jitter": 0.03},
    "front": {"azimuth_deg": (-15.0, 15.0), "distance": (0.80, 0.95),
              "height": (0.10, 0.30), "fovy_deg": (48.0, 54.0), "jitter": 0.03},
}
"""Documented ranges of the head camera, sampled uniformly per scene.

``azimuth`` is measured about the look-at point from straight in front (-y);
``distance`` is horizontal from the look-at point; ``height`` is above it. The
look-at point is the workspace centre (the middle of both boards for a shelf),
moved by up to ``jitter`` metres in x and y.
"""


def lookat_quat(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """MuJoCo camera orientation at ``eye`` looking at ``target`` with world z up."""
    forward = np.asarray(target, float) - np.asarray(eye, float)
    forward /= norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= norm(right)
    up = np.cross(right, forward)
    mat = np.stack([right, up, -forward], axis=1)
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, mat.ravel())
    return quat


@dataclass(frozen=True)
class HeadCameraPose:
    """A sampled head camera: eye, look-at point and vertical field of view."""

    eye: np.ndarray
    lookat: np.ndarray
    fovy: float


def sample_head_camera(dest: DestinationType, lookat: np.ndarray,
                       rng: np.random.Generator) -> HeadCameraPose:
    """Sample the head camera in the documented ranges (`HEAD_RANGES`) for ``dest``."""
    r = HEAD_RANGES[dest.approach]
    azimuth = np.deg2rad(rng.uniform(*r["azimuth_deg"]))
    distance = rng.uniform(*r["distance"])
    height = rng.uniform(*r["height"])
    jitter = np.array([*rng.uniform(-r["jitter"], r["jitter"], size=2), 0.0])
    look = np.asarray(lookat, float) + jitter
    eye = look + np.array([distance * np.sin(azimuth), -distance * np.cos(azimuth), height])
    return HeadCameraPose(eye, look, float(rng.uniform(*r["fovy_deg"])))


_GL_TO_CV = np.array([1.0, -1.0, -1.0])
"""The OpenGL camera axes (x right, y up, z backwards) to OpenCV's (x right, y down, z forward)."""


@dataclass(frozen=True)
class CameraInfo:
    """Pinhole model of a camera at the moment of capture.

    ``position`` and ``rotation`` are the camera pose in the world in MuJoCo's
    convention (columns of ``rotation``: camera x right, y up, z backwards).
    """

    name: str
    width: int
    height: int
    fovy: float
    position: np.ndarray
    rotation: np.ndarray

    @property
    def intrinsics(self) -> np.ndarray:
        """3x3 matrix K (OpenCV convention: u right, v down, pixel centres at +0.5)."""
        f = 0.5 * self.height / math.tan(np.deg2rad(self.fovy) / 2)
        return np.array([[f, 0.0, self.width / 2], [0.0, f, self.height / 2], [0.0, 0.0, 1.0]])

    @property
    def extrinsics(self) -> np.ndarray:
        """4x4 world-from-camera transform in the OpenCV convention (z forward, y down)."""
        out = np.eye(4)
        out[:3, :3] = self.rotation * _GL_TO_CV  # negates columns y and z: exact
        out[:3, 3] = self.position
        return out

    @classmethod
    def from_stored(cls, name: str, intrinsics: np.ndarray, extrinsics: np.ndarray, width: int,
                    height: int) -> CameraInfo:
        """The camera as a shard stores it (`intrinsics` and `extrinsics`: OpenCV convention, world from
        camera), back in this class's convention."""
        fovy = math.degrees(2 * math.atan(0.5 * height / float(intrinsics[1, 1])))
        rotation = np.asarray(extrinsics[:3, :3], float) * _GL_TO_CV  # its own inverse
        return cls(name, width, height, fovy, np.asarray(extrinsics[:3, 3], float), rotation)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates (u, v) and depth along the optical axis of world ``points`` (N, 3)."""
        cam = matmul(np.atleast_2d(points) - self.position, self.rotation) * _GL_TO_CV
        depth = cam[:, 2]
        uv = matmul(cam[:, :2] / depth[:, None], self.intrinsics[:2, :2].T) + self.intrinsics[:2, 2]
        return uv, depth


def camera_info(model: mujoco.MjModel, data: mujoco.MjData, name: str,
                width: int, height: int) -> CameraInfo:
    """The pinhole model of camera ``name`` in the current state of ``data``."""
    cam = model.camera(name)
    return CameraInfo(name, width, height, float(model.cam_fovy[cam.id]),
                      data.cam_xpos[cam.id].copy(), data.cam_xmat[cam.id].reshape(3, 3).copy())
