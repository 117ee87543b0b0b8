"""The solids every object is made of: transforms, mesh makers and MuJoCo collision primitives.

Revolved profiles, boxes, tubes, ellipsoids and the rest, each a closed mesh placed by a
position and a rotation; `primitive_mesh` gives a collision primitive's mesh (for the hull
checks). Everything is deterministic, so the same code always gives the same vertices.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh
import trimesh.transformations as tf
from trimesh.creation import revolve

from bila_sim.world.canonical import rotation_quat

PrimitiveType = Literal["box", "sphere", "capsule", "cylinder", "ellipsoid"]
Vec = Sequence[float]


@dataclass(frozen=True)
class VisualPart:
    """One coloured piece of an object; ``part`` is a key of the catalogue ``colors``."""

    part: str
    mesh: trimesh.Trimesh


@dataclass(frozen=True)
class CollisionPrimitive:
    """A MuJoCo collision geom: ``size`` as MuJoCo reads it, ``quat`` as wxyz."""

    type: PrimitiveType
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)


Parts = list[VisualPart]
Prims = list[CollisionPrimitive]
Builder = Callable[[], tuple[Parts, Prims]]


def registrar(table: dict[str, Builder]) -> Callable[[str], Callable[[Builder], Builder]]:
    """A decorator that records the geometry builder of catalogue object ``name`` in ``table``."""

    def builder(name: str) -> Callable[[Builder], Builder]:
        def register(fn: Builder) -> Builder:
            table[name] = fn
            return fn

        return register

    return builder


# ---- transforms -------------------------------------------------------------


def rot(axis: str, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` radians about the x, y or z axis."""
    vec = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[axis]
    return tf.rotation_matrix(angle, vec)[:3, :3]


def align_z(direction: Vec) -> np.ndarray:
    """3x3 rotation taking +z onto ``direction``."""
    return trimesh.geometry.align_vectors([0.0, 0.0, 1.0], np.asarray(direction, float))[:3, :3]


def matrix(pos: Vec = (0, 0, 0), rot: np.ndarray | None = None) -> np.ndarray:
    out = np.eye(4)
    if rot is not None:
        out[:3, :3] = rot
    out[:3, 3] = pos
    return out


def placed(mesh: trimesh.Trimesh, pos: Vec = (0, 0, 0), rot: np.ndarray | None = None,
           scale: Vec = (1, 1, 1)) -> trimesh.Trimesh:
    """A copy of ``mesh`` scaled per axis, then rotated, then moved to ``pos``."""
    vertices = np.asarray(mesh.vertices) * np.asarray(scale, float)
    vertices = trimesh.transform_points(vertices, matrix(pos, rot))
    return solid(vertices, np.asarray(mesh.faces))


def solid(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A mesh with outward-facing triangles (negative volume means inside-out)."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


# ---- mesh makers ------------------------------------------------------------


def lathe(profile: Sequence[Vec], sections: int = 24, pos: Vec = (0, 0, 0),
          rot: np.ndarray | None = None, scale: Vec = (1, 1, 1)) -> trimesh.Trimesh:
    """A solid of revolution about +z from (radius, height) points.

    Open profiles start and end on the axis; closed loops (first point repeated)
    make rings. ``sections`` is a multiple of 4 so the bounding box is exact.
    """
    mesh = revolve(np.asarray(profile, float), sections=sections)
    return placed(mesh, pos, rot, scale)


def ring(r_in: float, r_out: float, z0: float, z1: float, sections: int = 24) -> trimesh.Trimesh:
    """A thin-walled band (labels, collars, rims)."""
    return lathe([(r_in, z0), (r_out, z0), (r_out, z1), (r_in, z1), (r_in, z0)], sections)


def box(extents: Vec, pos: Vec = (0, 0, 0), rot: np.ndarray | None = None) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=matrix(pos, rot))


