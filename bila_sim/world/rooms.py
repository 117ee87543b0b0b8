"""Rooms: floor, walls, lights and background furniture around the destination.

The destination stands at the world origin with its front edge towards -y (the
robot's side). A room is laid around it: the back wall a sampled gap behind the
destination, the side walls shifted by a sampled offset, background furniture
in wall slots left and right of the destination. Everything here is static
scenery: it collides (an object that falls off can land on a sofa) but it is
never part of an event's subject.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from bila_sim.world import physics
from bila_sim.world.catalog import RGBA, DestinationType, RoomType

WALL = 0.1
"""Wall thickness (m)."""


@dataclass(frozen=True)
class Piece:
    """A box of background furniture, relative to the item's anchor on the floor."""

    half: tuple[float, float, float]
    pos: tuple[float, float, float]
    rgba: RGBA


def _rgb(r: int, g: int, b: int) -> RGBA:
    return (r / 255, g / 255, b / 255, 1.0)


def _cabinet(w: float, d: float, h: float, body: RGBA, trim: RGBA) -> list[Piece]:
    return [Piece((w / 2, d / 2, h / 2), (0, 0, h / 2), body),
            Piece((w / 2 - 0.02, 0.005, h / 2 - 0.04), (0, -d / 2 - 0.005, h / 2), trim)]


BACKGROUND: dict[str, list[Piece]] = {
    "sofa": [Piece((0.9, 0.4, 0.2), (0, 0, 0.2), _rgb(90, 110, 150)),
             Piece((0.9, 0.1, 0.25), (0, 0.3, 0.45), _rgb(80, 100, 140)),
             Piece((0.1, 0.4, 0.3), (-0.85, 0, 0.3), _rgb(80, 100, 140)),
             Piece((0.1, 0.4, 0.3), (0.85, 0, 0.3), _rgb(80, 100, 140))],
    "tv_stand": [Piece((0.6, 0.2, 0.22), (0, 0, 0.22), _rgb(60, 45, 35)),
                 Piece((0.45, 0.03, 0.28), (0, 0.05, 0.74), _rgb(15, 15, 18))],
    "rug": [Piece((0.8, 0.55, 0.004), (0, -0.4, 0.004), _rgb(170, 60, 55))],
    "fridge": _cabinet(0.65, 0.65, 1.75, _rgb(235, 235, 235), _rgb(200, 205, 210)),
    "cupboard": _cabinet(0.9, 0.4, 1.6, _rgb(150, 105, 65), _rgb(130, 90, 55)),
    "chair": [Piece((0.22, 0.22, 0.02), (0, 0, 0.45), _rgb(120, 80, 50)),
              Piece((0.22, 0.02, 0.22), (0, 0.2, 0.7), _rgb(120, 80, 50)),
              *[Piece((0.02, 0.02, 0.22), (sx * 0.19, sy * 0.19, 0.22), _rgb(100, 65, 40))
                for sx in (-1, 1) for sy in (-1, 1)]],
    "bed": [Piece((0.5, 1.0, 0.2), (0, 0, 0.2), _rgb(110, 80, 60)),
            Piece((0.48, 0.98, 0.08), (0, 0, 0.46), _rgb(235, 235, 245)),
            Piece((0.5, 0.04, 0.45), (0, 1.0, 0.45), _rgb(110, 80, 60))],
    "wardrobe": _cabinet(1.0, 0.6, 1.9, _rgb(230, 220, 200), _rgb(200, 185, 160)),
    "bookcase": [*_cabinet(0.8, 0.3, 1.8, _rgb(130, 90, 55), _rgb(90, 60, 35))[:1],
                 *[Piece((0.36, 0.12, 0.12), (0, -0.12, 0.3 + 0.4 * i),
                         _rgb(60 + 50 * i, 90, 160 - 30 * i)) for i in range(4)]],
    "cabinet": _cabinet(0.5, 0.5, 0.7, _rgb(170, 175, 180), _rgb(140, 145, 150)),
    "whiteboard": [Piece((0.8, 0.015, 0.5), (0, 0.1, 1.4), _rgb(250, 250, 250)),
                   Piece((0.82, 0.02, 0.52), (0, 0.12, 1.4), _rgb(170, 170, 175))],
    "toy_box": [Piece((0.35, 0.25, 0.2), (0, 0, 0.2), _rgb(240, 90, 70)),
                Piece((0.36, 0.26, 0.02), (0, 0, 0.41), _rgb(60, 130, 220))],
    "tansu": [*_cabinet(0.6, 0.4, 1.1, _rgb(140, 85, 45), _rgb(40, 30, 25)),
              Piece((0.58, 0.005, 0.01), (0, -0.21, 0.5), _rgb(200, 170, 80))],
    "cushion": [Piece((0.3, 0.3, 0.05), (0, -0.3, 0.05), _rgb(200, 60, 90))],
    "potted_tree": [Piece((0.2, 0.2, 0.2), (0, 0, 0.2), _rgb(170, 90, 50)),
                    Piece((0.05, 0.05, 0.5), (0, 0, 0.9), _rgb(100, 70, 40)),
                    Piece((0.35, 0.35, 0.35), (0, 0, 1.5), _rgb(50, 130, 60))],
    "armchair": [Piece((0.4, 0.4, 0.22), (0, 0, 0.22), _rgb(160, 110, 80)),
                 Piece((0.4, 0.1, 0.3), (0, 0.3, 0.55), _rgb(150, 100, 70))],
}
"""Background furniture recipes: boxes relative to the anchor, front towards -y."""


