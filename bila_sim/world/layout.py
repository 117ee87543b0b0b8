"""Rejection sampling of obstacle footprints on placement surfaces (pure 2-D geometry).

Footprints are oriented rectangles. Rejection sampling is bounded: a request
that cannot be met raises `SceneSamplingError` naming the cause and the remedy,
it never loops forever. An obviously impossible request (more footprint area
than the surfaces can hold) is refused before any try.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bila_sim.errors import SceneSamplingError
from bila_sim.world.canonical import matmul
from bila_sim.world.catalog import ObjectType
from bila_sim.world.furniture import Surface

GAP = 0.01
"""Minimum free gap between two obstacle footprints (m)."""

TRIES_PER_OBJECT = 100
LAYOUT_TRIES = 10
PACKING_LIMIT = 0.6
"""Footprint area above this share of the surface area is refused outright:
random sequential placement of rectangles rarely packs denser than ~50 %."""


@dataclass(frozen=True)
class Placement:
    """Where one obstacle stands: surface, centre of its footprint, yaw."""

    surface: int
    x: float
    y: float
    yaw: float


def placed(points: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """``points`` (K, 2) of a body's own frame, for the body at (``x``, ``y``) turned by ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return matmul(points, np.array([[c, s], [-s, c]])) + (x, y)


def corners(x: float, y: float, yaw: float, half: tuple[float, float]) -> np.ndarray:
    """The four corners (4, 2) of a rectangle with half extents ``half`` rotated by ``yaw``."""
    return placed(np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.asarray(half), x, y, yaw)


def rectangles_overlap(a: np.ndarray, b: np.ndarray, gap: float = 0.0) -> bool:
    """Whether two convex quadrilaterals (4, 2) come closer than ``gap`` (separating axes)."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for nx, ny in np.stack([-edges[:, 1], edges[:, 0]], axis=1):
            n = np.array([nx, ny]) / np.hypot(nx, ny)
            pa, pb = matmul(a, n), matmul(b, n)
            if pa.max() + gap <= pb.min() or pb.max() + gap <= pa.min():
                return False
    return True


def fits_height(obj: ObjectType, surface: Surface) -> bool:
    """Whether ``obj`` stands upright under the board above ``surface`` (2 cm to spare)."""
    return surface.clearance is None or obj.size[2] <= surface.clearance - 0.02


def sample_layout(objects: list[ObjectType], surfaces: list[Surface],
                  rng: np.random.Generator) -> list[Placement]:
    """Non-overlapping placements for ``objects`` (in order) on ``surfaces``.

    Each object picks a surface it fits under (probability proportional to area),
    a uniform yaw and a uniform position with its whole footprint inside. The
    largest footprints are placed first, which packs far better than random order.
    """
    for obj in objects:
        if not any(fits_height(obj, s) for s in surfaces):
            raise SceneSamplingError(
                f"{obj.name} ({obj.size[2]:.2f} m tall) fits on no surface of this destination; "
                "choose another destination or leave it out of the obstacles")
    need = sum(o.size[0] * o.size[1] for o in objects)
    have = sum(s.area for s in surfaces)
    if need > PACKING_LIMIT * have:
        raise SceneSamplingError(
            f"{len(objects)} obstacles need {need:.3f} m² of footprint but the workspace has "
            f"{have:.3f} m² (at most {PACKING_LIMIT:.0%} can be filled); "
            "ask for fewer obstacles or a larger destination")
    order = sorted(range(len(objects)), key=lambda i: -objects[i].size[0] * objects[i].size[1])
    for _ in range(LAYOUT_TRIES):
        placed = _try_layout([objects[i] for i in order], surfaces, rng)
        if placed is not None:
            return [placed[order.index(i)] for i in range(len(objects))]
    raise SceneSamplingError(
        f"could not place {len(objects)} obstacles without overlap in {LAYOUT_TRIES} layouts "
        f"of {TRIES_PER_OBJECT} tries per object; ask for fewer or smaller obstacles")


def _try_layout(objects: list[ObjectType], surfaces: list[Surface],
                rng: np.random.Generator) -> list[Placement] | None:
    placed: list[Placement] = []
    shapes: list[tuple[int, np.ndarray]] = []
    for obj in objects:
        usable = [s for s in surfaces if fits_height(obj, s)]
        weights = np.array([s.area for s in usable])
        half = (obj.size[0] / 2, obj.size[1] / 2)
        for _ in range(TRIES_PER_OBJECT):
            surface = usable[rng.choice(len(usable), p=weights / weights.sum())]
            yaw = float(rng.uniform(0.0, 2 * np.pi))
            reach = np.abs(corners(0.0, 0.0, yaw, half)).max(axis=0)
            room = np.asarray(surface.half) - reach
            if np.any(room < 0):
                continue
            x, y = np.asarray(surface.center[:2]) + rng.uniform(-room, room)
            quad = corners(float(x), float(y), yaw, half)
            if any(idx == surface.index and rectangles_overlap(quad, other, GAP)
                   for idx, other in shapes):
                continue
            placed.append(Placement(surface.index, float(x), float(y), yaw))
            shapes.append((surface.index, quad))
            break
        else:
            return None
    return placed
