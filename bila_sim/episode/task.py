"""The placement task as a ``dm_env.Environment``: train and score a placement policy on bila scenes.

Each episode is one placement, in two time steps:

* ``reset()`` samples and settles a scene and returns the FIRST step: the robot's view
  before acting (head camera RGB, metric depth, instance segmentation, the target
  close-up) and both cameras (intrinsics, world-from-camera extrinsics, OpenCV
  convention), the same observation `bila_sim.Scene.observe` gives;
* ``step(action)`` places the target there (`bila_sim.episode.run.act`: the approach,
  the release, the settle; exactly what ``bila-sim generate`` simulates) and returns the
  LAST step: the view after the action, the reward of the outcomes (`placement_reward` by
  default: 1 for a placement that touches no obstacle, 0 for a collision) and discount 0.
  A physics glitch (`EpisodeRejected`) truncates instead: reward 0, discount 1, and
  ``last_rejection`` says why.

The action is the placement as a learned policy over images gives it: ``(u, v, yaw)``,
the head-image point (pixels, continuous, u right, v down; the convention of
``head_intrinsics``) where the target's footprint centre goes, and its yaw (rad, in
[0, 2 pi] as the placement policy draws it; ignored on shelves, where the hand comes
from the front and places upright). The point is the board surface that pixel looks at,
moved as little as needed for the target to fit on the board (`plan_from_pixel`); a
dataset's ``placement_pixel`` and ``placement[3]`` are such actions.

Randomness: episode ``k`` draws its scene from ``SeedSequence(seed, spawn_key=(k,))``,
what `bila_sim.episode_rng` gives episode ``k`` of a dataset generated with that seed, so
``PlacementTask(seed=s, scene=config.scene, episodes=splits["cam"]["test"])`` plays the
test scenes of that dataset (the scenes, not their placements). A Generator passed
instead spawns the same way from its seed sequence, without being advanced.

``task.physics`` is the episode's simulation as a ``dm_control.mujoco.Physics`` (named
access: ``task.physics.named.data.xpos["target"]``), over the very ``MjData`` the task
steps. ``dm_control`` is imported when it is first asked for.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import dm_env
import numpy as np
from dm_env import specs

from bila_sim.episode.policy import Plan, placement_map
from bila_sim.episode.run import ActionResult, EpisodeRejected, MotionOptions, act
from bila_sim.errors import ConfigError, SceneSamplingError
from bila_sim.facts import Outcome, is_collision
from bila_sim.world.canonical import matmul, norm
from bila_sim.world.scene import Observation, Scene, SceneOptions, sample_scene

MAX_SKIPS = 100
"""Consecutive episodes whose scene cannot be sampled before `reset` gives up."""


def placement_reward(outcomes: Sequence[Outcome]) -> float:
    """1.0 for a placement that touches no obstacle (no ``hit``, no ``lands_on``), else 0.0."""
    return 0.0 if is_collision(outcomes) else 1.0


@dataclass(frozen=True)
class _Surface:
    index: int
    center: np.ndarray
    room: np.ndarray
    """Half extents (x, y) of where the footprint centre may go on this board for the yaw asked for."""


def plan_from_pixel(scene: Scene, observation: Observation, u: float, v: float, yaw: float) -> Plan:
    """The placement at head-image point (``u``, ``v``) with ``yaw``: where the camera ray through
    that point first meets a board the target fits on (from above), moved onto the board just
    enough for the target's footprint to fit; a ray that meets no board goes to the nearest
    point of the board it passes closest to (or to the first board's centre if it rises)."""
    cam = observation.head_camera
    target = scene.target
    if scene.destination.approach == "front":
        yaw = 0.0  # from the front the hand places upright, as the placement policy does
    usable = [s for s in scene.surfaces if s.clearance is None or target.size[2] <= s.clearance - 0.02]
    if not usable:
        raise SceneSamplingError(f"the {target.name} fits under no board of the {scene.destination.name}")
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    half = (target.size[0] / 2, target.size[1] / 2)
    reach = np.array([c * half[0] + s * half[1], s * half[0] + c * half[1]])
    boards = [_Surface(b.index, np.asarray(b.center, float), np.maximum(np.asarray(b.half) - reach, 0.0))
              for b in usable]
    k = cam.intrinsics
    t = cam.extrinsics
    ray = matmul(t[:3, :3], np.array([(u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1], 1.0]))
    origin = t[:3, 3]
    best: tuple[float, float, _Surface, np.ndarray] | None = None  # (miss distance, ray length, board, xy)
    for b in boards:
        if ray[2] >= 0 or origin[2] <= b.center[2]:
            continue  # the ray does not come down onto this board's top
        length = (b.center[2] - origin[2]) / ray[2]
        hit = origin[:2] + length * ray[:2]
        xy = np.clip(hit, b.center[:2] - b.room, b.center[:2] + b.room)
        key = (norm(hit - xy), float(length), b, xy)
        if best is None or key[:2] < best[:2]:
            best = key
    if best is None:
        board, xy = boards[0], boards[0].center[:2]
    else:
        board, xy = best[2], best[3]
    position = np.array([xy[0], xy[1], board.center[2]])
    pixel = cam.project(position)[0][0]
    shape = observation.segmentation.shape
    return Plan(board.index, position, float(yaw), pixel, float("nan"), "agent",  # type: ignore[arg-type]
                placement_map(cam, position, float(yaw), target.size, shape))


class PlacementTask(dm_env.Environment):
    """The bila placement task (see the module docstring): one placement per episode.

    ``seed`` (an int or a ``numpy.random.Generator``) fixes every scene; ``scene`` and
    ``motion`` are the options `bila_sim.GeneratorConfig` holds (``config.scene``,
    ``config.motion``); ``reward`` maps an episode's outcomes to its reward; ``episodes``
    lists the episode indices to play, in order and then again (default 0, 1, 2, ...).
    """

    def __init__(self, seed: int | np.random.Generator = 0, scene: SceneOptions | None = None,
                 motion: MotionOptions | None = None,
                 reward: Callable[[Sequence[Outcome]], float] = placement_reward,
                 episodes: Sequence[int] | None = None) -> None:
        self._seed = _seed_sequence(seed)
        self.scene_options = scene if scene is not None else SceneOptions()
        self.scene_options.validate()
        self.motion = motion if motion is not None else MotionOptions()
        self._reward = reward
        if episodes is not None:
            episodes = [int(e) for e in episodes]
            if not episodes or min(episodes) < 0:
                raise ConfigError(f"episodes={episodes!r} must name at least one episode index >= 0")
        self._episodes = episodes
        self._played = 0
        self.episode: int | None = None
        """Index of the episode being played (None before the first reset)."""
        self.scene: Scene | None = None
        self.observation: Observation | None = None
        """The before-action observation of the current episode."""
        self.plan: Plan | None = None
        self.result: ActionResult | None = None
        """What the last step's action did: events, outcomes, steps (None until it is taken)."""
        self.last_rejection: str | None = None
        self._physics = None
        self._needs_reset = True
        size = self.scene_options.image_size
        self._observation_spec = {
            "rgb": specs.Array((size, size, 3), np.uint8, "rgb"),
            "depth": specs.Array((size, size), np.float32, "depth"),
            "segmentation": specs.Array((size, size), np.uint8, "segmentation"),
            "target_rgb": specs.Array((size, size, 3), np.uint8, "target_rgb"),
            "target_depth": specs.Array((size, size), np.float32, "target_depth"),
            "head_intrinsics": specs.Array((3, 3), np.float64, "head_intrinsics"),
            "head_extrinsics": specs.Array((4, 4), np.float64, "head_extrinsics"),
            "target_intrinsics": specs.Array((3, 3), np.float64, "target_intrinsics"),
            "target_extrinsics": specs.Array((4, 4), np.float64, "target_extrinsics"),
        }
        self._action_spec = specs.BoundedArray((3,), np.float64, minimum=[0.0, 0.0, 0.0],
                                               maximum=[float(size), float(size), 2 * np.pi], name="placement")

    # ---- dm_env.Environment ---------------------------------------------------
    def reset(self) -> dm_env.TimeStep:
        self._close_scene()
        for _ in range(MAX_SKIPS):
            index = self._next_index()
            try:
                self.scene = sample_scene(self.episode_rng(index), self.scene_options)
            except SceneSamplingError:
                continue  # as in a generated dataset, an episode whose scene cannot be built is skipped
            self.episode = index
            break
        else:
            raise SceneSamplingError(f"{MAX_SKIPS} consecutive scenes could not be sampled with "
                                     f"{self.scene_options}; relax the scene options")
        self.observation = self.scene.observe()
        self.plan = self.result = self.last_rejection = None
        self._needs_reset = False
        return dm_env.restart(self._observe(self.observation))

    def step(self, action) -> dm_env.TimeStep:
        if self._needs_reset:
            return self.reset()
        u, v, yaw = self.check_action(action)
        self._needs_reset = True
        self.plan = plan_from_pixel(self.scene, self.observation, u, v, yaw)
        try:
            self.result = act(self.scene, self.plan, self.motion)
        except EpisodeRejected as rejected:
            self.last_rejection = str(rejected)
            return dm_env.truncation(0.0, self._observe(self.scene.observe()))
        reward = float(self._reward(self.result.outcomes))
        return dm_env.termination(reward, self._observe(self.scene.observe()))

    def observation_spec(self) -> dict[str, specs.Array]:
        return dict(self._observation_spec)

    def action_spec(self) -> specs.BoundedArray:
        return self._action_spec

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, "reward")

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, "discount")

    def close(self) -> None:
        self._close_scene()

    # ---- bila ---------------------------------------------------------------
    def episode_rng(self, index: int) -> np.random.Generator:
        """The generator episode ``index`` draws its scene from (`bila_sim.episode_rng` for an int seed)."""
        s = self._seed
        return np.random.default_rng(np.random.SeedSequence(s.entropy, spawn_key=(*s.spawn_key, index),
                                                            pool_size=s.pool_size))

    @property
    def outcomes(self) -> list[Outcome] | None:
        """The outcomes of the last action (None before it, or after a rejected one)."""
        return None if self.result is None else self.result.outcomes

    @property
    def physics(self):
        """The current episode's simulation as a ``dm_control.mujoco.Physics`` (named access)."""
        if self.scene is None:
            raise ConfigError("no episode yet: call reset() before asking for the physics")
        if self._physics is None:
            from dm_control.mujoco import Physics
            from dm_control.mujoco.wrapper import MjData

            self._physics = Physics(MjData(self.scene.data))
        return self._physics

    def check_action(self, action) -> tuple[float, float, float]:
        """``action`` as (u, v, yaw), or a `ConfigError` saying what the action must be."""
        try:
            value = np.asarray(action, np.float64).reshape(self._action_spec.shape)
            self._action_spec.validate(value)
        except (TypeError, ValueError):
            size = self.scene_options.image_size
            raise ConfigError(f"action {np.asarray(action).tolist()!r} is not a placement (u, v, yaw) with "
                              f"u, v in [0, {size}] pixels and yaw in [0, 2 pi]") from None
        return float(value[0]), float(value[1]), float(value[2])

    def _next_index(self) -> int:
        k, self._played = self._played, self._played + 1
        return k if self._episodes is None else self._episodes[k % len(self._episodes)]

    def _observe(self, obs: Observation) -> dict[str, np.ndarray]:
        return {"rgb": obs.rgb, "depth": obs.depth.astype(np.float32, copy=False), "segmentation": obs.segmentation,
                "target_rgb": obs.target_rgb, "target_depth": obs.target_depth.astype(np.float32, copy=False),
                "head_intrinsics": obs.head_camera.intrinsics, "head_extrinsics": obs.head_camera.extrinsics,
                "target_intrinsics": obs.target_camera.intrinsics,
                "target_extrinsics": obs.target_camera.extrinsics}

    def _close_scene(self) -> None:
        if self._physics is not None:
            self._physics.free()
            self._physics = None
        if self.scene is not None:
            self.scene.close()
            self.scene = None


def _seed_sequence(seed: int | np.random.Generator) -> np.random.SeedSequence:
    if isinstance(seed, np.random.Generator):
        seq = seed.bit_generator.seed_seq
        if isinstance(seq, np.random.SeedSequence):
            return seq
        return np.random.SeedSequence(int(seed.integers(2**63)))  # a generator made from a state, not a seed
    if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool) and seed >= 0:
        return np.random.SeedSequence(int(seed))
    raise ConfigError(f"seed={seed!r} must be an integer >= 0 or a numpy.random.Generator")