def cylinder(radius: float, height: float, pos: Vec = (0, 0, 0), axis: Vec = (0, 0, 1),
             sections: int = 24) -> trimesh.Trimesh:
    """A cylinder centred at ``pos`` along ``axis``."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    return placed(mesh, pos, align_z(axis))


def rod(p0: Vec, p1: Vec, radius: float, sections: int = 12) -> trimesh.Trimesh:
    """A cylinder from point ``p0`` to point ``p1``."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    return cylinder(radius, float(np.linalg.norm(b - a)), (a + b) / 2, b - a, sections)


def ellipsoid(radii: Vec, pos: Vec = (0, 0, 0), rot: np.ndarray | None = None,
              rings: int = 8, segments: int = 12) -> trimesh.Trimesh:
    """A UV ellipsoid whose bounding box is exactly ``radii`` (even rings, segments % 4 == 0)."""
    theta = np.pi * np.arange(1, rings) / rings
    phi = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.outer(np.sin(theta), np.cos(phi)), np.outer(np.sin(theta), np.sin(phi)),
                     np.outer(np.cos(theta), np.ones(segments))], axis=-1).reshape(-1, 3)
    vertices = np.vstack([[0, 0, 1], ring, [0, 0, -1]])
    faces = []
    bottom = len(vertices) - 1
    for k in range(segments):
        k1 = (k + 1) % segments
        faces.append((0, 1 + k1, 1 + k))
        last = 1 + (rings - 2) * segments
        faces.append((bottom, last + k, last + k1))
        for i in range(rings - 2):
            a, b = 1 + i * segments + k, 1 + i * segments + k1
            faces += [(a, b, b + segments), (a, b + segments, a + segments)]
    return placed(solid(vertices, np.array(faces)), pos, rot, radii)


def sphere(radius: float, pos: Vec, rings: int = 6, segments: int = 8) -> trimesh.Trimesh:
    return ellipsoid((radius, radius, radius), pos, rings=rings, segments=segments)


