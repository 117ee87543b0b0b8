"""Procedural geometry of every catalogue object.

Each object is a handful of simple solids (revolved profiles, boxes, tubes,
ellipsoids) coloured by part, so the 39 objects are recognisable at 224x224
from about a metre while staying cheap for a CPU renderer (< ~2500 triangles
each). Everything is deterministic: the same code always gives the same
vertices, so `bila_sim.world.assets` can bake byte-identical files.

Frame convention (see `bila_sim.world.catalog`): origin at the centre of the face the
object rests on, +z up, the robot looks from -y, so faces and labels point -y.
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
from bila_sim.world.catalog import get_object

PrimitiveType = Literal["box", "sphere", "capsule", "cylinder", "ellipsoid"]
Vec = Sequence[float]

HULL_MAX_VERTICES = 100
"""Hull vertices kept: about 2 * 100 - 4 = 196 faces, plenty for a contact hull."""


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


@dataclass(frozen=True)
class ObjectGeometry:
    """Visual parts plus either one convex hull mesh or a list of collision primitives."""

    visual: list[VisualPart]
    collision: trimesh.Trimesh | list[CollisionPrimitive]


Parts = list[VisualPart]
Prims = list[CollisionPrimitive]
Builder = Callable[[], tuple[Parts, Prims]]
_BUILDERS: dict[str, Builder] = {}


def _builder(name: str) -> Callable[[Builder], Builder]:
    """Register the geometry builder of catalogue object ``name``."""

    def register(fn: Builder) -> Builder:
        _BUILDERS[name] = fn
        return fn

    return register


# ---- transforms -------------------------------------------------------------


def _rot(axis: str, angle: float) -> np.ndarray:
    """3x3 rotation by ``angle`` radians about the x, y or z axis."""
    vec = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[axis]
    return tf.rotation_matrix(angle, vec)[:3, :3]


def _align_z(direction: Vec) -> np.ndarray:
    """3x3 rotation taking +z onto ``direction``."""
    return trimesh.geometry.align_vectors([0.0, 0.0, 1.0], np.asarray(direction, float))[:3, :3]


def _matrix(pos: Vec = (0, 0, 0), rot: np.ndarray | None = None) -> np.ndarray:
    out = np.eye(4)
    if rot is not None:
        out[:3, :3] = rot
    out[:3, 3] = pos
    return out


def _placed(mesh: trimesh.Trimesh, pos: Vec = (0, 0, 0), rot: np.ndarray | None = None,
            scale: Vec = (1, 1, 1)) -> trimesh.Trimesh:
    """A copy of ``mesh`` scaled per axis, then rotated, then moved to ``pos``."""
    vertices = np.asarray(mesh.vertices) * np.asarray(scale, float)
    vertices = trimesh.transform_points(vertices, _matrix(pos, rot))
    return _solid(vertices, np.asarray(mesh.faces))


def _solid(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A mesh with outward-facing triangles (negative volume means inside-out)."""
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


# ---- mesh makers ------------------------------------------------------------


def _lathe(profile: Sequence[Vec], sections: int = 24, pos: Vec = (0, 0, 0),
           rot: np.ndarray | None = None, scale: Vec = (1, 1, 1)) -> trimesh.Trimesh:
    """A solid of revolution about +z from (radius, height) points.

    Open profiles start and end on the axis; closed loops (first point repeated)
    make rings. ``sections`` is a multiple of 4 so the bounding box is exact.
    """
    mesh = revolve(np.asarray(profile, float), sections=sections)
    return _placed(mesh, pos, rot, scale)


def _ring(r_in: float, r_out: float, z0: float, z1: float, sections: int = 24) -> trimesh.Trimesh:
    """A thin-walled band (labels, collars, rims)."""
    return _lathe([(r_in, z0), (r_out, z0), (r_out, z1), (r_in, z1), (r_in, z0)], sections)


def _box(extents: Vec, pos: Vec = (0, 0, 0), rot: np.ndarray | None = None) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=_matrix(pos, rot))


def _cylinder(radius: float, height: float, pos: Vec = (0, 0, 0), axis: Vec = (0, 0, 1),
              sections: int = 24) -> trimesh.Trimesh:
    """A cylinder centred at ``pos`` along ``axis``."""
    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=sections)
    return _placed(mesh, pos, _align_z(axis))


