"""The catalogue: every room, destination and object type bila_sim can build.

The catalogue is plain data. Geometry lives elsewhere: objects are baked meshes
(`bila_sim.world.shapes` makes them, `bila_sim.world.assets` loads them), destinations and
rooms are built from primitives (`bila_sim.world.furniture`, `bila_sim.world.rooms`).

Conventions shared by every entry:

* lengths in metres, masses in kilograms, colours as linear RGBA in [0, 1];
* an object's frame has its origin at the centre of the face it rests on, +z up,
  and ``size`` is the full extent of its axis-aligned bounding box in that frame;
* ``friction`` is MuJoCo's sliding friction coefficient; round shapes (``rolls``,
  from ``shape``) need rolling friction (``condim=6``) or they never come to rest;
* ``shape``, ``colour`` and ``material`` are what captions may say about an object:
  the simulator's outcome rules read ``shape``, the grammar the other two.

Names are identifiers, not words: how a caption language names an entry (its
display name) is that language's lexicon's business (`bila_sim.language.display_name`),
so that the world knows no language and a new one adds no field here.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Literal

from bila_sim.errors import UnknownNameError

RGBA = tuple[float, float, float, float]
Role = Literal["obstacle", "target"]
Collision = Literal["hull", "primitives"]
Shape = Literal["sphere", "lying_cylinder", "cylinder", "box", "irregular"]
SHAPES: tuple[str, ...] = ("sphere", "lying_cylinder", "cylinder", "box", "irregular")
"""How an object can move when struck, which decides the words for it: a ``sphere`` rolls
and never tips over; a ``lying_cylinder`` (on its side) rolls about its long axis; an
upright ``cylinder`` tips over and may then roll on its side; a ``box`` or an
``irregular`` shape tips over or slides."""


@dataclass(frozen=True)
class ObjectType:
    """A movable everyday object: an obstacle on the destination or a target in the hand."""

    name: str
    role: Role
    size: tuple[float, float, float]
    mass: float
    friction: float
    collision: Collision
    colors: dict[str, RGBA]
    shape: Shape = "irregular"
    colour: str = ""
    """The colour a person names it by ("red", "light_blue"), "" when its name already says
    it or it has none (the Rubik's cube is "colourful")."""
    material: str = ""
    """What it is made of, as a person would say it ("glass", "wooden"), "" when the name
    says it or it is not worth saying (fruit, a teddy bear)."""

    @property
    def rolls(self) -> bool:
        """Whether it is round where it rests (a sphere, a cylinder on its side), so that it
        needs rolling friction (``condim=6``) to come to rest."""
        return self.shape in ("sphere", "lying_cylinder")


@dataclass(frozen=True)
class DestinationType:
    """A piece of furniture the robot places objects on.

    ``size`` is the outer extent (width along x, depth along y, height). Objects
    go on the ``workspace`` (width, depth) rectangle of each board: flush with
    the front edge (the robot's side, -y) and centred in x, so that obstacles
    can be pushed off the front edge and the head camera can frame the area.
    ``boards`` lists the heights of the surfaces; ``clearance`` is the free
    height above each board (None for open tops).
    """

    name: str
    size: tuple[float, float, float]
    workspace: tuple[float, float]
    boards: tuple[float, ...]
    clearance: float | None
    approach: Literal["above", "front"]
    colors: dict[str, RGBA]


@dataclass(frozen=True)
class RoomType:
    """A room layout: floor, walls, light and background furniture."""

    name: str
    size: tuple[float, float]
    height: float
    floor: RGBA
    floor_pattern: Literal["checker", "flat"]
    walls: RGBA
    light: float
    light_color: tuple[float, float, float]
    furniture: tuple[str, ...] = field(default_factory=tuple)


def _c(r: int, g: int, b: int, a: float = 1.0) -> RGBA:
    """An RGBA colour from 0-255 sRGB-ish integers."""
    return (round(r / 255, 4), round(g / 255, 4), round(b / 255, 4), a)


OBJECTS: tuple[ObjectType, ...] = (
    # ---- 25 obstacles ------------------------------------------------------
    ObjectType("apple", "obstacle", (0.08, 0.08, 0.08), 0.18, 0.6, "hull",
               {"body": _c(200, 30, 35), "stem": _c(90, 60, 30), "leaf": _c(60, 140, 50)},
               shape="sphere", colour="red", material=""),
    ObjectType("ketchup_container", "obstacle", (0.07, 0.05, 0.19), 0.30, 0.6,
               "hull", {"body": _c(205, 25, 20), "cap": _c(245, 245, 240), "label": _c(250, 220, 60)},
               shape="box", colour="red", material="plastic"),
    ObjectType("wooden_toy_car", "obstacle", (0.14, 0.07, 0.07), 0.15, 0.5,
               "primitives", {"body": _c(210, 165, 100), "cabin": _c(185, 135, 75),
                              "wheels": _c(60, 40, 25), "window": _c(120, 170, 200)},
               shape="irregular", colour="", material=""),
    ObjectType("teddy_bear", "obstacle", (0.16, 0.12, 0.22), 0.25, 0.9,
               "primitives", {"fur": _c(160, 105, 55), "muzzle": _c(225, 195, 150),
                              "eyes": _c(20, 15, 10), "nose": _c(35, 20, 15)},
               shape="irregular", colour="brown", material=""),
    ObjectType("baby_bottle", "obstacle", (0.07, 0.07, 0.18), 0.12, 0.6, "hull",
               {"body": _c(235, 240, 245, 0.85), "collar": _c(120, 190, 235),
                "nipple": _c(240, 200, 140, 0.9), "milk": _c(250, 250, 245)},
               shape="cylinder", colour="clear", material="plastic"),
    ObjectType("white_cup", "obstacle", (0.08, 0.08, 0.10), 0.15, 0.6, "hull",
               {"body": _c(245, 245, 245), "inside": _c(225, 225, 225)},
               shape="cylinder", colour="", material="ceramic"),
    ObjectType("camera", "obstacle", (0.13, 0.08, 0.09), 0.45, 0.6, "primitives",
               {"body": _c(30, 30, 32), "lens": _c(55, 55, 60), "glass": _c(40, 60, 110),
                "button": _c(180, 180, 185)},
               shape="box", colour="black", material=""),
    ObjectType("black_soy_sauce_bottle", "obstacle", (0.06, 0.06, 0.15), 0.20, 0.6,
               "hull", {"body": _c(25, 18, 15), "cap": _c(190, 30, 30), "label": _c(235, 225, 200)},
               shape="cylinder", colour="", material="glass"),
    ObjectType("salt_container", "obstacle", (0.07, 0.07, 0.13), 0.25, 0.6, "hull",
               {"body": _c(40, 90, 190), "lid": _c(240, 240, 240), "label": _c(250, 250, 250)},
               shape="cylinder", colour="blue", material="plastic"),
    ObjectType("banana", "obstacle", (0.19, 0.06, 0.045), 0.12, 0.7, "hull",
               {"peel": _c(240, 205, 45), "tips": _c(80, 60, 25)},
               shape="irregular", colour="yellow", material=""),
    ObjectType("book", "obstacle", (0.15, 0.04, 0.22), 0.40, 0.6, "hull",
               {"cover": _c(35, 95, 70), "pages": _c(245, 240, 225), "spine": _c(200, 170, 60)},
               shape="box", colour="green", material=""),
    ObjectType("vase", "obstacle", (0.10, 0.10, 0.22), 0.50, 0.6, "hull",
               {"body": _c(70, 120, 170), "rim": _c(230, 230, 235)},
               shape="cylinder", colour="blue", material="glass"),
    ObjectType("potted_plant", "obstacle", (0.13, 0.13, 0.22), 0.60, 0.7, "primitives",
               {"pot": _c(175, 85, 50), "soil": _c(70, 45, 30), "leaves": _c(55, 135, 55)},
               shape="irregular", colour="green", material="ceramic"),
    ObjectType("alarm_clock", "obstacle", (0.11, 0.06, 0.13), 0.30, 0.6,
               "primitives", {"body": _c(210, 40, 45), "face": _c(250, 250, 245),
                              "bells": _c(200, 200, 205), "hands": _c(20, 20, 20)},
               shape="irregular", colour="red", material="metal"),
    ObjectType("lemon", "obstacle", (0.09, 0.06, 0.06), 0.10, 0.6, "hull",
               {"peel": _c(245, 225, 40)}, shape="sphere", colour="yellow", material=""),
    ObjectType("desk_lamp", "obstacle", (0.16, 0.12, 0.32), 0.80, 0.7,
               "primitives", {"base": _c(35, 35, 40), "arm": _c(200, 200, 205),
                              "shade": _c(235, 180, 40), "bulb": _c(255, 250, 210)},
               shape="irregular", colour="yellow", material="metal"),
    ObjectType("pencil_cup", "obstacle", (0.08, 0.08, 0.15), 0.20, 0.6, "hull",
               {"body": _c(90, 90, 100), "pencils": _c(240, 190, 40), "tips": _c(220, 60, 60)},
               shape="cylinder", colour="grey", material="metal"),
    ObjectType("stapler", "obstacle", (0.15, 0.04, 0.06), 0.25, 0.6, "hull",
               {"base": _c(30, 30, 35), "top": _c(40, 110, 200)},
               shape="box", colour="blue", material="metal"),
    ObjectType("bowl", "obstacle", (0.14, 0.14, 0.06), 0.20, 0.6, "primitives",
               {"outside": _c(150, 40, 30), "inside": _c(200, 60, 45)},
               shape="irregular", colour="red", material="wooden"),
    ObjectType("teapot", "obstacle", (0.20, 0.13, 0.15), 0.60, 0.6, "primitives",
               {"body": _c(235, 235, 230), "pattern": _c(70, 110, 180), "lid": _c(235, 235, 230)},
               shape="irregular", colour="white", material="ceramic"),
    ObjectType("candle", "obstacle", (0.05, 0.05, 0.14), 0.15, 0.6, "hull",
               {"wax": _c(245, 235, 215), "wick": _c(30, 25, 20), "holder": _c(190, 160, 70)},
               shape="cylinder", colour="white", material="wax"),
    ObjectType("pepper_mill", "obstacle", (0.06, 0.06, 0.18), 0.30, 0.6, "hull",
               {"wood": _c(110, 65, 35), "knob": _c(190, 190, 195)},
               shape="cylinder", colour="brown", material="wooden"),
    ObjectType("flashlight", "obstacle", (0.16, 0.045, 0.045), 0.20, 0.6, "hull",
               {"body": _c(40, 40, 45), "head": _c(200, 200, 205), "lens": _c(240, 240, 200),
                "switch": _c(210, 60, 40)}, shape="lying_cylinder", colour="black", material="metal"),
    ObjectType("toy_robot", "obstacle", (0.10, 0.06, 0.16), 0.20, 0.6,
               "primitives", {"body": _c(170, 175, 185), "head": _c(190, 195, 205),
                              "eyes": _c(40, 200, 255), "limbs": _c(220, 70, 50)},
               shape="irregular", colour="silver", material="plastic"),
    ObjectType("tissue_box", "obstacle", (0.24, 0.12, 0.09), 0.20, 0.6, "hull",
               {"box": _c(120, 190, 215), "tissue": _c(250, 250, 250), "slot": _c(60, 90, 110)},
               shape="box", colour="light_blue", material="cardboard"),
    # ---- 14 targets --------------------------------------------------------
    ObjectType("plastic_bottle", "target", (0.07, 0.07, 0.21), 0.25, 0.6, "hull",
               {"body": _c(190, 225, 240, 0.75), "cap": _c(30, 90, 200), "label": _c(60, 160, 90),
                "water": _c(170, 210, 235, 0.6)},
               shape="cylinder", colour="clear", material=""),
    ObjectType("rubiks_cube", "target", (0.057, 0.057, 0.057), 0.10, 0.6,
               "hull", {"body": _c(20, 20, 20), "red": _c(200, 20, 30), "green": _c(20, 160, 60),
                        "blue": _c(20, 70, 200), "yellow": _c(250, 215, 0),
                        "orange": _c(255, 120, 0), "white": _c(245, 245, 245)},
               shape="box", colour="colourful", material="plastic"),
    ObjectType("blue_cigarette_box", "target", (0.056, 0.024, 0.088), 0.03, 0.5,
               "hull", {"box": _c(25, 70, 170), "band": _c(245, 245, 245), "lid": _c(20, 55, 140)},
               shape="box", colour="", material="cardboard"),
    ObjectType("hourglass", "target", (0.07, 0.07, 0.15), 0.25, 0.6, "primitives",
               {"frame": _c(120, 75, 40), "glass": _c(220, 235, 245, 0.5), "sand": _c(225, 190, 120)},
               shape="cylinder", colour="brown", material="glass"),
    ObjectType("soda_can", "target", (0.066, 0.066, 0.122), 0.35, 0.5, "hull",
               {"body": _c(200, 25, 35), "top": _c(200, 200, 205), "band": _c(245, 245, 245)},
               shape="cylinder", colour="red", material="metal"),
    ObjectType("tennis_ball", "target", (0.067, 0.067, 0.067), 0.058, 0.8, "hull",
               {"felt": _c(205, 230, 50), "seam": _c(245, 245, 240)}, shape="sphere", colour="yellow", material=""),
    ObjectType("coffee_mug", "target", (0.12, 0.085, 0.10), 0.30, 0.6, "primitives",
               {"body": _c(40, 110, 70), "inside": _c(235, 230, 220), "handle": _c(40, 110, 70)},
               shape="irregular", colour="green", material="ceramic"),
    ObjectType("milk_carton", "target", (0.07, 0.07, 0.19), 0.45, 0.6, "hull",
               {"carton": _c(250, 250, 250), "label": _c(40, 120, 210), "cap": _c(240, 200, 40)},
               shape="box", colour="white", material=""),
    ObjectType("orange", "target", (0.075, 0.075, 0.072), 0.15, 0.7, "hull",
               {"peel": _c(245, 140, 20), "stem": _c(80, 110, 40)}, shape="sphere", colour="", material=""),
    ObjectType("tv_remote", "target", (0.05, 0.17, 0.025), 0.12, 0.6, "hull",
               {"body": _c(35, 35, 40), "buttons": _c(200, 200, 205), "power": _c(220, 40, 40)},
               shape="box", colour="black", material="plastic"),
    ObjectType("juice_box", "target", (0.06, 0.04, 0.10), 0.22, 0.6, "hull",
               {"carton": _c(250, 165, 30), "label": _c(80, 170, 50), "straw": _c(245, 245, 245)},
               shape="box", colour="orange", material=""),
    ObjectType("toy_block", "target", (0.06, 0.06, 0.06), 0.08, 0.6, "hull",
               {"wood": _c(230, 80, 60), "letter": _c(250, 240, 200)},
               shape="box", colour="red", material="wooden"),
    ObjectType("rubber_duck", "target", (0.10, 0.08, 0.09), 0.06, 0.7,
               "primitives", {"body": _c(250, 215, 30), "beak": _c(245, 120, 20),
                              "eyes": _c(20, 20, 20)},
               shape="irregular", colour="yellow", material=""),
    ObjectType("spray_can", "target", (0.055, 0.055, 0.19), 0.35, 0.5, "hull",
               {"body": _c(230, 110, 160), "cap": _c(250, 250, 250), "nozzle": _c(40, 40, 40)},
               shape="cylinder", colour="pink", material="metal"),
)

DESTINATIONS: tuple[DestinationType, ...] = (
    DestinationType("desk", (1.20, 0.60, 0.72), (0.70, 0.45), (0.72,), None, "above",
                    {"top": _c(170, 125, 80), "legs": _c(60, 60, 65)}),
    DestinationType("dining_table", (1.40, 0.80, 0.72), (0.70, 0.50), (0.72,),
                    None, "above", {"top": _c(120, 80, 50), "legs": _c(95, 60, 35)}),
    DestinationType("low_table", (0.90, 0.50, 0.40), (0.60, 0.40), (0.40,), None,
                    "above", {"top": _c(230, 225, 215), "legs": _c(150, 110, 70)}),
    DestinationType("two_board_shelf", (0.80, 0.35, 1.20), (0.70, 0.30), (0.42, 0.80),
                    0.34, "front", {"boards": _c(210, 190, 150), "frame": _c(140, 105, 70)}),
    DestinationType("kitchen_counter", (1.50, 0.60, 0.90), (0.70, 0.45), (0.90,),
                    None, "above", {"top": _c(200, 200, 195), "cabinet": _c(245, 245, 240)}),
    DestinationType("side_table", (0.45, 0.45, 0.55), (0.40, 0.40), (0.55,), None,
                    "above", {"top": _c(90, 55, 35), "legs": _c(90, 55, 35)}),
)

ROOMS: tuple[RoomType, ...] = (
    RoomType("living_room", (5.0, 4.5), 2.6, _c(150, 110, 75), "flat",
             _c(235, 230, 215), 0.80, (1.0, 0.97, 0.9), ("sofa", "tv_stand", "rug")),
    RoomType("kitchen", (4.0, 3.5), 2.5, _c(200, 200, 200), "checker",
             _c(240, 240, 235), 0.90, (1.0, 1.0, 1.0), ("fridge", "cupboard")),
    RoomType("dining_room", (4.5, 4.0), 2.6, _c(130, 90, 60), "flat",
             _c(225, 215, 195), 0.75, (1.0, 0.93, 0.82), ("cupboard", "chair")),
    RoomType("bedroom", (4.0, 4.0), 2.5, _c(180, 160, 140), "flat",
             _c(200, 210, 230), 0.65, (1.0, 0.95, 0.88), ("bed", "wardrobe")),
    RoomType("study", (3.5, 3.5), 2.5, _c(110, 80, 55), "flat",
             _c(215, 200, 170), 0.70, (1.0, 0.94, 0.85), ("bookcase", "chair")),
    RoomType("office", (5.0, 5.0), 2.8, _c(120, 125, 130), "checker",
             _c(235, 235, 235), 1.00, (0.95, 0.98, 1.0), ("cabinet", "chair", "whiteboard")),
    RoomType("kids_room", (4.0, 3.5), 2.5, _c(170, 200, 120), "checker",
             _c(250, 225, 160), 0.85, (1.0, 1.0, 0.95), ("bed", "toy_box")),
    RoomType("japanese_room", (3.6, 3.6), 2.4, _c(195, 185, 130), "checker",
             _c(230, 220, 190), 0.75, (1.0, 0.96, 0.88), ("tansu", "cushion")),
    RoomType("studio", (4.5, 3.0), 2.5, _c(160, 150, 140), "flat",
             _c(245, 245, 245), 0.90, (1.0, 1.0, 1.0), ("bed", "fridge", "rug")),
    RoomType("sunroom", (4.0, 4.0), 2.7, _c(210, 190, 160), "checker",
             _c(220, 235, 225), 1.10, (1.0, 1.0, 0.92), ("potted_tree", "armchair")),
)


def obstacles() -> tuple[ObjectType, ...]:
    """The 25 obstacle types, in catalogue order."""
    return tuple(o for o in OBJECTS if o.role == "obstacle")


def targets() -> tuple[ObjectType, ...]:
    """The 14 target types, in catalogue order."""
    return tuple(o for o in OBJECTS if o.role == "target")


def _lookup(kind: str, entries: tuple, name: str):
    for entry in entries:
        if entry.name == name:
            return entry
    raise UnknownNameError(kind, name, (e.name for e in entries))


def get_object(name: str, role: Role | None = None) -> ObjectType:
    """The object type called ``name``; with ``role``, only among obstacles or targets."""
    entries = OBJECTS if role is None else tuple(o for o in OBJECTS if o.role == role)
    return _lookup(role or "object", entries, name)


def get_destination(name: str) -> DestinationType:
    """The destination type called ``name``."""
    return _lookup("destination", DESTINATIONS, name)


def get_room(name: str) -> RoomType:
    """The room layout called ``name``."""
    return _lookup("room", ROOMS, name)


def catalog_dict() -> dict[str, list[dict]]:
    """The whole catalogue as JSON-ready data (what ``bila-sim catalog --json`` prints, with each
    entry's Japanese display name added)."""
    return {
        "rooms": [asdict(r) for r in ROOMS],
        "destinations": [asdict(d) for d in DESTINATIONS],
        "obstacles": [asdict(o) for o in obstacles()],
        "targets": [asdict(o) for o in targets()],
    }
