"""Attention-guided placement: where the robot will put the target, chosen before it acts.

As in the paper, the robot scores candidate placements with a collision
attention map and prefers low attention. A mixing parameter sends a
configurable share of placements to high-attention spots instead, so that the
dataset holds both collisions and safe placements.

The map comes from an `AttentionProvider`: anything with a ``name`` and a
``__call__(scene, observation) -> (H, W) float32 map in [0, 1]`` aligned with the
head camera. `GeometricAttention` (the default) computes it from what the robot
sees (segmentation and depth back-projected onto the surface); a trained
collision-attention model plugs in through the same interface without bila_sim
importing torch.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from typing import Any, Literal, Protocol

import cv2
import numpy as np

from bila_sim.errors import ConfigError, SceneSamplingError
from bila_sim.facts import DESTINATION_ID, FIRST_OBSTACLE_ID
from bila_sim.world.cameras import CameraInfo
from bila_sim.world.canonical import fixed_sum, libm, matmul
from bila_sim.world.furniture import Surface
from bila_sim.world.layout import corners

GRID = 0.01
"""Cell size (m) of the occupancy grid the geometric attention is computed on."""


class AttentionProvider(Protocol):
    """Gives a collision attention map (H, W) in [0, 1] for the scene as observed."""

    name: str

    def __call__(self, scene, observation) -> np.ndarray: ...


ATTENTION_ENTRY_POINTS = "bila_sim.attention"
"""Entry-point group through which other packages add attention providers: each entry point
names a factory ``factory(options) -> AttentionProvider``, where ``options`` is the
configuration's `bila_sim.config.AttentionOptions`. bila_model declares ``cam`` there, so
bila_sim finds the trained CAM without importing bila_model (or torch) until it is asked for."""


def attention_providers() -> dict[str, Callable[[Any], AttentionProvider] | metadata.EntryPoint]:
    """Every attention provider by name: the built-in ``geometric`` one, then those declared in
    the `ATTENTION_ENTRY_POINTS` group of installed packages (not loaded yet)."""
    found: dict[str, Callable[[Any], AttentionProvider] | metadata.EntryPoint] = {
        "geometric": lambda options: GeometricAttention(sigma=options.sigma)}
    for entry in sorted(metadata.entry_points(group=ATTENTION_ENTRY_POINTS), key=lambda e: e.name):
        found.setdefault(entry.name, entry)
    return found


def make_attention(name: str, options: Any) -> AttentionProvider:
    """The provider ``name`` made from ``options`` (loading its package only now)."""
    providers = attention_providers()
    if name not in providers:
        raise ConfigError(f"unknown attention provider {name!r}; valid providers are: {', '.join(providers)}"
                          + ("" if "cam" in providers else " (the CAM provider comes with bila[model])"))
    factory = providers[name]
    if isinstance(factory, metadata.EntryPoint):
        factory = factory.load()
    return factory(options)


def backproject(camera: CameraInfo, depth: np.ndarray) -> np.ndarray:
    """World points (H, W, 3) of every pixel of a metric ``depth`` image (inf stays inf)."""
    h, w = depth.shape
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    k = camera.intrinsics
    rays = np.stack([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], np.ones_like(u)], axis=-1)
    points = rays * np.where(np.isfinite(depth), depth, 0.0)[..., None]
    t = camera.extrinsics
    world = matmul(points, t[:3, :3].T) + t[:3, 3]
    world[~np.isfinite(depth)] = np.inf
    return world


def _surface_of(points: np.ndarray, surfaces: list[Surface]) -> np.ndarray:
    """Index of the surface each point stands on (the highest board below it), -1 if none."""
    out = np.full(points.shape[:-1], -1, np.int64)
    for s in sorted(surfaces, key=lambda s: s.center[2]):
        top = s.center[2] + (s.clearance if s.clearance is not None else 1.0)
        inside = (points[..., 2] >= s.center[2] - 0.01) & (points[..., 2] < top)
        out[inside] = s.index
    return out


@dataclass(frozen=True)
class GeometricAttention:
    """Risk from distance to what is seen standing on the surface.

    Obstacle pixels are back-projected to the surface; a surface point at
    distance ``d`` from the nearest obstacle footprint gets risk
    ``exp(-max(0, d - r) / sigma)`` where ``r`` is the target's footprint
    radius: 1 where the target would touch something, fading over ``sigma``.
    Obstacle pixels themselves get 1.
    """

    sigma: float = 0.03
    name: str = "geometric"

    def __call__(self, scene, observation) -> np.ndarray:
        seg, cam = observation.segmentation, observation.head_camera
        world = backproject(cam, observation.depth)
        radius = 0.5 * float(np.hypot(*scene.target.size[:2]))
        attention = np.zeros(seg.shape, np.float32)
        attention[seg >= FIRST_OBSTACLE_ID] = 1.0
        on_surface = _surface_of(world, scene.surfaces)
        for s in scene.surfaces:
            obstacle = (seg >= FIRST_OBSTACLE_ID) & (on_surface == s.index)
            distance = _distance_field(world[obstacle], s)
            pixels = (seg == DESTINATION_ID) & (on_surface == s.index) & (
                np.abs(world[..., 2] - s.center[2]) < 0.01)
            cells = _cells(world[pixels], s, distance.shape)
            d = distance[cells[:, 1], cells[:, 0]]
            # few distinct distances: exp of each once, through the C library (`canonical.libm`)
            exponent, where = np.unique(-np.maximum(0.0, d - radius) / self.sigma, return_inverse=True)
            attention[pixels] = libm(math.exp, exponent)[where]
        return attention


def _grid_shape(s: Surface) -> tuple[int, int]:
    margin = 0.05
    return (int(np.ceil((2 * s.half[1] + 2 * margin) / GRID)), int(np.ceil((2 * s.half[0] + 2 * margin) / GRID)))


def _cells(points: np.ndarray, s: Surface, shape: tuple[int, int]) -> np.ndarray:
    origin = np.array(s.center[:2]) - np.array(s.half) - 0.05
    ij = np.floor((points[:, :2] - origin) / GRID).astype(np.int64)
    return np.clip(ij, 0, [shape[1] - 1, shape[0] - 1])


def _distance_field(obstacle_points: np.ndarray, s: Surface) -> np.ndarray:
    """Distance (m) from every grid cell of surface ``s`` to the nearest occupied cell."""
    shape = _grid_shape(s)
    if not len(obstacle_points):
        return np.full(shape, np.inf, np.float32)
    free = np.full(shape, 255, np.uint8)
    cells = _cells(obstacle_points, s, shape)
    free[cells[:, 1], cells[:, 0]] = 0
    return cv2.distanceTransform(free, cv2.DIST_L2, 5) * GRID


@dataclass(frozen=True)
class Plan:
    """The chosen placement: where the target's footprint centre goes, and how it was chosen."""

    surface: int
    position: np.ndarray
    yaw: float
    pixel: np.ndarray
    score: float
    mode: Literal["low", "high"]
    placement_map: np.ndarray


