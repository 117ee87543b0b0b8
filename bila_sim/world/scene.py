"""Randomized scenes: a room, a destination with obstacles, and a hand holding the target.

Lifecycle (in the manner of dm_control): `sample_scene(rng, options)` draws
every random choice from the generator it is given, builds the MjSpec, compiles
it and lets the obstacles settle; the `Scene` it returns owns the model, the
data and (created on first use) a renderer. `Scene.reset` goes back to the
settled state; `Scene.close` frees the renderer.

Why MjSpec and not ``dm_control.mjcf``: building these scenes directly with
MjSpec measured several times faster (3.8x, see ``benchmarks/world.py``), and a
scene is rebuilt for every episode. dm_control's named-access ``Physics`` wraps
the same model when wanted: ``dm_control.mujoco.Physics.from_model(scene.model)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from bila_sim.errors import ConfigError, SceneSamplingError
from bila_sim.world import catalog, physics
from bila_sim.world.assets import attach_object
from bila_sim.world.cameras import CameraInfo, HeadCameraPose, camera_info, lookat_quat, sample_head_camera
from bila_sim.world.canonical import norm
from bila_sim.world.catalog import DestinationType, ObjectType, RoomType
from bila_sim.world.furniture import Surface, attach_destination, destination_surfaces
from bila_sim.world.layout import Placement, sample_layout
from bila_sim.world.robot import (
    Grasp,
    attach_hand,
    attach_weld,
    make_grasp,
    quat_conj,
    quat_mul,
    rotate,
    target_center_local,
    yaw_quat,
)
from bila_sim.world.rooms import RoomLayout, attach_room
from bila_sim.world.rooms import sample_layout as sample_room_layout

HEAD_CAMERA = "head"
TARGET_CAMERA = "target_closeup"
SPAWN_LIFT = 0.002
"""Obstacles start this far (m) above their surface and settle onto it."""

REST_SPEED = 0.01
"""Speed (m/s) under which every obstacle must be after settling."""


@dataclass(frozen=True)
class SceneOptions:
    """What to build; every field left ``None`` is sampled.

    ``n_obstacles`` is a count or an inclusive (low, high) range; ``None`` means
    a range that suits the destination's free area (2 up to about one obstacle
    per 350 cm² of workspace, at most 10). ``obstacles`` names the obstacle
    types exactly (repeats allowed); otherwise types are drawn from
    ``obstacle_pool`` (default: all 25) without replacement while the pool lasts,
    and in a share ``duplicate_share`` of the scenes with two or more obstacles one
    of them is a second instance of another's type, so that captions must tell the
    two apart ("the apple on the left", "the other apple").
    """

    room: str | None = None
    destination: str | None = None
    target: str | None = None
    obstacles: tuple[str, ...] | None = None
    obstacle_pool: tuple[str, ...] | None = None
    n_obstacles: int | tuple[int, int] | None = None
    duplicate_share: float = 0.2
    image_size: int = 224
    settle_seconds: float = 0.3

    def validate(self) -> None:
        """Raise `UnknownNameError` or `ConfigError` for a request that cannot mean anything."""
        if self.room is not None:
            catalog.get_room(self.room)
        if self.destination is not None:
            catalog.get_destination(self.destination)
        if self.target is not None:
            catalog.get_object(self.target, "target")
        for name in (self.obstacles or ()) + (self.obstacle_pool or ()):
            catalog.get_object(name, "obstacle")
        if self.obstacle_pool is not None and not self.obstacle_pool:
            raise ConfigError("obstacle_pool is empty; name at least one obstacle type or leave it None")
        if self.n_obstacles is not None:
            low, high = _count_range(self.n_obstacles)
            if low < 0 or high < low:
                raise ConfigError(
                    f"n_obstacles={self.n_obstacles!r} is not a count >= 0 or a range (low <= high)")
        if not 0.0 <= self.duplicate_share <= 1.0:
            raise ConfigError(f"duplicate_share={self.duplicate_share} must be a share in [0, 1]")
        if not 16 <= self.image_size <= physics.OFFSCREEN_SIZE:
            raise ConfigError(f"image_size={self.image_size} must be in [16, {physics.OFFSCREEN_SIZE}]")
        if not 0.0 <= self.settle_seconds <= 10.0:
            raise ConfigError(f"settle_seconds={self.settle_seconds} must be in [0, 10]")


def _count_range(n: int | tuple[int, int]) -> tuple[int, int]:
    return (n, n) if isinstance(n, int) else (int(n[0]), int(n[1]))


@dataclass(frozen=True)
class Instance:
    """A thing that can be seen, touched and named; ``id`` is its segmentation label."""

    id: int
    name: str
    role: str
    body: str


@dataclass(frozen=True)
class Observation:
    """The robot's view before acting (all arrays are copies)."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    target_rgb: np.ndarray
    target_depth: np.ndarray
    head_camera: CameraInfo
    target_camera: CameraInfo