def _rod(p0: Vec, p1: Vec, radius: float, sections: int = 12) -> trimesh.Trimesh:
    """A cylinder from point ``p0`` to point ``p1``."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    return _cylinder(radius, float(np.linalg.norm(b - a)), (a + b) / 2, b - a, sections)


def _ellipsoid(radii: Vec, pos: Vec = (0, 0, 0), rot: np.ndarray | None = None,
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
    return _placed(_solid(vertices, np.array(faces)), pos, rot, radii)


def _sphere(radius: float, pos: Vec, rings: int = 6, segments: int = 8) -> trimesh.Trimesh:
    return _ellipsoid((radius, radius, radius), pos, rings=rings, segments=segments)


def _tube(points: Sequence[Vec], radii: float | Sequence[float], sides: int = 10,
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
    return _solid(vertices, np.array(faces))


def _prism(polygon: Sequence[Vec], depth: float, plane: str = "xz",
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
    return _solid(vertices, np.array(faces))


def _shell(polyline: Sequence[Vec], inset: float, thickness: float = 0.0006,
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
    return _lathe(profile, sections)


# ---- collision primitive makers --------------------------------------------


def _p(kind: PrimitiveType, size: Vec, pos: Vec = (0, 0, 0),
       rot: np.ndarray | None = None) -> CollisionPrimitive:
    quat = (1.0, 0.0, 0.0, 0.0) if rot is None else rotation_quat(rot)
    return CollisionPrimitive(kind, tuple(float(s) for s in size),
                              tuple(float(x) for x in pos), quat)


def _p_between(kind: Literal["capsule", "cylinder"], p0: Vec, p1: Vec,
               radius: float) -> CollisionPrimitive:
    """A capsule or cylinder whose axis runs from ``p0`` to ``p1``."""
    a, b = np.asarray(p0, float), np.asarray(p1, float)
    return _p(kind, (radius, np.linalg.norm(b - a) / 2), (a + b) / 2, _align_z(b - a))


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


# ---- building ---------------------------------------------------------------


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
    parts = [VisualPart(p.part, _placed(p.mesh, shift)) for p in parts]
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


def _v(part: str, *meshes: trimesh.Trimesh) -> Parts:
    """Visual parts of one colour."""
    return [VisualPart(part, m) for m in meshes]


# ---- obstacles --------------------------------------------------------------


@_builder("apple")
def _apple() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0.006), (0.012, 0.002), (0.022, 0.0), (0.030, 0.004), (0.036, 0.012),
                   (0.0395, 0.024), (0.040, 0.036), (0.039, 0.048), (0.036, 0.058),
                   (0.030, 0.066), (0.022, 0.071), (0.013, 0.072), (0.006, 0.068), (0, 0.064)])
    stem = _rod((0, 0, 0.062), (0.003, 0, 0.08), 0.0022, 8)
    leaf = _ellipsoid((0.014, 0.006, 0.0015), (0.013, 0.0, 0.0735), _rot("y", -0.35),
                      rings=4, segments=8)
    return _v("body", body) + _v("stem", stem) + _v("leaf", leaf), []


@_builder("ketchup_container")
def _ketchup() -> tuple[Parts, Prims]:
    squash = (1.0, 0.05 / 0.07, 1.0)
    body = _lathe([(0, 0), (0.030, 0), (0.0335, 0.006), (0.0345, 0.02), (0.0345, 0.12),
                   (0.0325, 0.135), (0.027, 0.148), (0.02, 0.152), (0, 0.152)], scale=squash)
    label = _placed(_ring(0.033, 0.035, 0.045, 0.11), scale=squash)
    cap = _lathe([(0, 0.150), (0.021, 0.150), (0.021, 0.172), (0.016, 0.177), (0.007, 0.179),
                  (0.005, 0.19), (0, 0.19)], sections=16)
    return _v("body", body) + _v("label", label) + _v("cap", cap), []


@_builder("wooden_toy_car")
def _toy_car() -> tuple[Parts, Prims]:
    body = _box((0.14, 0.056, 0.028), (0, 0, 0.026))
    cabin = _box((0.07, 0.05, 0.03), (-0.008, 0, 0.055))
    window = _box((0.0712, 0.0512, 0.016), (-0.008, 0, 0.056))
    pillar = _box((0.008, 0.0522, 0.016), (-0.008, 0, 0.056))
    wheels, hubs = [], []
    for x in (-0.045, 0.045):
        for y in (-0.029, 0.029):
            wheels.append(_cylinder(0.015, 0.012, (x, y, 0.015), (0, 1, 0), 20))
            hubs.append(_cylinder(0.006, 0.002, (x, y * 1.22, 0.015), (0, 1, 0), 12))
    parts = (_v("body", body, *hubs) + _v("cabin", cabin, pillar) + _v("window", window)
             + _v("wheels", *wheels))
    prims = [_p("box", (0.07, 0.035, 0.02), (0, 0, 0.02)),
             _p("box", (0.035, 0.025, 0.015), (-0.008, 0, 0.055))]
    return parts, prims


@_builder("teddy_bear")
def _teddy_bear() -> tuple[Parts, Prims]:
    body_c, head_c = (0.0, 0.008, 0.062), (0.0, 0.002, 0.163)
    fur = [_ellipsoid((0.048, 0.042, 0.06), body_c, rings=10, segments=16),
           _ellipsoid((0.045, 0.043, 0.042), head_c, rings=10, segments=16)]
    prims = [_p("ellipsoid", (0.048, 0.042, 0.06), body_c),
             _p("sphere", (0.043,), head_c),
             _p("box", (0.02, 0.018, 0.003), (0.0, 0.008, 0.003))]
    muzzle = [_ellipsoid((0.021, 0.015, 0.016), (0, -0.036, 0.152)),
              _ellipsoid((0.028, 0.008, 0.034), (0, -0.028, 0.062))]
    nose = [_ellipsoid((0.008, 0.005, 0.006), (0, -0.05, 0.16), rings=4, segments=8)]
    eyes = []
    for s in (-1, 1):
        fur.append(_ellipsoid((0.017, 0.009, 0.017), (s * 0.034, 0.006, 0.203)))
        muzzle.append(_ellipsoid((0.009, 0.004, 0.009), (s * 0.034, 0.0, 0.203), rings=4))
        eyes.append(_sphere(0.005, (s * 0.017, -0.035, 0.176), 4, 8))
        arm_rot = _rot("y", s * 0.55) @ _rot("x", 0.35)
        arm_c = (s * 0.055, -0.01, 0.085)
        fur.append(_ellipsoid((0.017, 0.018, 0.042), arm_c, arm_rot))
        prims.append(_p("ellipsoid", (0.017, 0.018, 0.042), arm_c, arm_rot))
        leg_c = (s * 0.03, -0.03, 0.021)
        fur.append(_ellipsoid((0.022, 0.038, 0.021), leg_c))
        prims.append(_p("ellipsoid", (0.022, 0.038, 0.021), leg_c))
        muzzle.append(_ellipsoid((0.014, 0.003, 0.014), (s * 0.03, -0.067, 0.022), rings=4))
    parts = _v("fur", *fur) + _v("muzzle", *muzzle) + _v("nose", *nose) + _v("eyes", *eyes)
    return parts, prims


@_builder("baby_bottle")
def _baby_bottle() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0), (0.029, 0), (0.032, 0.004), (0.032, 0.118), (0, 0.118)])
    milk = _lathe([(0, 0.003), (0.029, 0.003), (0.0295, 0.08), (0, 0.08)])
    collar = _lathe([(0, 0.114), (0.035, 0.114), (0.035, 0.14), (0.031, 0.143), (0, 0.143)])
    nipple = _lathe([(0, 0.14), (0.02, 0.14), (0.02, 0.146), (0.011, 0.152), (0.008, 0.16),
                     (0.009, 0.168), (0.007, 0.175), (0.003, 0.18), (0, 0.18)], sections=16)
    marks = [_box((0.008, 0.0008, 0.0012), (0, -0.0322, z)) for z in (0.04, 0.06, 0.08, 0.1)]
    return (_v("body", body) + _v("milk", milk) + _v("collar", collar, *marks)
            + _v("nipple", nipple)), []


def _cup_profile(r_bottom: float, r_top: float, height: float,
                 wall: float, floor: float) -> tuple[list[Vec], list[Vec]]:
    """Outer solid profile of a straight-walled open cup and its inner wall polyline."""
    inner = [(r_top - wall, height), (r_bottom - wall, floor), (0.0, floor)]
    outer = [(0, 0), (r_bottom - 0.002, 0), (r_bottom, 0.002), (r_top, height), *inner]
    return outer, inner


@_builder("white_cup")
def _white_cup() -> tuple[Parts, Prims]:
    outer, inner = _cup_profile(0.033, 0.04, 0.1, 0.003, 0.008)
    return _v("body", _lathe(outer)) + _v("inside", _shell(inner, 0.0004)), []


@_builder("camera")
def _camera() -> tuple[Parts, Prims]:
    body = [_box((0.13, 0.044, 0.068), (0, 0.018, 0.034)),
            _box((0.042, 0.034, 0.022), (0, 0.02, 0.079)),
            _box((0.024, 0.01, 0.062), (-0.048, -0.008, 0.034))]
    lens = [_cylinder(0.026, 0.03, (0, -0.018, 0.034), (0, 1, 0)),
            _cylinder(0.028, 0.006, (0, -0.007, 0.034), (0, 1, 0))]
    glass = [_cylinder(0.02, 0.006, (0, -0.0365, 0.034), (0, 1, 0)),
             _box((0.016, 0.004, 0.008), (0, 0.001, 0.081))]
    button = [_cylinder(0.006, 0.006, (0.045, 0.018, 0.071), sections=12),
              _cylinder(0.009, 0.004, (-0.038, 0.018, 0.07), sections=16)]
    parts = _v("body", *body) + _v("lens", *lens) + _v("glass", *glass) + _v("button", *button)
    prims = [_p("box", (0.065, 0.022, 0.034), (0, 0.018, 0.034)),
             _p("box", (0.021, 0.017, 0.011), (0, 0.02, 0.079)),
             _p_between("cylinder", (0, -0.004, 0.034), (0, -0.04, 0.034), 0.027)]
    return parts, prims


@_builder("black_soy_sauce_bottle")
def _soy_sauce() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0), (0.026, 0), (0.029, 0.004), (0.0295, 0.02), (0.0295, 0.055),
                   (0.027, 0.08), (0.019, 0.1), (0.014, 0.11), (0.013, 0.118), (0, 0.118)])
    cap = _lathe([(0, 0.115), (0.017, 0.115), (0.018, 0.12), (0.018, 0.13), (0.013, 0.137),
                  (0.007, 0.14), (0.005, 0.15), (0, 0.15)], sections=16)
    spout = _rod((0.004, 0, 0.138), (0.014, 0, 0.145), 0.0025, 8)
    label = _ring(0.028, 0.03, 0.022, 0.052)
    return _v("body", body) + _v("cap", cap, spout) + _v("label", label), []


@_builder("salt_container")
def _salt() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0), (0.032, 0), (0.034, 0.002), (0.034, 0.106), (0, 0.106)])
    label = _ring(0.033, 0.035, 0.03, 0.078)
    lid = _lathe([(0, 0.104), (0.035, 0.104), (0.035, 0.112), (0.03, 0.119), (0.018, 0.123),
                  (0, 0.124)])
    spout = _box((0.02, 0.012, 0.008), (0, -0.012, 0.124))
    return _v("body", body) + _v("label", label) + _v("lid", lid, spout), []


def _arc(radius: float, half_angle: float, count: int) -> np.ndarray:
    """Points of a circular arc in the x-y plane, bulging towards -y, centred on x = 0."""
    a = np.linspace(-half_angle, half_angle, count)
    return np.stack([radius * np.sin(a), radius * (1 - np.cos(a)), np.zeros(count)], axis=1)


@_builder("banana")
def _banana() -> tuple[Parts, Prims]:
    """Lying on a flattened belly that runs the whole length, so it cannot tip onto its side."""
    count, r_max, flat = 15, 0.024, 0.003
    t = np.linspace(-1, 1, count)
    radii = r_max * np.sqrt(1 - 0.75 * t**6)
    centre = _arc(0.15, 0.6, count)
    centre[:, 2] = radii - flat
    peel = _tube(centre, radii, sides=8)
    vertices = np.array(peel.vertices)
    vertices[:, 2] = np.maximum(vertices[:, 2], 0.0)
    peel = _solid(vertices, np.asarray(peel.faces))
    ends = centre[[0, -1]]
    out_dir = ends - centre[[1, -2]]
    out_dir[:, 2] = 0.0
    out_dir /= np.linalg.norm(out_dir, axis=1, keepdims=True)
    stem = _rod(ends[1], ends[1] + out_dir[1] * 0.012, 0.0045, 8)
    tip = _sphere(0.0055, ends[0] + out_dir[0] * 0.001, 4, 8)
    return _v("peel", peel) + _v("tips", stem, tip), []


@_builder("book")
def _book() -> tuple[Parts, Prims]:
    covers = [_box((0.15, 0.003, 0.22), (0, y, 0.11)) for y in (-0.0185, 0.0185)]
    pages = _box((0.144, 0.034, 0.214), (0.0, 0, 0.11))
    spine = [_box((0.004, 0.04, 0.22), (-0.073, 0, 0.11)),
             _box((0.09, 0.0006, 0.012), (0.005, -0.0203, 0.172)),
             _box((0.06, 0.0006, 0.006), (0.005, -0.0203, 0.152))]
    return _v("cover", *covers) + _v("pages", pages) + _v("spine", *spine), []


@_builder("vase")
def _vase() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0), (0.032, 0), (0.035, 0.004), (0.044, 0.03), (0.049, 0.06),
                   (0.05, 0.085), (0.046, 0.115), (0.036, 0.145), (0.026, 0.17), (0.022, 0.185),
                   (0.023, 0.2), (0, 0.2)])
    rim = _lathe([(0.019, 0.198), (0.024, 0.198), (0.032, 0.214), (0.032, 0.22), (0.029, 0.22),
                  (0.019, 0.205), (0.019, 0.198)])
    band = _lathe([(0.048, 0.055), (0.0502, 0.06), (0.0507, 0.085), (0.0489, 0.1),
                   (0.0469, 0.1), (0.0487, 0.085), (0.0482, 0.06), (0.046, 0.055),
                   (0.048, 0.055)])
    return _v("body", body) + _v("rim", rim, band), []


def _leaf(angle: float, tilt: float, base_r: float, base_z: float, length: float,
          width: float) -> tuple[trimesh.Trimesh, np.ndarray]:
    """A flat leaf pointing outwards at compass ``angle``, raised ``tilt`` above horizontal."""
    rot = _rot("z", angle) @ _rot("y", -tilt)
    centre = np.array([base_r, 0, base_z]) @ _rot("z", angle).T + rot @ [length, 0, 0]
    return _ellipsoid((length, width, 0.0025), centre, rot, rings=4, segments=12), centre


@_builder("potted_plant")
def _potted_plant() -> tuple[Parts, Prims]:
    pot = _lathe([(0, 0), (0.042, 0), (0.053, 0.085), (0.0585, 0.086), (0.0585, 0.097),
                  (0.052, 0.097), (0.05, 0.09), (0, 0.09)])
    soil = _lathe([(0, 0.086), (0.0505, 0.086), (0.0505, 0.092), (0, 0.092)])
    leaves = [_rod((0, 0, 0.09), (0, 0, 0.17), 0.004, 8)]
    for k in range(8):
        leaves.append(_leaf(k * np.pi / 4, 0.42, 0.006, 0.115, 0.0325, 0.013)[0])
        leaves.append(_leaf((k + 0.5) * np.pi / 4, 0.95, 0.004, 0.14, 0.03, 0.012)[0])
    for k in range(3):
        leaves.append(_leaf(k * 2 * np.pi / 3 + 0.3, 1.35, 0.002, 0.165, 0.028, 0.01)[0])
    parts = _v("pot", pot) + _v("soil", soil) + _v("leaves", *leaves)
    prims = [_p("cylinder", (0.055, 0.0485), (0, 0, 0.0485)),
             _p("ellipsoid", (0.055, 0.055, 0.05), (0, 0, 0.155))]
    return parts, prims


@_builder("alarm_clock")
def _alarm_clock() -> tuple[Parts, Prims]:
    centre = (0.0, 0.0, 0.062)
    body = [_cylinder(0.045, 0.05, centre, (0, 1, 0), 28),
            _cylinder(0.006, 0.008, (0, 0.029, 0.062), (0, 1, 0), 12)]
    face = _cylinder(0.039, 0.002, (0, -0.0255, 0.062), (0, 1, 0), 28)
    hands = [_box((0.003, 0.001, 0.022), (0.006, -0.027, 0.07), _rot("y", -0.8)),
             _box((0.002, 0.001, 0.032), (-0.004, -0.027, 0.076), _rot("y", 0.3))]
    for k in range(12):
        a = k * np.pi / 6
        hands.append(_box((0.002, 0.001, 0.005), (0.033 * np.sin(a), -0.027,
                                                   0.062 + 0.033 * np.cos(a)), _rot("y", -a)))
    bells = [_rod((0, 0, 0.105), (0, 0, 0.124), 0.0025, 8), _sphere(0.004, (0, 0, 0.126), 4, 8)]
    prims = [_p_between("cylinder", (0, -0.025, 0.062), (0, 0.025, 0.062), 0.045)]
    for s in (-1, 1):
        bell_c = (s * 0.034, 0.0, 0.105)
        bells.append(_lathe([(0, -0.001), (0.021, -0.001), (0.02, 0.008), (0.014, 0.016),
                             (0.006, 0.02), (0, 0.021)], 16, bell_c, _rot("y", s * 0.5)))
        body.append(_rod((s * 0.028, 0, 0.025), (s * 0.036, 0, 0.006), 0.0035, 8))
        body.append(_tube([(s * 0.036, -0.018, 0.004), (s * 0.036, 0.018, 0.004)], 0.004, 8))
        prims.append(_p_between("capsule", (s * 0.036, -0.018, 0.004), (s * 0.036, 0.018, 0.004),
                                0.004))
        prims.append(_p("sphere", (0.018,), (s * 0.034, 0, 0.108)))
    parts = _v("body", *body) + _v("face", face) + _v("hands", *hands) + _v("bells", *bells)
    return parts, prims


@_builder("lemon")
def _lemon() -> tuple[Parts, Prims]:
    z = np.linspace(-0.039, 0.039, 15)
    body = np.stack([0.03 * np.sqrt(1 - (z / 0.0405) ** 2), z], axis=1)
    tip = [(0, 0.045), (0.0035, 0.0445), (0.0065, 0.0425)]
    profile = [(r, -h) for r, h in tip] + [tuple(p) for p in body] + tip[::-1]
    peel = _lathe(profile, 20, (0, 0, 0.03), _rot("y", np.pi / 2))
    return _v("peel", peel), []


@_builder("desk_lamp")
def _desk_lamp() -> tuple[Parts, Prims]:
    base = [_cylinder(0.06, 0.018, (-0.02, 0, 0.009), sections=32),
            _cylinder(0.012, 0.012, (-0.03, 0, 0.024), sections=12),
            _sphere(0.009, (-0.012, 0, 0.2), 6, 8)]
    elbow, head = (-0.012, 0, 0.2), np.array([0.022, 0, 0.307])
    arm = [_rod((-0.03, 0, 0.024), elbow, 0.0055), _rod(elbow, head, 0.0055)]
    shade_rot = _rot("y", np.pi - 0.45)
    shade = _lathe([(0.006, 0.0), (0.014, 0.0), (0.04, 0.055), (0.038, 0.057),
                    (0.012, 0.004), (0.006, 0.004), (0.006, 0.0)], 24, head, shade_rot)
    cap = _sphere(0.013, head, 6, 12)
    bulb = _sphere(0.017, head + shade_rot @ [0, 0, 0.03], 6, 12)
    parts = (_v("base", *base, cap) + _v("arm", *arm) + _v("shade", shade)
             + _v("bulb", bulb))
    prims = [_p("cylinder", (0.06, 0.009), (-0.02, 0, 0.009)),
             _p_between("capsule", (-0.03, 0, 0.024), elbow, 0.0055),
             _p_between("capsule", elbow, head, 0.0055),
             _p_between("cylinder", head, head + shade_rot @ [0, 0, 0.055], 0.032)]
    return parts, prims


@_builder("pencil_cup")
def _pencil_cup() -> tuple[Parts, Prims]:
    outer, _ = _cup_profile(0.039, 0.04, 0.1, 0.003, 0.006)
    body = _lathe(outer, 16)
    pencils, erasers = [], []
    for k, (length, lean) in enumerate([(0.138, 0.1), (0.128, 0.14), (0.134, 0.08),
                                       (0.122, 0.13), (0.13, 0.11)]):
        a = 0.4 + k * 2 * np.pi / 5
        base = np.array([0.014 * np.cos(a), 0.014 * np.sin(a), 0.006])
        direction = np.array([np.sin(lean) * np.cos(a), np.sin(lean) * np.sin(a), np.cos(lean)])
        top = base + direction * length
        pencils.append(_rod(base, top, 0.0038, 6))
        erasers.append(_rod(top, top + direction * 0.008, 0.0036, 8))
    return _v("body", body) + _v("pencils", *pencils) + _v("tips", *erasers), []


@_builder("stapler")
def _stapler() -> tuple[Parts, Prims]:
    base = [_prism([(-0.075, 0), (0.075, 0), (0.075, 0.006), (0.07, 0.012), (-0.075, 0.012)],
                   0.04),
            _box((0.02, 0.03, 0.03), (-0.064, 0, 0.024))]
    top = _prism([(-0.074, 0.026), (-0.05, 0.022), (0.074, 0.02), (0.075, 0.03),
                  (0.064, 0.04), (-0.05, 0.06), (-0.07, 0.058)], 0.032)
    return _v("base", *base) + _v("top", top), []


@_builder("bowl")
def _bowl() -> tuple[Parts, Prims]:
    inner = [(0.066, 0.06), (0.062, 0.042), (0.054, 0.028), (0.042, 0.018), (0.026, 0.0115),
             (0.0, 0.01)]
    outside = _lathe([(0, 0.003), (0.028, 0.003), (0.028, 0), (0.033, 0), (0.034, 0.006),
                      (0.046, 0.012), (0.059, 0.025), (0.067, 0.04), (0.07, 0.058),
                      (0.069, 0.06), *inner], 32)
    inside = _shell(inner, 0.0004, sections=32)
    prims = [_p("cylinder", (0.034, 0.005), (0, 0, 0.005))]
    wall_lo, wall_hi = np.array([0.034, 0.012]), np.array([0.067, 0.059])
    along = (wall_hi - wall_lo) / np.linalg.norm(wall_hi - wall_lo)
    normal = np.array([-along[1], along[0]])
    mid = (wall_lo + wall_hi) / 2 - normal * 0.003
    half_len = np.linalg.norm(wall_hi - wall_lo) / 2
    for k in range(12):
        a = k * np.pi / 6
        radial, tangent = np.array([np.cos(a), np.sin(a), 0]), np.array([-np.sin(a), np.cos(a), 0])
        axis_z = along[0] * radial + [0, 0, along[1]]
        axis_x = np.cross(tangent, axis_z)  # the wall's normal, so the frame is right-handed
        rot = np.stack([axis_x, tangent, axis_z], axis=1)
        pos = mid[0] * radial + [0, 0, mid[1]]
        prims.append(_p("box", (0.003, 0.0165, half_len), pos, rot))
    return _v("outside", outside) + _v("inside", inside), prims


@_builder("teapot")
def _teapot() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0), (0.04, 0), (0.045, 0.004), (0.057, 0.02), (0.0645, 0.05),
                   (0.063, 0.075), (0.055, 0.095), (0.042, 0.108), (0.035, 0.11), (0, 0.11)], 28)
    pattern = _lathe([(0.0595, 0.03), (0.0612, 0.03), (0.0653, 0.05), (0.0644, 0.066),
                      (0.0627, 0.066), (0.0636, 0.05), (0.0595, 0.03)], 28)
    lid = _lathe([(0, 0.107), (0.037, 0.107), (0.035, 0.116), (0.026, 0.126), (0.012, 0.131),
                  (0.006, 0.133), (0.0075, 0.14), (0.01, 0.145), (0.007, 0.15), (0, 0.15)], 20)
    t = np.linspace(0, 1, 7)
    spout_pts = np.stack([0.05 + 0.045 * t, np.zeros_like(t), 0.035 + 0.07 * t**1.3], axis=1)
    spout = _tube(spout_pts, 0.013 - 0.0065 * t, 10)
    a = np.linspace(-np.pi / 2, np.pi / 2, 9)
    handle_pts = np.stack([-0.058 - 0.034 * np.cos(a), np.zeros_like(a), 0.063 + 0.03 * np.sin(a)],
                          axis=1)
    handle = _tube(handle_pts, 0.0065, 8)
    parts = _v("body", body, spout, handle) + _v("pattern", pattern) + _v("lid", lid)
    prims = [_p("cylinder", (0.06, 0.053), (0, 0, 0.053)),
             _p_between("capsule", (0, 0, 0.11), (0, 0, 0.14), 0.02),
             _p_between("capsule", spout_pts[1], spout_pts[-1], 0.008),
             _p("box", (0.007, 0.007, 0.022), (-0.092 + 0.007, 0, 0.063)),
             _p("box", (0.016, 0.0065, 0.0065), (-0.072, 0, 0.092)),
             _p("box", (0.016, 0.0065, 0.0065), (-0.072, 0, 0.034))]
    return parts, prims


@_builder("candle")
def _candle() -> tuple[Parts, Prims]:
    holder = _lathe([(0, 0), (0.025, 0), (0.025, 0.003), (0.022, 0.006), (0.011, 0.008),
                     (0.009, 0.012), (0.017, 0.015), (0.018, 0.026), (0.0165, 0.026), (0, 0.024)])
    wax = _lathe([(0, 0.022), (0.0145, 0.022), (0.0145, 0.127), (0.0125, 0.13), (0.004, 0.128),
                  (0, 0.128)], 20)
    wick = _tube([(0, 0, 0.127), (0, 0, 0.135), (0.0015, 0, 0.14)], 0.0011, 6)
    return _v("holder", holder) + _v("wax", wax) + _v("wick", wick), []


@_builder("pepper_mill")
def _pepper_mill() -> tuple[Parts, Prims]:
    wood = _lathe([(0, 0), (0.028, 0), (0.03, 0.006), (0.03, 0.018), (0, 0.018)])
    wood_top = _lathe([(0, 0.021), (0.028, 0.021), (0.025, 0.035), (0.02, 0.06), (0.018, 0.08),
                       (0.021, 0.1), (0.027, 0.12), (0.029, 0.13), (0.027, 0.145), (0.02, 0.157),
                       (0.014, 0.162), (0, 0.162)])
    ring = _lathe([(0, 0.017), (0.0295, 0.017), (0.0295, 0.022), (0, 0.022)])
    knob = _lathe([(0, 0.16), (0.008, 0.16), (0.006, 0.165), (0.0085, 0.172), (0.006, 0.178),
                   (0, 0.18)], 12)
    return _v("wood", wood, wood_top) + _v("knob", ring, knob), []


@_builder("flashlight")
def _flashlight() -> tuple[Parts, Prims]:
    radius = 0.0225
    lay = (-0.08, 0.0, radius)
    lay_rot = _rot("y", np.pi / 2)
    body = _lathe([(0, 0), (0.016, 0), (0.018, 0.003), (0.018, 0.02), (0.0185, 0.022),
                   (0.0185, 0.03), (0.018, 0.032), (0.018, 0.102), (0, 0.102)], 20, lay, lay_rot)
    head = _lathe([(0, 0.1), (0.0185, 0.1), (0.019, 0.11), (0.0225, 0.135), (0.0225, 0.16),
                   (0.019, 0.16), (0.019, 0.156), (0, 0.156)], 20, lay, lay_rot)
    lens = _lathe([(0, 0.155), (0.019, 0.155), (0.019, 0.158), (0, 0.158)], 20, lay, lay_rot)
    switch = _box((0.012, 0.007, 0.006), (-0.005, 0, radius + 0.0175))
    return _v("body", body) + _v("head", head) + _v("lens", lens) + _v("switch", switch), []


@_builder("toy_robot")
def _toy_robot() -> tuple[Parts, Prims]:
    body = [_box((0.06, 0.04, 0.055), (0, 0, 0.0775)),
            _box((0.03, 0.002, 0.02), (0, -0.021, 0.08))]
    head = [_box((0.046, 0.04, 0.04), (0, 0, 0.128)), _rod((0, 0, 0.105), (0, 0, 0.108), 0.008)]
    eyes = [_cylinder(0.005, 0.003, (x, -0.0205, 0.132), (0, 1, 0), 12) for x in (-0.011, 0.011)]
    eyes.append(_box((0.02, 0.002, 0.003), (0, -0.0205, 0.118)))
    limbs = [_rod((0, 0, 0.148), (0, 0, 0.154), 0.0015, 6), _sphere(0.004, (0, 0, 0.156), 4, 8)]
    prims = [_p("box", (0.03, 0.02, 0.0275), (0, 0, 0.0775)),
             _p("box", (0.023, 0.02, 0.022), (0, 0, 0.13))]
    for s in (-1, 1):
        limbs += [_box((0.024, 0.03, 0.05), (s * 0.016, 0, 0.025)),
                  _box((0.026, 0.06, 0.008), (s * 0.016, -0.0, 0.004)),
                  _box((0.015, 0.022, 0.045), (s * 0.0425, 0, 0.077)),
                  _box((0.012, 0.016, 0.01), (s * 0.0425, -0.002, 0.05))]
        prims += [_p("box", (0.012, 0.015, 0.025), (s * 0.016, 0, 0.025)),
                  _p("box", (0.013, 0.03, 0.004), (s * 0.016, 0, 0.004)),
                  _p("box", (0.0075, 0.011, 0.0225), (s * 0.0425, 0, 0.077))]
    parts = _v("body", *body) + _v("head", *head) + _v("eyes", *eyes) + _v("limbs", *limbs)
    return parts, prims


@_builder("tissue_box")
def _tissue_box() -> tuple[Parts, Prims]:
    box = _box((0.24, 0.12, 0.075), (0, 0, 0.0375))
    slot = _box((0.13, 0.034, 0.0012), (0, 0, 0.0756))
    tissue = [_prism([(-0.012, 0.074), (0.012, 0.074), (0.004, 0.09), (-0.005, 0.089)],
                     0.07, "yz"),
              _prism([(-0.01, 0.074), (0.01, 0.074), (0.006, 0.086), (-0.004, 0.087)],
                     0.03, "yz", 0.04)]
    return _v("box", box) + _v("slot", slot) + _v("tissue", *tissue), []


# ---- targets ----------------------------------------------------------------


@_builder("plastic_bottle")
def _plastic_bottle() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0.0), (0.025, 0.0), (0.031, 0.003), (0.034, 0.008), (0.034, 0.03),
                   (0.0325, 0.034), (0.034, 0.038), (0.034, 0.13), (0.0325, 0.134),
                   (0.034, 0.138), (0.034, 0.145), (0.03, 0.16), (0.022, 0.172),
                   (0.0145, 0.18), (0.0135, 0.184), (0, 0.184)])
    collar = _ring(0.013, 0.0175, 0.179, 0.181, 16)
    water = _lathe([(0, 0.004), (0.0315, 0.004), (0.0315, 0.14), (0, 0.14)])
    label = _ring(0.0332, 0.035, 0.062, 0.112)
    cap = _lathe([(0, 0.183), (0.0155, 0.183), (0.0155, 0.208), (0.014, 0.21), (0, 0.21)], 20)
    return (_v("body", body, collar) + _v("water", water) + _v("label", label)
            + _v("cap", cap)), []


_RUBIK_FACES = {(0, 0, 1): "white", (0, 0, -1): "yellow", (0, -1, 0): "green",
                (0, 1, 0): "blue", (1, 0, 0): "red", (-1, 0, 0): "orange"}


@_builder("rubiks_cube")
def _rubiks_cube() -> tuple[Parts, Prims]:
    edge, cubie, sticker, lift = 0.0555, 0.0185, 0.0158, 0.00075
    half = edge / 2
    parts = _v("body", _box((edge,) * 3, (0, 0, half)))
    for normal, colour in _RUBIK_FACES.items():
        n = np.array(normal, float)
        u, v = [np.roll(n, 1), np.roll(n, 2)]
        stickers = []
        for i in (-1, 0, 1):
            for j in (-1, 0, 1):
                pos = n * (half + lift / 2) + u * i * cubie + v * j * cubie + (0, 0, half)
                ext = np.where(n != 0, lift, sticker)
                stickers.append(_box(ext, pos))
        parts += _v(colour, trimesh.util.concatenate(stickers))
    return parts, []


@_builder("blue_cigarette_box")
def _cigarette_box() -> tuple[Parts, Prims]:
    box = _box((0.056, 0.024, 0.066), (0, 0, 0.033))
    lid = _box((0.0562, 0.0242, 0.022), (0, 0, 0.077))
    band = [_box((0.0564, 0.0244, 0.012), (0, 0, 0.038)),
            _box((0.03, 0.0246, 0.006), (0, 0, 0.078))]
    return _v("box", box) + _v("lid", lid) + _v("band", *band), []


@_builder("hourglass")
def _hourglass() -> tuple[Parts, Prims]:
    plate = [(0, 0), (0.033, 0), (0.035, 0.002), (0.035, 0.01), (0.033, 0.012), (0, 0.012)]
    frame = [_lathe(plate, 24), _lathe([(r, 0.15 - z) for r, z in plate[::-1]], 24)]
    glass = _lathe([(0, 0.012), (0.008, 0.012), (0.02, 0.02), (0.025, 0.035), (0.024, 0.05),
                    (0.016, 0.064), (0.004, 0.075), (0.016, 0.086), (0.024, 0.1),
                    (0.025, 0.115), (0.02, 0.13), (0.008, 0.138), (0, 0.138)], 20)
    sand = [_lathe([(0, 0.013), (0.0075, 0.013), (0.019, 0.02), (0.0235, 0.032), (0.012, 0.042),
                    (0, 0.047)], 20),
            _lathe([(0, 0.076), (0.004, 0.076), (0.0155, 0.086), (0.021, 0.095), (0, 0.097)], 20),
            _rod((0, 0, 0.047), (0, 0, 0.076), 0.0007, 6)]
    prims = [_p("cylinder", (0.035, 0.006), (0, 0, 0.006)),
             _p("cylinder", (0.035, 0.006), (0, 0, 0.144)),
             _p("sphere", (0.024,), (0, 0, 0.042)), _p("sphere", (0.024,), (0, 0, 0.108))]
    for k in range(3):
        a = np.pi / 2 + k * 2 * np.pi / 3
        xy = (0.029 * np.cos(a), 0.029 * np.sin(a))
        frame.append(_rod((*xy, 0.012), (*xy, 0.138), 0.0035, 8))
        prims.append(_p_between("cylinder", (*xy, 0.012), (*xy, 0.138), 0.0035))
    return _v("frame", *frame) + _v("glass", glass) + _v("sand", *sand), prims


@_builder("soda_can")
def _soda_can() -> tuple[Parts, Prims]:
    bottom = _lathe([(0, 0.005), (0.022, 0.0015), (0.024, 0), (0.027, 0), (0.033, 0.008),
                     (0.033, 0.01), (0, 0.01)])
    body = _lathe([(0, 0.01), (0.033, 0.01), (0.033, 0.106), (0, 0.106)])
    top = _lathe([(0, 0.106), (0.033, 0.106), (0.03, 0.113), (0.0265, 0.118), (0.0272, 0.122),
                  (0.0258, 0.122), (0.025, 0.118), (0, 0.118)])
    tab = _box((0.016, 0.008, 0.001), (0, -0.008, 0.1185))
    band = [_ring(0.0325, 0.0334, 0.055, 0.068), _ring(0.0325, 0.0334, 0.072, 0.075)]
    return _v("body", body) + _v("top", bottom, top, tab) + _v("band", *band), []


def _tennis_seam(radius: float, count: int = 48) -> np.ndarray:
    """The classic tennis-ball seam curve, projected onto a sphere."""
    t = 2 * np.pi * np.arange(count) / count
    a, b = 0.75, 0.25
    curve = np.stack([a * np.cos(t) + b * np.cos(3 * t), a * np.sin(t) - b * np.sin(3 * t),
                      2 * np.sqrt(a * b) * np.sin(2 * t)], axis=1)
    return radius * curve / np.linalg.norm(curve, axis=1, keepdims=True)


@_builder("tennis_ball")
def _tennis_ball() -> tuple[Parts, Prims]:
    radius = 0.033
    centre = np.array([0.0, 0.0, 0.0335])
    felt = _ellipsoid((radius,) * 3, centre, rings=14, segments=24)
    seam = _tube(_tennis_seam(radius) + centre, 0.0011, 6, closed=True)
    return _v("felt", felt) + _v("seam", seam), []


@_builder("coffee_mug")
def _coffee_mug() -> tuple[Parts, Prims]:
    outer, inner = _cup_profile(0.0425, 0.0425, 0.1, 0.004, 0.008)
    body = _lathe(outer, 28)
    inside = _shell(inner, 0.0004, sections=28)
    a = np.linspace(-1.75, 1.75, 11)
    pts = np.stack([0.05 + 0.021 * np.cos(a), np.zeros_like(a), 0.052 + 0.03 * np.sin(a)], axis=1)
    pts[[0, -1], 0] = 0.04
    handle = _tube(pts, 0.0065, 10)
    parts = _v("body", body) + _v("inside", inside) + _v("handle", handle)
    prims = [_p("cylinder", (0.0425, 0.05), (0, 0, 0.05)),
             _p("box", (0.0065, 0.0065, 0.022), (0.0645, 0, 0.052)),
             _p("box", (0.011, 0.0065, 0.0065), (0.053, 0, 0.081)),
             _p("box", (0.011, 0.0065, 0.0065), (0.053, 0, 0.023))]
    return parts, prims


@_builder("milk_carton")
def _milk_carton() -> tuple[Parts, Prims]:
    carton = [_box((0.07, 0.07, 0.15), (0, 0, 0.075)),
              _prism([(-0.035, 0.15), (0.035, 0.15), (0.0, 0.18)], 0.07, "yz"),
              _box((0.07, 0.005, 0.012), (0, 0, 0.184))]
    label = [_box((0.0706, 0.0706, 0.06), (0, 0, 0.075)),
             _prism([(-0.03, 0.152), (0.03, 0.152), (0.0, 0.174)], 0.0706, "yz")]
    normal = np.array([0.0, -0.035, 0.03])
    normal /= np.linalg.norm(normal)
    cap = _cylinder(0.011, 0.008, np.array([0.0, -0.016, 0.15 + 0.03 * 19 / 35]) + normal * 0.004,
                    normal, 16)
    return _v("carton", *carton) + _v("label", *label) + _v("cap", cap), []


@_builder("orange")
def _orange() -> tuple[Parts, Prims]:
    peel = _ellipsoid((0.0375, 0.0375, 0.035), (0, 0, 0.035), rings=12, segments=24)
    stem = [_cylinder(0.006, 0.002, (0, 0, 0.0705), sections=8),
            _cylinder(0.002, 0.002, (0, 0, 0.072), sections=6)]
    return _v("peel", peel) + _v("stem", *stem), []


@_builder("tv_remote")
def _tv_remote() -> tuple[Parts, Prims]:
    body = _prism([(-0.022, 0), (0.022, 0), (0.025, 0.004), (0.025, 0.016), (0.02, 0.021),
                   (-0.02, 0.021), (-0.025, 0.016), (-0.025, 0.004)], 0.17)
    buttons = [_cylinder(0.0042, 0.004, (x, y, 0.022), sections=12)
               for x in (-0.012, 0.0, 0.012) for y in (-0.06, -0.045, -0.03, -0.015)]
    buttons.append(_cylinder(0.011, 0.003, (0, 0.02, 0.0215), sections=20))
    buttons += [_box((0.007, 0.022, 0.004), (x, -0.0, 0.022)) for x in (-0.017, 0.017)]
    power = _cylinder(0.005, 0.006, (0.012, 0.065, 0.022), sections=12)
    return _v("body", body) + _v("buttons", *buttons) + _v("power", power), []


@_builder("juice_box")
def _juice_box() -> tuple[Parts, Prims]:
    carton = [_box((0.06, 0.04, 0.086), (0, 0, 0.043)),
              _box((0.06, 0.004, 0.004), (0, 0, 0.087))]
    label = [_box((0.046, 0.0406, 0.05), (0, 0, 0.038)),
             _ellipsoid((0.012, 0.0006, 0.012), (0.008, -0.0205, 0.045), rings=4, segments=12)]
    straw = [_rod((0.016, 0.008, 0.08), (0.021, 0.01, 0.1), 0.0025, 8),
             _rod((0.027, -0.002, 0.01), (0.027, -0.002, 0.075), 0.0022, 6)]
    straw[1] = _placed(straw[1], (0, 0.0225, 0))
    return _v("carton", *carton) + _v("label", *label) + _v("straw", *straw), []


def _letter_a(normal: Vec, centre: Vec, up: Vec, size: float, lift: float) -> list[trimesh.Trimesh]:
    """A raised letter "A" (two slanted strokes and a bar) on a face with ``normal``."""
    n, u = np.asarray(normal, float), np.asarray(up, float)
    right = np.cross(u, n)
    frame = np.stack([right, u, n], axis=1)
    c = np.asarray(centre, float) + n * lift / 2
    strokes = []
    for side in (-1, 1):
        tilt = _rot("z", side * 0.36)
        strokes.append(_box((0.006, size, lift), c + frame @ [side * size * 0.18, 0, 0],
                            frame @ tilt))
    strokes.append(_box((size * 0.4, 0.005, lift), c + frame @ [0, -size * 0.12, 0], frame))
    return strokes


@_builder("toy_block")
def _toy_block() -> tuple[Parts, Prims]:
    edge, lift = 0.058, 0.001
    half = edge / 2
    centre = np.array([0, 0, 0.03])
    wood = _box((edge,) * 3, centre)
    letters = []
    for normal in [(0, -1, 0), (1, 0, 0), (0, 1, 0), (-1, 0, 0)]:
        letters += _letter_a(normal, centre + np.array(normal) * half, (0, 0, 1), 0.036, lift)
    letters += _letter_a((0, 0, 1), centre + [0, 0, half], (0, 1, 0), 0.036, lift)
    return _v("wood", wood) + _v("letter", *letters), []


@_builder("rubber_duck")
def _rubber_duck() -> tuple[Parts, Prims]:
    body = _ellipsoid((0.037, 0.033, 0.032), (-0.011, 0, 0.03), rings=10, segments=16)
    vertices = np.array(body.vertices)
    vertices[:, 2] = np.maximum(vertices[:, 2], 0.0)
    body = _solid(vertices, np.asarray(body.faces))
    head_c = np.array([0.016, 0.0, 0.066])
    head = _ellipsoid((0.024, 0.023, 0.024), head_c, rings=10, segments=16)
    tail = _ellipsoid((0.013, 0.015, 0.008), (-0.04, 0, 0.045), _rot("y", 0.6))
    wings = [_ellipsoid((0.022, 0.006, 0.013), (-0.012, s * 0.034, 0.036), _rot("y", 0.3))
             for s in (-1, 1)]
    beak = _ellipsoid((0.011, 0.011, 0.005), (0.036, 0, 0.06), rings=6)
    eyes = []
    for s in (-1, 1):
        d = np.array([0.012, s * 0.013, 0.009])
        eyes.append(_sphere(0.0035, head_c + 0.0225 * d / np.linalg.norm(d), 4, 8))
    parts = _v("body", body, head, tail, *wings) + _v("beak", beak) + _v("eyes", *eyes)
    prims = [_p("ellipsoid", (0.035, 0.032, 0.03), (-0.011, 0, 0.03)),
             _p("box", (0.014, 0.012, 0.002), (-0.011, 0, 0.002)),
             _p("sphere", (0.023,), head_c)]
    return parts, prims


@_builder("spray_can")
def _spray_can() -> tuple[Parts, Prims]:
    body = _lathe([(0, 0.002), (0.024, 0.0), (0.0275, 0.004), (0.0275, 0.138), (0.025, 0.146),
                   (0.018, 0.152), (0.012, 0.154), (0, 0.154)])
    cap = _lathe([(0, 0.15), (0.02, 0.15), (0.02, 0.181), (0.018, 0.185), (0, 0.185)], 20)
    nozzle = [_box((0.01, 0.008, 0.005), (0, -0.004, 0.1875)),
              _cylinder(0.0015, 0.002, (0, -0.0085, 0.1885), (0, 1, 0), 6)]
    return _v("body", body) + _v("cap", cap) + _v("nozzle", *nozzle), []
