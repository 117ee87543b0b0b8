"""bila_sim: randomized MuJoCo rooms where a robot hand places a grasped object.

Importing this package starts nothing: no GL context, no torch. Rendering
starts on the first `Scene.observe` (set ``MUJOCO_GL=egl`` before importing
mujoco on a machine without a screen).

This module is the public API, what users and bila_model import; the
subpackages (`world`, `episode`, `language`, `data`, `viz`, `report`) export the rest
of their public names from their own ``__init__`` (`report`, the card, site and sheet
made for people, is not imported here). Quick start::

    import bila_sim
    scene = bila_sim.make_scene(seed=0, destination="desk")
    obs = scene.observe()          # obs.rgb, obs.depth, obs.segmentation, ...
    scene.step(500)                # one simulated second
"""

from bila_sim.config import GeneratorConfig, load_config  # noqa: E402
from bila_sim.data import (  # noqa: E402
    DatasetDir,
    DatasetError,
    EpisodeRecord,
    InstanceRecord,
    episode_rng,
    futures,
    generate,
)
from bila_sim.data.foresee import Foresight, foresee  # noqa: E402
from bila_sim.episode import (  # noqa: E402
    Episode,
    Futures,
    FuturesOptions,
    GeometricAttention,
    MotionOptions,
    PlacementPolicy,
    Plan,
    run_episode,
)
from bila_sim.errors import (  # noqa: E402
    AssetError,
    BilaError,
    ConfigError,
    MissingDependencyError,
    SceneSamplingError,
    UnknownNameError,
)
from bila_sim.facts import (  # noqa: E402
    DESTINATION_ID,
    FIRST_OBSTACLE_ID,
    FOREARM_ID,
    HAND_ID,
    OUTCOME_KINDS,
    TARGET_ID,
    ContactEvent,
    Outcome,
    Thing,
    is_collision,
    touched_obstacles,
)
from bila_sim.version import __version__  # noqa: E402
from bila_sim.viz.preview import observation_strip  # noqa: E402
from bila_sim.world import (  # noqa: E402
    DESTINATIONS,
    HEAD_CAMERA,
    OBJECTS,
    ROOMS,
    Instance,
    Observation,
    Scene,
    SceneOptions,
    get_destination,
    get_object,
    get_room,
    instance_boxes,
    make_scene,
    obstacles,
    sample_scene,
    scene_things,
    targets,
)

__all__ = [
    "__version__",
    "DESTINATIONS", "DESTINATION_ID", "FIRST_OBSTACLE_ID", "FOREARM_ID", "HAND_ID", "HEAD_CAMERA", "OBJECTS",
    "OUTCOME_KINDS", "ROOMS", "TARGET_ID", "AssetError", "BilaError", "ConfigError", "ContactEvent", "DatasetDir",
    "DatasetError", "Episode", "EpisodeRecord", "Foresight", "Futures", "FuturesOptions", "GeneratorConfig",
    "GeometricAttention", "Instance", "InstanceRecord", "MissingDependencyError", "MotionOptions", "Observation",
    "Outcome", "PlacementPolicy", "Plan", "Scene", "SceneOptions", "SceneSamplingError", "Thing", "UnknownNameError",
    "episode_rng", "foresee", "futures", "generate", "get_destination", "get_object", "get_room", "instance_boxes",
    "is_collision", "load_config", "make_scene", "observation_strip", "obstacles", "run_episode", "sample_scene",
    "scene_things", "targets", "touched_obstacles",
]
