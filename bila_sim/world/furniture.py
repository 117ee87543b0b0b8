"""Destinations (furniture) built from box primitives, and their placement surfaces.

Furniture frame: origin on the floor below the centre of the piece, +y away from
the robot, so the front edge (the robot's side) is at ``y = -depth / 2``.
Boxes are exact collision geometry, so the visual and the physical furniture
are the same thing and need no baked mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco

from bila_sim.world import physics
from bila_sim.world.catalog import DestinationType

BOARD = 0.03
"""Thickness of table tops and shelf boards (m)."""

FRONT_MARGIN = 0.03
"""Gap between the front edge of the furniture and the front of the workspace (m)."""
SHELF_SIDE, SHELF_BACK = 0.02, 0.015
"""Thickness of a shelf's side panels and of its back panel (m)."""


@dataclass(frozen=True)
class Box:
    """One box of a piece of furniture, in the furniture frame."""

    part: str
    half: tuple[float, float, float]
    pos: tuple[float, float, float]


@dataclass(frozen=True)
class Surface:
    """A rectangle objects may be placed on, in the furniture frame.

    ``center`` is on the top face of the board; ``clearance`` is the free height
    above it (None when nothing is above).
    """

    index: int
    center: tuple[float, float, float]
    half: tuple[float, float]
    clearance: float | None

    @property
    def area(self) -> float:
        return 4.0 * self.half[0] * self.half[1]


def _legs(w: float, d: float, h: float, leg: float) -> list[Box]:
    """Four square legs under a top whose lower face is at ``h``."""
    x, y, z = w / 2 - leg, d / 2 - leg, h / 2
    return [Box("legs", (leg / 2, leg / 2, h / 2), (sx * x, sy * y, z))
            for sx in (-1, 1) for sy in (-1, 1)]


def destination_boxes(dest: DestinationType) -> list[Box]:
    """The boxes that make up ``dest``; their union is the furniture."""
    w, d, h = dest.size
    if dest.name == "two_board_shelf":
        side, back = SHELF_SIDE, SHELF_BACK
        inner = w / 2 - side
        boxes = [
            Box("frame", (side / 2, d / 2, h / 2), (-w / 2 + side / 2, 0.0, h / 2)),
            Box("frame", (side / 2, d / 2, h / 2), (w / 2 - side / 2, 0.0, h / 2)),
            Box("frame", (inner, back / 2, h / 2), (0.0, d / 2 - back / 2, h / 2)),
            Box("frame", (w / 2, d / 2, BOARD / 2), (0.0, 0.0, h - BOARD / 2)),
            Box("frame", (inner, d / 2, 0.04), (0.0, 0.0, 0.04)),
        ]
        boxes += [Box("boards", (inner, d / 2 - back / 2, BOARD / 2),
                      (0.0, -back / 2, top - BOARD / 2)) for top in dest.boards]
        return boxes
    top = Box("top", (w / 2, d / 2, BOARD / 2), (0.0, 0.0, h - BOARD / 2))
    if dest.name == "kitchen_counter":
        overhang = 0.03
        body_h = h - BOARD
        return [top, Box("cabinet", (w / 2 - overhang, d / 2 - overhang, body_h / 2),
                         (0.0, overhang, body_h / 2))]
    leg = {"dining_table": 0.07, "side_table": 0.04}.get(dest.name, 0.05)
    return [top, *_legs(w, d, h - BOARD, leg)]


@dataclass(frozen=True)
class BoardTop:
    """The whole top face of one board, in the furniture frame, and which of its sides are open.

    An object can fall off an open side; a shelf's sides and back are panels. This is the real
    edge a person means by "at the edge of the desk", not the workspace inside it (`Surface`)."""

    x: tuple[float, float]
    y: tuple[float, float]
    open_sides: tuple[str, ...]
    """Of "front" (-y, the robot's side), "back", "left" (-x), "right"."""


def board_tops(dest: DestinationType) -> list[BoardTop]:
    """The top face of every board of ``dest`` (lowest first), as `destination_boxes` builds them."""
    w, d, _ = dest.size
    if dest.name == "two_board_shelf":
        side, back = SHELF_SIDE, SHELF_BACK
        return [BoardTop((-w / 2 + side, w / 2 - side), (-d / 2, d / 2 - back), ("front",)) for _ in dest.boards]
    return [BoardTop((-w / 2, w / 2), (-d / 2, d / 2), ("front", "back", "left", "right")) for _ in dest.boards]


def destination_surfaces(dest: DestinationType) -> list[Surface]:
    """The workspace rectangles of ``dest``, one per board, in the furniture frame."""
    ww, wd = dest.workspace
    front = -dest.size[1] / 2 + FRONT_MARGIN
    return [
        Surface(i, (0.0, front + wd / 2, top), (ww / 2, wd / 2), dest.clearance)
        for i, top in enumerate(dest.boards)
    ]


def attach_destination(spec: mujoco.MjSpec, body: mujoco.MjsBody, dest: DestinationType) -> None:
    """Add the furniture's boxes to ``body`` as collision-and-visual geoms."""
    for i, box in enumerate(destination_boxes(dest)):
        body.add_geom(
            name=f"{dest.name}/box/{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=box.half,
            pos=box.pos,
            rgba=dest.colors[box.part],
            friction=(0.6, physics.TORSIONAL_FRICTION, physics.ROLLING_FRICTION),
            solref=physics.CONTACT_SOLREF,
            density=500.0,
        )