@dataclass
class Scene:
    """A built scene. Create it with `sample_scene`."""

    options: SceneOptions
    room: RoomType
    destination: DestinationType
    target: ObjectType
    obstacles: list[ObjectType]
    placements: list[Placement]
    surfaces: list[Surface]
    room_layout: RoomLayout
    head_pose: HeadCameraPose
    grasp: Grasp
    instances: list[Instance]
    spec: mujoco.MjSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    settled_qpos: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    _renderer: object = field(default=None, repr=False)
    _geom_instance: np.ndarray = field(default=None, repr=False)

    # ---- physics -----------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` steps of `physics.TIMESTEP` seconds."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    def reset(self) -> None:
        """Return to the settled state the scene was sampled in (hand parked, target held)."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = self.settled_qpos
        mujoco.mj_forward(self.model, self.data)

    def release(self) -> None:
        """Switch the grasp weld off: the target falls from wherever the hand holds it."""
        self.data.eq_active[self.model.equality("grasp").id] = 0

    def move_hand(self, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """Put the mocap hand at ``pos`` (and ``quat``); physics follows on the next step."""
        self.data.mocap_pos[0] = pos
        if quat is not None:
            self.data.mocap_quat[0] = quat

    def settled_qpos_of(self, body: str) -> np.ndarray:
        """The settled free-joint pose (x, y, z, qw, qx, qy, qz) of ``body``."""
        adr = self.model.jnt_qposadr[self.model.joint(f"{body}/free").id]
        return self.settled_qpos[adr:adr + 7].copy()

    def body_pose(self, body: str) -> tuple[np.ndarray, np.ndarray]:
        """World position and quaternion (w, x, y, z) of ``body`` now."""
        b = self.data.body(body)
        return b.xpos.copy(), b.xquat.copy()

    # ---- sensing -----------------------------------------------------------
    @property
    def renderer(self):
        """The scene's renderer, created on first use (this is when GL starts)."""
        if self._renderer is None:
            from bila_sim.world.render import Renderer

            size = self.options.image_size
            self._renderer = Renderer(self.model, size, size)
        return self._renderer

    @property
    def geom_instance(self) -> np.ndarray:
        """Instance id of every geom (uint8, 0 for the room), indexed by geom id."""
        if self._geom_instance is None:
            lut = np.zeros(self.model.ngeom, np.uint8)
            for inst in self.instances:
                lut[self.model.geom_bodyid == self.model.body(inst.body).id] = inst.id
            self._geom_instance = lut
        return self._geom_instance

    def instance_mask(self, geom_ids: np.ndarray) -> np.ndarray:
        """Instance labels (uint8, 0 = background) for a geom-id image from the renderer."""
        return np.where(geom_ids >= 0, self.geom_instance[np.maximum(geom_ids, 0)], 0).astype(np.uint8)

    def observe(self) -> Observation:
        """RGB, metric depth and instance segmentation of the destination, and the target close-up."""
        r = self.renderer
        rgb, depth = r.rgbd(self.data, HEAD_CAMERA)
        seg = self.instance_mask(r.segmentation(self.data, HEAD_CAMERA))
        target_rgb, target_depth = r.rgbd(self.data, TARGET_CAMERA)
        size = self.options.image_size
        return Observation(rgb, depth, seg, target_rgb, target_depth,
                           camera_info(self.model, self.data, HEAD_CAMERA, size, size),
                           camera_info(self.model, self.data, TARGET_CAMERA, size, size))

    def close(self) -> None:
        """Free the renderer (the model and data are plain memory)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def instance(self, name: str) -> Instance:
        """The instance called ``name`` (a catalogue name, or destination / hand / forearm)."""
        for inst in self.instances:
            if inst.name == name:
                return inst
        raise KeyError(f"no instance {name!r} in this scene; it has {[i.name for i in self.instances]}")


def make_scene(seed: int, **options) -> Scene:
    """`sample_scene` for a seed and keyword options: the notebook entry point."""
    return sample_scene(np.random.default_rng(np.random.SeedSequence(seed)), SceneOptions(**options))


def sample_scene(rng: np.random.Generator, options: SceneOptions = SceneOptions()) -> Scene:
    """Sample, build and settle a scene; raises `SceneSamplingError` if it cannot be made."""
    options.validate()
    room = catalog.get_room(options.room) if options.room else catalog.ROOMS[rng.integers(len(catalog.ROOMS))]
    dest = (catalog.get_destination(options.destination) if options.destination
            else catalog.DESTINATIONS[rng.integers(len(catalog.DESTINATIONS))])
    targets = catalog.targets()
    target = (catalog.get_object(options.target, "target") if options.target
              else targets[rng.integers(len(targets))])
    surfaces = destination_surfaces(dest)
    obstacles, placements = _sample_obstacles(options, surfaces, rng)
    room_layout = sample_room_layout(room, dest, rng)
    head = sample_head_camera(dest, _lookat(dest, surfaces), rng)
    grasp = make_grasp(target, dest.approach)
    spec, instances = _build_spec(room, dest, target, obstacles, placements, surfaces,
                                  room_layout, head, grasp, options.image_size)
    model = spec.compile()
    data = mujoco.MjData(model)
    scene = Scene(options, room, dest, target, obstacles, placements, surfaces, room_layout,
                  head, grasp, instances, spec, model, data)
    _settle(scene)
    return scene


OBSTACLE_DRAWS = 5
"""Fresh draws of obstacle types before a sampled (not requested) set is given up."""


def _sample_obstacles(options: SceneOptions, surfaces: list[Surface],
                      rng: np.random.Generator) -> tuple[list[ObjectType], list[Placement]]:
    """Obstacle types and their placements; sampled sets that do not fit are drawn again."""
    if options.obstacles is not None:
        obstacles = [catalog.get_object(n, "obstacle") for n in options.obstacles]
        return obstacles, sample_layout(obstacles, surfaces, rng)
    failure = SceneSamplingError("no obstacle draws were tried")
    for _ in range(OBSTACLE_DRAWS):
        obstacles = _choose_obstacles(options, surfaces, rng)
        try:
            return obstacles, sample_layout(obstacles, surfaces, rng)
        except SceneSamplingError as error:
            failure = error
    raise failure


def _choose_obstacles(options: SceneOptions, surfaces: list[Surface],
                      rng: np.random.Generator) -> list[ObjectType]:
    pool = ([catalog.get_object(n, "obstacle") for n in options.obstacle_pool]
            if options.obstacle_pool else list(catalog.obstacles()))
    if options.n_obstacles is None:
        area = sum(s.area for s in surfaces)
        low, high = 2, int(np.clip(area / 0.035, 2, 10))
    else:
        low, high = _count_range(options.n_obstacles)
    n = int(rng.integers(low, high + 1))
    fresh = list(rng.permutation(len(pool))[: min(n, len(pool))])
    repeats = list(rng.integers(len(pool), size=max(0, n - len(pool))))
    chosen = fresh + repeats
    if n >= 2 and len(set(chosen)) == n and rng.random() < options.duplicate_share:
        chosen[-1] = chosen[int(rng.integers(n - 1))]  # a second instance of one of the others
    return [pool[i] for i in chosen]


def _lookat(dest: DestinationType, surfaces: list[Surface]) -> np.ndarray:
    """Head camera aim: the workspace centre, or the middle of a shelf's boards."""
    centres = np.array([s.center for s in surfaces])
    look = centres.mean(axis=0)
    if dest.approach == "front":
        look[2] += 0.12
    return look


