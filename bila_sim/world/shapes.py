"""Procedural geometry of every catalogue object: its builder's parts, normalised, and its collision.

Each object is a handful of simple solids (`bila_sim.world.solids`: revolved profiles,
boxes, tubes, ellipsoids) coloured by part, built by `bila_sim.world.obstacle_shapes`
and `bila_sim.world.target_shapes`, so the 39 objects are recognisable at 224x224 from
about a metre while staying cheap for a CPU renderer (< ~2500 triangles each). Here
each is moved into the frame convention and given its convex hull or primitives.
Everything is deterministic: the same code always gives the same vertices, so
`bila_sim.world.bake` writes byte-identical files.

Frame convention (see `bila_sim.world.catalog`): origin at the centre of the face the
object rests on, +z up, the robot looks from -y, so faces and labels point -y.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from bila_sim.world import obstacle_shapes, solids, target_shapes
from bila_sim.world.catalog import get_object
from bila_sim.world.solids import CollisionPrimitive, Parts, Prims, VisualPart

HULL_MAX_VERTICES = 100
"""Hull vertices kept: about 2 * 100 - 4 = 196 faces, plenty for a contact hull."""


@dataclass(frozen=True)
class ObjectGeometry:
    """Visual parts plus either one convex hull mesh or a list of collision primitives."""

    visual: list[VisualPart]
    collision: trimesh.Trimesh | list[CollisionPrimitive]


_BUILDERS: dict[str, solids.Builder] = {**obstacle_shapes.BUILDERS, **target_shapes.BUILDERS}


def object_names() -> list[str]:
    """Names of every object that has a builder (all of the catalogue)."""
    return list(_BUILDERS)


def build(name: str) -> ObjectGeometry:
    """The geometry of catalogue object ``name``, in the object frame convention.

    The catalogue's ``collision`` field picks the hull or the builder's primitives.
    """
    obj = get_object(name)
    parts, prims = _normalised(*_BUILDERS[name]())
    unknown = {p.part for p in parts} - set(obj.colors)
    if unknown:
        raise ValueError(f"{name}: parts {sorted(unknown)} have no colour in the catalogue")
    if obj.collision == "hull":
        return ObjectGeometry(parts, convex_hull(parts))
    if not prims:
        raise ValueError(f"{name}: catalogue asks for primitives but the builder has none")
    return ObjectGeometry(parts, prims)


def _normalised(parts: Parts, prims: Prims) -> tuple[Parts, Prims]:
    """Parts and primitives moved so the visual box is centred in x/y and starts at z = 0.

    Builders place things by eye; this makes the frame convention exact.
    """
    lo, hi = np.array([p.mesh.bounds for p in parts]).transpose(1, 0, 2)
    lo, hi = lo.min(0), hi.max(0)
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    parts = [VisualPart(p.part, solids.placed(p.mesh, shift)) for p in parts]
    prims = [CollisionPrimitive(p.type, p.size, tuple(float(x) for x in np.add(p.pos, shift)),
                                p.quat) for p in prims]
    return parts, prims


def convex_hull(parts: Parts, max_vertices: int = HULL_MAX_VERTICES) -> trimesh.Trimesh:
    """Convex hull of all parts, thinned to ``max_vertices`` by farthest-point sampling.

    The axis extremes are kept first so the hull spans the object's bounding box.
    """
    hull = trimesh.util.concatenate([p.mesh for p in parts]).convex_hull
    points = np.asarray(hull.vertices)
    if len(points) <= max_vertices:
        return hull
    chosen = sorted({int(i) for i in np.concatenate([points.argmin(0), points.argmax(0)])})
    dist = np.min(np.linalg.norm(points[:, None] - points[chosen][None], axis=2), axis=1)
    while len(chosen) < max_vertices:
        pick = int(np.argmax(dist))
        chosen.append(pick)
        dist = np.minimum(dist, np.linalg.norm(points - points[pick], axis=1))
    return trimesh.convex.convex_hull(points[sorted(chosen)])
