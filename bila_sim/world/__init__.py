"""The world: the catalogue, procedural assets, furniture, rooms, the robot, cameras, scenes, rendering."""

from bila_sim.world.cameras import CameraInfo
from bila_sim.world.catalog import (
    DESTINATIONS,
    OBJECTS,
    ROOMS,
    DestinationType,
    ObjectType,
    RoomType,
    catalog_dict,
    get_destination,
    get_object,
    get_room,
    obstacles,
    targets,
)
from bila_sim.world.scene import (
    HEAD_CAMERA,
    TARGET_CAMERA,
    Instance,
    Observation,
    Scene,
    SceneOptions,
    instance_boxes,
    make_scene,
    sample_scene,
)
from bila_sim.world.view import scene_things

__all__ = [
    "DESTINATIONS", "HEAD_CAMERA", "OBJECTS", "ROOMS", "TARGET_CAMERA", "CameraInfo", "DestinationType", "Instance",
    "ObjectType", "Observation", "RoomType", "Scene", "SceneOptions", "catalog_dict", "get_destination",
    "get_object", "get_room", "instance_boxes", "make_scene", "obstacles", "sample_scene", "scene_things", "targets",
]