@dataclass(frozen=True)
class Candidates:
    """The candidate placements a policy drew for one scene, before any is chosen: K footprint centres
    on the boards (``surface`` the `Surface.index`, ``z`` its height) and yaws, for a target of
    footprint half sizes ``half``. Kept apart from the choice so that the candidates can be simulated
    one by one (`bila_sim.episode.foresee`) as well as scored on an attention map."""

    surface: np.ndarray
    xy: np.ndarray
    z: np.ndarray
    yaw: np.ndarray
    half: tuple[float, float]

    def __len__(self) -> int:
        return len(self.xy)

    def scores(self, attention: np.ndarray, cam: CameraInfo) -> np.ndarray:
        """Mean attention over each candidate's footprint (what the policy chooses by)."""
        return _footprint_scores(attention, cam, self.xy, self.z, self.yaw, self.half)

    def plan(self, i: int, cam: CameraInfo, score: float, mode: Literal["low", "high"],
             size: tuple[float, float, float], shape: tuple[int, int]) -> Plan:
        """Candidate ``i`` as a plan, its pixel and placement map in the camera ``cam`` (images of ``shape``)."""
        position = np.array([self.xy[i, 0], self.xy[i, 1], self.z[i]])
        pixel = cam.project(position)[0][0]
        return Plan(int(self.surface[i]), position, float(self.yaw[i]), pixel, float(score), mode,
                    placement_map(cam, position, float(self.yaw[i]), size, shape))


