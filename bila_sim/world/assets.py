"""Baked object assets: loading them, checking them and adding them to an MjSpec.

`bila_sim.world.bake` freezes the geometry of `bila_sim.world.shapes` into small OBJ files
plus ``manifest.json`` (colours, checksums, collision geoms, inertia, volumes), so scenes load
fast, the assets can be reviewed in a diff, and a stale or corrupt bake is caught by checksum
instead of silently changing the physics. Loading needs neither trimesh nor the shapes.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from bila_sim.errors import AssetError
from bila_sim.world.catalog import get_object
from bila_sim.world.layout import placed
from bila_sim.world.physics import (
    COLLISION_GROUP,
    CONTACT_SOLREF,
    ROLLING_FRICTION,
    TORSIONAL_FRICTION,
    VISUAL_GROUP,
)

ASSET_DIR = Path(__file__).resolve().parents[1] / "assets"
"""The package's baked assets, ``bila_sim/assets/``: ``manifest.json`` and ``meshes/*.obj`` (a wheel carries them)."""

MANIFEST = "manifest.json"
MESH_DIR = "meshes"
FORMAT_VERSION = 1
_REMEDY = "run `make assets` in a checkout to rebuild them, or reinstall the bila wheel"
_SPEC_ASSET_PREFIX = "bila_assets/"
_GEOM_TYPES = {
    "mesh": mujoco.mjtGeom.mjGEOM_MESH,
    "box": mujoco.mjtGeom.mjGEOM_BOX,
    "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
    "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE,
    "cylinder": mujoco.mjtGeom.mjGEOM_CYLINDER,
    "ellipsoid": mujoco.mjtGeom.mjGEOM_ELLIPSOID,
}


@dataclass(frozen=True)
class VisualMesh:
    """One coloured visual mesh file of an object."""

    file: str
    part: str
    rgba: tuple[float, float, float, float]
    sha256: str
    triangles: int


@dataclass(frozen=True)
class CollisionGeom:
    """A collision geom: a hull mesh (``file``) or a primitive (``size``, ``pos``, ``quat``)."""

    type: str
    size: tuple[float, ...] = ()
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    quat: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    file: str | None = None
    sha256: str | None = None


@dataclass(frozen=True)
class Inertial:
    """Mass, centre of mass, principal inertia and its frame (wxyz) in the object frame."""

    mass: float
    com: tuple[float, float, float]
    inertia: tuple[float, float, float]
    quat: tuple[float, float, float, float]


@dataclass(frozen=True)
class ObjectAsset:
    """Everything the manifest records about one object.

    Volumes (cubic metres) let anyone check the hull-vs-primitives choice:
    ``visual_volume`` sums the visual parts (inner parts such as a bottle's water
    count again), ``visual_hull_volume`` is their convex hull and
    ``collision_volume`` what the inertia's uniform density fills.
    """

    name: str
    kind: str
    size: tuple[float, float, float]
    mass: float
    friction: float
    rolls: bool
    collision: str
    visual: tuple[VisualMesh, ...]
    collision_geoms: tuple[CollisionGeom, ...]
    inertial: Inertial
    visual_volume: float
    visual_hull_volume: float
    collision_volume: float


# ---- loading ----------------------------------------------------------------


def _asset_from_entry(entry: dict) -> ObjectAsset:
    inertial = entry["inertial"]
    return ObjectAsset(
        name=entry["name"], kind=entry["kind"], size=tuple(entry["size"]), mass=entry["mass"],
        friction=entry["friction"], rolls=entry["rolls"], collision=entry["collision"],
        visual=tuple(VisualMesh(v["file"], v["part"], tuple(v["rgba"]), v["sha256"],
                                v["triangles"]) for v in entry["visual"]),
        collision_geoms=tuple(
            CollisionGeom(g["type"], tuple(g.get("size", ())), tuple(g.get("pos", (0, 0, 0))),
                          tuple(g.get("quat", (1, 0, 0, 0))), g.get("file"), g.get("sha256"))
            for g in entry["collision_geoms"]),
        inertial=Inertial(inertial["mass"], tuple(inertial["com"]), tuple(inertial["inertia"]),
                          tuple(inertial["quat"])),
        visual_volume=entry["visual_volume"], visual_hull_volume=entry["visual_hull_volume"],
        collision_volume=entry["collision_volume"],
    )


@cache
def load_manifest(asset_dir: Path = ASSET_DIR) -> dict[str, ObjectAsset]:
    """Every baked object by name (read once per process and asset folder)."""
    path = Path(asset_dir) / MANIFEST
    try:
        data = json.loads(path.read_text(encoding="ascii"))
        if data["format"] != FORMAT_VERSION:
            raise ValueError(f"format {data['format']}, expected {FORMAT_VERSION}")
        return {name: _asset_from_entry(e) for name, e in sorted(data["objects"].items())}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise AssetError(f"cannot read asset manifest {path} ({exc}); {_REMEDY}") from None