@dataclass(frozen=True)
class RoomLayout:
    """Where the walls are, sampled per scene."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float


def sample_layout(room: RoomType, dest: DestinationType, rng: np.random.Generator) -> RoomLayout:
    """Place the walls around a destination at the origin (gaps in documented ranges).

    The back wall is 5-40 cm behind the destination; the room is shifted sideways
    so the destination is anywhere in the middle 40 % of the back wall.
    """
    width, depth = room.size
    back = dest.size[1] / 2 + rng.uniform(0.05, 0.40)
    shift = rng.uniform(-0.2, 0.2) * width
    return RoomLayout(shift - width / 2, shift + width / 2, back - depth, back)


def attach_room(spec: mujoco.MjSpec, room: RoomType, dest: DestinationType,
                layout: RoomLayout) -> None:
    """Add floor, walls, lights and background furniture of ``room`` to the world body."""
    world = spec.worldbody
    cx, cy = (layout.x_min + layout.x_max) / 2, (layout.y_min + layout.y_max) / 2
    hx, hy = (layout.x_max - layout.x_min) / 2, (layout.y_max - layout.y_min) / 2
    spec.add_texture(
        name="room/floor", type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=(mujoco.mjtBuiltin.mjBUILTIN_CHECKER if room.floor_pattern == "checker"
                 else mujoco.mjtBuiltin.mjBUILTIN_FLAT),
        rgb1=room.floor[:3], rgb2=tuple(0.8 * c for c in room.floor[:3]), width=64, height=64)
    spec.add_material(name="room/floor", textures=["", "room/floor"], texrepeat=(4, 4),
                      texuniform=True, reflectance=0.05)
    world.add_geom(name="room/floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(hx, hy, 0.05),
                   pos=(cx, cy, 0), material="room/floor", solref=physics.CONTACT_SOLREF)
    walls = [((hx, WALL / 2, room.height / 2), (cx, layout.y_max + WALL / 2)),
             ((hx, WALL / 2, room.height / 2), (cx, layout.y_min - WALL / 2)),
             ((WALL / 2, hy, room.height / 2), (layout.x_min - WALL / 2, cy)),
             ((WALL / 2, hy, room.height / 2), (layout.x_max + WALL / 2, cy))]
    for i, (half, (x, y)) in enumerate(walls):
        world.add_geom(name=f"room/wall/{i}", type=mujoco.mjtGeom.mjGEOM_BOX, size=half,
                       pos=(x, y, room.height / 2), rgba=room.walls)
    world.add_light(name="room/ceiling", pos=(0.3, -0.8, room.height - 0.1),
                    dir=(-0.15, 0.5, -1.0), castshadow=True,
                    diffuse=tuple(room.light * c for c in room.light_color),
                    specular=(0.2, 0.2, 0.2), cutoff=70.0, exponent=2.0)
    spec.visual.headlight.ambient = (0.35, 0.35, 0.35)
    spec.visual.headlight.diffuse = tuple(0.35 * room.light * c for c in room.light_color)
    spec.visual.headlight.specular = (0.05, 0.05, 0.05)
    for slot, item in zip(_slots(dest, layout), room.furniture, strict=False):
        _attach_background(world, item, *slot, layout)


PARK_CLEARANCE = 0.75
"""Free width (m) kept beside the workspace for the parked hand: background furniture
on the back wall starts no nearer to the centre than half the workspace plus this."""


def _slots(dest: DestinationType, layout: RoomLayout) -> list[tuple[str, float]]:
    """Where background items go: beside the destination on the back wall, then the left wall."""
    gap = max(dest.size[0] / 2 + 0.3, dest.workspace[0] / 2 + PARK_CLEARANCE)
    return [("back", -gap), ("back", gap), ("left", (layout.y_min + layout.y_max) / 2 - 0.6)]


def _attach_background(world: mujoco.MjsBody, item: str, wall: str, offset: float,
                       layout: RoomLayout) -> None:
    """Add ``item`` with its back against ``wall``, ``offset`` along the wall.

    On the back wall a positive offset puts the item to the right of the
    destination, a negative one to the left, its near edge ``abs(offset)`` from x = 0;
    an item that would cross the side wall there is left out.
    """
    pieces = BACKGROUND[item]
    back = max(p.pos[1] + p.half[1] for p in pieces) + 0.01
    side = max(abs(p.pos[0]) + p.half[0] for p in pieces)
    if wall == "back":
        x, y, yaw = offset + np.sign(offset) * side, layout.y_max - back, 0.0
        if not layout.x_min <= x - side and x + side <= layout.x_max:
            return  # no room between the destination and the side wall
    else:
        x, y, yaw = layout.x_min + back, offset, np.pi / 2
    c, s = np.cos(yaw), np.sin(yaw)
    quat = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    for i, piece in enumerate(pieces):
        px, py, pz = piece.pos
        world.add_geom(name=f"room/{item}/{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                       size=piece.half, pos=(x + c * px - s * py, y + s * px + c * py, pz),
                       quat=quat, rgba=piece.rgba)