def park_pose(dest: DestinationType, surfaces: list[Surface],
              grasp: Grasp) -> tuple[np.ndarray, np.ndarray]:
    """Hand pose before the action: beside the workspace, out of the head camera's view."""
    s = surfaces[-1] if dest.approach == "above" else surfaces[0]
    target_origin = np.array([s.center[0] - s.half[0] - 0.45, s.center[1] - 0.15, s.center[2] + 0.20])
    return grasp.hand_for_target(target_origin, 0.0)


def _build_spec(room: RoomType, dest: DestinationType, target: ObjectType,
                obstacles: list[ObjectType], placements: list[Placement],
                surfaces: list[Surface], room_layout: RoomLayout, head: HeadCameraPose,
                grasp: Grasp, image_size: int) -> tuple[mujoco.MjSpec, list[Instance]]:
    spec = physics.new_spec("bila_scene")
    # The offscreen buffer only as large as the images: a smaller buffer renders faster.
    spec.visual.global_.offwidth = spec.visual.global_.offheight = image_size
    attach_room(spec, room, dest, room_layout)
    furniture = spec.worldbody.add_body(name="destination")
    attach_destination(spec, furniture, dest)
    instances = [Instance(1, dest.name, "destination", "destination"),
                 Instance(2, "hand", "hand", "hand"), Instance(3, "forearm", "forearm", "forearm")]
    for i, (obj, place) in enumerate(zip(obstacles, placements, strict=True)):
        body_name = f"obstacle/{i}"
        z = surfaces[place.surface].center[2] + SPAWN_LIFT
        body = spec.worldbody.add_body(name=body_name, pos=(place.x, place.y, z), quat=yaw_quat(place.yaw))
        body.add_freejoint(name=f"{body_name}/free")
        attach_object(spec, body, obj.name, body_name)
        instances.append(Instance(5 + i, obj.name, "obstacle", body_name))
    hand_pos, hand_q = park_pose(dest, surfaces, grasp)
    attach_hand(spec, grasp, hand_pos, hand_q)
    target_pos, target_q = grasp.target_world(hand_pos, hand_q)
    target_body = spec.worldbody.add_body(name="target", pos=target_pos, quat=target_q)
    target_body.add_freejoint(name="target/free")
    attach_object(spec, target_body, target.name, "target")
    attach_weld(spec, grasp, "target")
    instances.insert(3, Instance(4, target.name, "target", "target"))
    _add_cameras(spec, head, grasp, target, hand_pos, hand_q)
    return spec, instances