@cache
def mesh_bytes(file: str, sha256: str, asset_dir: Path = ASSET_DIR) -> bytes:
    """The bytes of baked mesh ``file``, checked against its manifest checksum once per process."""
    path = Path(asset_dir) / MESH_DIR / file
    try:
        data = path.read_bytes()
    except OSError:
        raise AssetError(f"missing asset mesh {path}; {_REMEDY}") from None
    if hashlib.sha256(data).hexdigest() != sha256:
        raise AssetError(f"asset mesh {path} does not match its manifest checksum; {_REMEDY}")
    return data


def object_asset(name: str, asset_dir: Path = ASSET_DIR) -> ObjectAsset:
    """The baked asset of catalogue object ``name``, with its mesh files verified."""
    get_object(name)  # UnknownNameError for names outside the catalogue
    asset = load_manifest(Path(asset_dir)).get(name)
    if asset is None:
        raise AssetError(f"object {name!r} is not in the baked assets; {_REMEDY}")
    for mesh in _mesh_files(asset):
        mesh_bytes(mesh.file, mesh.sha256, Path(asset_dir))
    return asset


def _mesh_files(asset: ObjectAsset) -> list[VisualMesh | CollisionGeom]:
    return [*asset.visual, *(g for g in asset.collision_geoms if g.file)]


@cache
def outline(name: str, asset_dir: Path = ASSET_DIR) -> np.ndarray:
    """The footprint of catalogue object ``name`` as a person sees it from above: the convex hull
    (K, 2; counter-clockwise, in its body frame, metres) of its visual meshes' vertices seen along
    its up axis. Its catalogue size is a rectangle around this, which a round teapot turned by
    45 degrees overfills by centimetres at the corners."""
    points = []
    for mesh in object_asset(name, asset_dir).visual:
        text = mesh_bytes(mesh.file, mesh.sha256, Path(asset_dir)).decode("ascii")
        points += [tuple(float(v) for v in line.split()[1:3]) for line in text.splitlines() if line.startswith("v ")]
    return _convex_hull(np.array(sorted(set(points))))


def outline_at(name: str, x: float, y: float, yaw: float) -> np.ndarray:
    """`outline` of ``name`` standing at (``x``, ``y``) turned by ``yaw`` (radians), in the world."""
    return placed(outline(name), x, y, yaw)


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Andrew's monotone chain over ``points`` sorted by (x, y): the hull's corners, counter-clockwise."""
    def half(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1])
                                     - (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out
    lower, upper = half(points), half(points[::-1])
    return np.array(lower[:-1] + upper[:-1])


# ---- MjSpec -----------------------------------------------------------------


def _add_mesh(spec: mujoco.MjSpec, mesh_name: str, file: str, sha256: str,
              asset_dir: Path) -> None:
    """Add a mesh fed from ``spec.assets``, so the model never reads the working directory."""
    key = _SPEC_ASSET_PREFIX + file
    if key not in spec.assets:
        spec.assets[key] = mesh_bytes(file, sha256, asset_dir)
    spec.add_mesh(name=mesh_name, file=key)


def attach_object(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, prefix: str,
                  asset_dir: Path = ASSET_DIR) -> None:
    """Give ``body`` the meshes, geoms and inertia of object ``name``.

    Visual geoms are massless and collide with nothing; collision geoms are
    hidden (group COLLISION_GROUP) and carry the contact parameters. Inertia is
    explicit, so the visual meshes never touch the physics. The caller creates
    the body and its joint; names are prefixed with ``prefix``.
    """
    asset_dir = Path(asset_dir)
    asset = object_asset(name, asset_dir)
    for i, vis in enumerate(asset.visual):
        mesh_name = f"{prefix}/mesh/{vis.part}"
        _add_mesh(spec, mesh_name, vis.file, vis.sha256, asset_dir)
        body.add_geom(name=f"{prefix}/visual/{i}", type=mujoco.mjtGeom.mjGEOM_MESH,
                      meshname=mesh_name, group=VISUAL_GROUP, contype=0, conaffinity=0,
                      density=0.0, mass=0.0, rgba=vis.rgba)
    friction = (asset.friction, TORSIONAL_FRICTION, ROLLING_FRICTION)
    for i, col in enumerate(asset.collision_geoms):
        geom = body.add_geom(name=f"{prefix}/collision/{i}", type=_GEOM_TYPES[col.type],
                             group=COLLISION_GROUP, contype=1, conaffinity=1,
                             friction=friction, condim=6 if asset.rolls else 3,
                             solref=CONTACT_SOLREF, rgba=(0.5, 0.5, 0.5, 0.0))
        if col.file:
            mesh_name = f"{prefix}/mesh/hull"
            _add_mesh(spec, mesh_name, col.file, col.sha256, asset_dir)
            geom.meshname = mesh_name
        else:
            geom.size = (*col.size, *([0.0] * (3 - len(col.size))))
            geom.pos = col.pos
            geom.quat = col.quat
    inertial = asset.inertial
    body.explicitinertial = True
    body.mass = inertial.mass
    body.ipos = inertial.com
    body.iquat = inertial.quat
    body.inertia = inertial.inertia