@dataclass(frozen=True)
class PlacementPolicy:
    """Scores ``candidates`` random placements by mean attention over the target's footprint.

    With probability ``risk_mix`` the robot picks by high attention (a risky
    placement), otherwise by low attention as in the paper; within a mode the
    choice is a softmax over scores with ``temperature``. With the geometric
    provider about 89 % of high-attention placements collide and almost no
    low-attention ones, so the default 0.8 gives about 70 % collisions: 5317
    captioned collision episodes (BILA-caption 2.0's size) from about 7600
    attempts, the rest being the safe episodes the collision model learns from.
    """

    candidates: int = 64
    temperature: float = 0.05
    risk_mix: float = 0.8

    def __post_init__(self) -> None:
        if self.candidates < 1:
            raise ConfigError(f"policy.candidates={self.candidates} must be at least 1")
        if self.temperature <= 0:
            raise ConfigError(f"policy.temperature={self.temperature} must be positive")
        if not 0.0 <= self.risk_mix <= 1.0:
            raise ConfigError(f"policy.risk_mix={self.risk_mix} must be in [0, 1]")

    def plan(self, scene, observation, attention: np.ndarray, rng: np.random.Generator) -> Plan:
        found = self.sample_candidates(scene, rng)
        cam = observation.head_camera
        scores = found.scores(attention, cam)
        i, mode = self.choose(scores, rng)
        return found.plan(i, cam, float(scores[i]), mode, scene.target.size, attention.shape)

    def sample_candidates(self, scene, rng: np.random.Generator, count: int | None = None) -> Candidates:
        """``count`` (default ``candidates``) random placements of the target on the usable boards, area-weighted,
        each inside its board; upright for shelves."""
        target = scene.target
        half = (target.size[0] / 2, target.size[1] / 2)
        upright_only = scene.destination.approach == "front"
        usable = [s for s in scene.surfaces if s.clearance is None or target.size[2] <= s.clearance - 0.02]
        if not usable:
            raise SceneSamplingError(f"the {target.name} fits under no board of the {scene.destination.name}")
        weights = np.array([s.area for s in usable])
        k = self.candidates if count is None else count
        if k < 1:
            raise ConfigError(f"{k} candidates asked for: ask for at least 1")
        which = rng.choice(len(usable), size=k, p=weights / weights.sum())
        yaw = np.zeros(k) if upright_only else rng.uniform(0.0, 2 * np.pi, size=k)
        c, s = np.abs(np.cos(yaw)), np.abs(np.sin(yaw))
        reach = np.stack([c * half[0] + s * half[1], s * half[0] + c * half[1]], axis=1)
        centres = np.array([usable[i].center for i in which])
        room = np.maximum(np.array([usable[i].half for i in which]) - reach, 0.0)
        xy = centres[:, :2] + rng.uniform(-room, room)
        return Candidates(np.array([usable[i].index for i in which], np.int64), xy, centres[:, 2], yaw, half)

    def choose(self, scores: np.ndarray, rng: np.random.Generator) -> tuple[int, Literal["low", "high"]]:
        """The mode (high with probability ``risk_mix``) and the candidate a softmax over ``scores`` picks in it."""
        mode: Literal["low", "high"] = "high" if rng.random() < self.risk_mix else "low"
        logits = (scores if mode == "high" else -scores) / self.temperature
        p = libm(math.exp, logits - logits.max())
        return int(rng.choice(len(scores), p=p / fixed_sum(p))), mode


def _footprint_scores(attention: np.ndarray, cam: CameraInfo, xy: np.ndarray, z: np.ndarray, yaw: np.ndarray,
                      half: tuple[float, float]) -> np.ndarray:
    """Mean attention over a 3x3 grid of points on each candidate footprint (K candidates)."""
    g = np.array([-1.0, 0.0, 1.0])
    local = np.stack(np.meshgrid(g * half[0], g * half[1]), axis=-1).reshape(-1, 2)  # (9, 2)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    px = xy[:, :1] + c * local[:, 0] - s * local[:, 1]
    py = xy[:, 1:] + s * local[:, 0] + c * local[:, 1]
    points = np.stack([px, py, np.broadcast_to(z[:, None], px.shape)], axis=-1).reshape(-1, 3)
    uv, _ = cam.project(points)
    h, w = attention.shape
    u = np.clip(uv[:, 0].astype(np.int64), 0, w - 1)
    v = np.clip(uv[:, 1].astype(np.int64), 0, h - 1)
    return fixed_sum(attention[v, u].reshape(len(xy), -1), axis=1) / len(local)


def placement_map(cam: CameraInfo, position: np.ndarray, yaw: float, size: tuple[float, float, float],
                  shape: tuple[int, int]) -> np.ndarray:
    """The planned target box projected into the head camera: uint8 (H, W), 255 inside."""
    half = (size[0] / 2, size[1] / 2)
    foot = corners(float(position[0]), float(position[1]), yaw, half)
    box = np.concatenate([np.column_stack([foot, np.full(4, position[2])]),
                          np.column_stack([foot, np.full(4, position[2] + size[2])])])
    uv, depth = cam.project(box)
    out = np.zeros(shape, np.uint8)
    if np.all(depth > 0):
        hull = cv2.convexHull(np.round(uv * 16).astype(np.int32))
        cv2.fillConvexPoly(out, hull, 255, lineType=cv2.LINE_8, shift=4)
    return out