def _add_cameras(spec: mujoco.MjSpec, head: HeadCameraPose, grasp: Grasp, target: ObjectType,
                 hand_pos: np.ndarray, hand_q: np.ndarray) -> None:
    spec.worldbody.add_camera(name=HEAD_CAMERA, pos=head.eye, quat=lookat_quat(head.eye, head.lookat),
                              fovy=head.fovy)
    # The close-up rides on the hand: from the front-right and above for a top grasp,
    # from the right for a front grasp (the forearm is behind the palm then). Its
    # distance makes the target fill about half of the 40-degree field of view.
    centre = rotate(hand_q, target_center_local(grasp, target))
    direction = np.array([0.45, -0.75, 0.45]) if grasp.approach == "above" else np.array([0.9, -0.2, 0.35])
    distance = max(0.15, 0.5 * max(target.size) / math.tan(np.deg2rad(20.0)) / 0.5)
    eye_world = centre + distance * direction / norm(direction)
    quat_world = lookat_quat(eye_world, centre)
    hand = spec.body("hand")
    hand.add_camera(name=TARGET_CAMERA, pos=rotate(quat_conj(hand_q), eye_world),
                    quat=quat_mul(quat_conj(hand_q), quat_world), fovy=40.0)


def _settle(scene: Scene) -> None:
    """Let the obstacles come to rest; a glitching scene raises `SceneSamplingError`."""
    m, d = scene.model, scene.data
    mujoco.mj_forward(m, d)
    steps = int(round(scene.options.settle_seconds / m.opt.timestep))
    scene.step(steps)
    if warnings := physics.collision_warnings(d):
        raise SceneSamplingError(f"physics warnings while settling ({', '.join(warnings)}); "
                                 "report the seed and options as a bug")
    speeds = [norm(d.body(i.body).cvel[3:]) for i in scene.instances if i.role == "obstacle"]
    if speeds and max(speeds) > 10 * REST_SPEED and scene.options.settle_seconds > 0:
        raise SceneSamplingError(f"obstacles still moving at {max(speeds):.3f} m/s after "
                                 f"{scene.options.settle_seconds} s; raise settle_seconds")
    robot = {"hand", "forearm", "target"}
    for c in d.contact[: d.ncon]:
        pair = {m.body(m.geom_bodyid[c.geom1]).name, m.body(m.geom_bodyid[c.geom2]).name}
        if pair & robot:
            raise SceneSamplingError(f"the parked hand touches {' and '.join(sorted(pair))}; "
                                     "report the seed and options as a bug")
    d.qvel[:] = 0.0
    scene.settled_qpos = d.qpos.copy()
    mujoco.mj_forward(m, d)


def instance_boxes(segmentation: np.ndarray) -> dict[int, tuple[float, float, float, float]]:
    """Pixel boxes (x1, y1, x2, y2; x2, y2 exclusive) of every label present but the background."""
    boxes = {}
    for label in np.unique(segmentation):
        if label == 0:
            continue
        ys, xs = np.nonzero(segmentation == label)
        boxes[int(label)] = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
    return boxes