def tube(points: Sequence[Vec], radii: float | Sequence[float], sides: int = 10,
         closed: bool = False) -> trimesh.Trimesh:
    """A circle swept along a polyline (parallel-transport frames), capped unless closed."""
    pts = np.asarray(points, float)
    n = len(pts)
    rad = np.broadcast_to(np.asarray(radii, float), (n,))
    tangents = np.roll(pts, -1, 0) - np.roll(pts, 1, 0) if closed else np.gradient(pts, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(tangents[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    normal = np.cross(tangents[0], ref)
    angles = 2 * np.pi * np.arange(sides) / sides
    rings = []
    for p, t, r in zip(pts, tangents, rad, strict=True):
        normal = normal - normal.dot(t) * t
        normal /= np.linalg.norm(normal)
        binormal = np.cross(t, normal)
        rings.append(p + r * (np.outer(np.cos(angles), normal) + np.outer(np.sin(angles), binormal)))
    vertices = np.vstack(rings)
    faces = []
    for i in range(n if closed else n - 1):
        j = (i + 1) % n
        for k in range(sides):
            k1 = (k + 1) % sides
            faces += [(i * sides + k, i * sides + k1, j * sides + k1),
                      (i * sides + k, j * sides + k1, j * sides + k)]
    if not closed:
        start, end = len(vertices), len(vertices) + 1
        vertices = np.vstack([vertices, pts[0], pts[-1]])
        last = (n - 1) * sides
        for k in range(sides):
            k1 = (k + 1) % sides
            faces += [(start, k1, k), (end, last + k, last + k1)]
    return solid(vertices, np.array(faces))


def prism(polygon: Sequence[Vec], depth: float, plane: str = "xz",
          offset: float = 0.0) -> trimesh.Trimesh:
    """A convex polygon drawn in ``plane`` extruded ``depth`` along the third axis.

    ``plane`` "xz" extrudes along y, "yz" along x, "xy" along z; the extrusion is
    centred on ``offset`` along that axis.
    """
    poly = np.asarray(polygon, float)
    n = len(poly)
    u, v, w = {"xz": (0, 2, 1), "yz": (1, 2, 0), "xy": (0, 1, 2)}[plane]
    vertices = np.zeros((2 * n, 3))
    for side, d in enumerate((offset - depth / 2, offset + depth / 2)):
        vertices[side * n:(side + 1) * n, u] = poly[:, 0]
        vertices[side * n:(side + 1) * n, v] = poly[:, 1]
        vertices[side * n:(side + 1) * n, w] = d
    faces = [(0, i + 1, i) for i in range(1, n - 1)]
    faces += [(n, n + i, n + i + 1) for i in range(1, n - 1)]
    for i in range(n):
        j = (i + 1) % n
        faces += [(i, j, n + j), (i, n + j, n + i)]
    return solid(vertices, np.array(faces))


def shell(polyline: Sequence[Vec], inset: float, thickness: float = 0.0006,
          sections: int = 24) -> trimesh.Trimesh:
    """A thin revolved liner just inside a cup's inner wall, for a second colour.

    ``polyline`` runs (radius, height) from the rim down to the axis; the liner
    sits ``inset`` towards the cavity (to the left of the walking direction).
    """
    pts = np.asarray(polyline, float)
    tangents = np.gradient(pts, axis=0)
    tangents /= np.linalg.norm(tangents, axis=1, keepdims=True)
    inward = np.stack([-tangents[:, 1], tangents[:, 0]], axis=1)
    near = pts + inward * inset
    far = pts + inward * (inset + thickness)
    near[-1, 0] = far[-1, 0] = 0.0
    profile = np.vstack([[[0.0, near[-1, 1]]], near[::-1], far, [[0.0, far[-1, 1]]]])
    return lathe(profile, sections)


# ---- collision primitive makers --------------------------------------------


def prim(kind: PrimitiveType, size: Vec, pos: Vec = (0, 0, 0),
         rot: np.ndarray | None = None) -> CollisionPrimitive:
    quat = (1.0, 0.0, 0.0, 0.0) if rot is None else rotation_quat(rot)
    return CollisionPrimitive(kind, tuple(float(s) for s in size),
                              tuple(float(x) for x in pos), quat)


def prim_between(kind: Literal["capsule", "cylinder"], p0: Vec, p1: Vec,
                 radius: float) -> CollisionPrimitive:
    """A capsule or cylinder whose axis runs from ``p0`` to ``p1``."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    return prim(kind, (radius, np.linalg.norm(b - a) / 2), (a + b) / 2, align_z(b - a))


def primitive_mesh(prim: CollisionPrimitive) -> trimesh.Trimesh:
    """A fine triangle mesh of a collision primitive (for volumes, inertia and tests)."""
    s = prim.size
    if prim.type == "box":
        mesh = trimesh.creation.box(extents=[2 * s[0], 2 * s[1], 2 * s[2]])
    elif prim.type == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=s[0])
    elif prim.type == "capsule":
        mesh = trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[24, 24])
    elif prim.type == "cylinder":
        mesh = trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=48)
    else:
        mesh = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        mesh.apply_scale(s)
    mesh.apply_transform(tf.translation_matrix(prim.pos) @ tf.quaternion_matrix(prim.quat))
    return mesh


def parts(part: str, *meshes: trimesh.Trimesh) -> Parts:
    """Visual parts of one colour."""
    return [VisualPart(part, m) for m in meshes]


def cup_profile(r_bottom: float, r_top: float, height: float,
                wall: float, floor: float) -> tuple[list[Vec], list[Vec]]:
    """Outer solid profile of a straight-walled open cup and its inner wall polyline."""
    inner = [(r_top - wall, height), (r_bottom - wall, floor), (0.0, floor)]
    outer = [(0, 0), (r_bottom - 0.002, 0), (r_bottom, 0.002), (r_top, height), *inner]
    return outer, inner
