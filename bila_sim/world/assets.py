"""Baked object assets: writing them (`bake`), loading them and adding them to an MjSpec.

`bila_sim.world.shapes` generates geometry; baking freezes it into small OBJ files plus
``manifest.json`` (colours, checksums, collision geoms, inertia, volumes), so
scenes load fast, the assets can be reviewed in a diff, and a stale or corrupt
bake is caught by checksum instead of silently changing the physics.

Run ``bila-sim assets`` (``make assets``) after changing the shapes or
the catalogue; baking twice gives byte-identical files.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from bila_sim.errors import AssetError
from bila_sim.world import shapes
from bila_sim.world.catalog import OBJECTS, ObjectType, get_object
from bila_sim.world.physics import (
    COLLISION_GROUP,
    CONTACT_SOLREF,
    ROLLING_FRICTION,
    TORSIONAL_FRICTION,
    VISUAL_GROUP,
)

ASSET_DIR = Path(__file__).resolve().parents[2] / "assets"
"""The repository's baked assets: ``manifest.json`` and ``meshes/*.obj``."""

MANIFEST = "manifest.json"
MESH_DIR = "meshes"
FORMAT_VERSION = 1
_REMEDY = "run `make assets` to rebuild them"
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


# ---- baking -----------------------------------------------------------------


def obj_bytes(mesh: trimesh.Trimesh) -> bytes:
    """A minimal, deterministic OBJ: ``v x y z`` lines (5 decimals) then 1-based ``f a b c``."""
    lines = [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in np.asarray(mesh.vertices)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(mesh.faces)]
    return ("\n".join(lines) + "\n").encode("ascii")


def parse_obj(data: bytes) -> trimesh.Trimesh:
    """Read back an OBJ written by `obj_bytes` (so volumes use the rounded vertices)."""
    vertices, faces = [], []
    for line in data.decode("ascii").splitlines():
        kind, *values = line.split()
        if kind == "v":
            vertices.append([float(v) for v in values])
        elif kind == "f":
            faces.append([int(v) - 1 for v in values])
    return trimesh.Trimesh(np.array(vertices), np.array(faces), process=False)


def _rounded(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` on the 1e-5 m grid the OBJ stores, without faces that rounding degenerated."""
    vertices = np.round(np.asarray(mesh.vertices), 5) + 0.0  # + 0.0 turns -0.0 into 0.0
    out = trimesh.Trimesh(vertices, np.asarray(mesh.faces), process=True)
    out.update_faces(out.nondegenerate_faces())
    out.remove_unreferenced_vertices()
    return out


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _num(x: float) -> float:
    """A float with 9 significant digits, so the manifest does not flicker in the last bit."""
    return float(f"{float(x):.9g}")


def _nums(values) -> list[float]:
    return [_num(v) for v in np.asarray(values, float).ravel()]


def _principal(inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal moments and their frame as a wxyz quaternion, reproducibly.

    Off-diagonal terms below 1e-6 of the trace are numerical noise of symmetric
    shapes; dropping them keeps an identity frame instead of an arbitrary one.
    """
    tensor = np.array(inertia, float)
    off = ~np.eye(3, dtype=bool)
    tensor[off & (np.abs(tensor) < 1e-6 * np.trace(tensor))] = 0.0
    if not np.any(tensor[off]):
        return np.diag(tensor).copy(), np.array([1.0, 0.0, 0.0, 0.0])
    moments, axes = np.linalg.eigh(tensor)
    axes *= np.sign(axes[np.argmax(np.abs(axes), axis=0), range(3)])
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, axes.ravel())
    return moments, -quat if quat[0] < 0 else quat


def mass_properties(meshes: list[trimesh.Trimesh], mass: float) -> tuple[float, Inertial]:
    """Volume and uniform-density inertial of the union of ``meshes``.

    Overlaps are counted twice: primitives barely overlap, and the error only
    moves mass towards the overlapping core.
    """
    volumes = np.array([m.volume for m in meshes])
    centres = np.array([m.center_mass for m in meshes])
    volume = float(volumes.sum())
    com = volumes @ centres / volume
    tensor = np.zeros((3, 3))
    for m, v, c in zip(meshes, volumes, centres, strict=True):
        d = c - com
        tensor += m.moment_inertia + v * (d.dot(d) * np.eye(3) - np.outer(d, d))
    moments, quat = _principal(tensor * mass / volume)
    inertial = Inertial(_num(mass), tuple(_nums(com)), tuple(_nums(moments)), tuple(_nums(quat)))
    return volume, inertial


def _bake_object(obj: ObjectType) -> tuple[dict, dict[str, bytes]]:
    """Manifest entry and mesh files (name -> bytes) of one object."""
    geometry = shapes.build(obj.name)
    files: dict[str, bytes] = {}
    visual, meshes = [], []
    for part in dict.fromkeys(p.part for p in geometry.visual):
        mesh = _rounded(trimesh.util.concatenate(
            [p.mesh for p in geometry.visual if p.part == part]))
        name = f"{obj.name}.{part}.obj"
        files[name] = obj_bytes(mesh)
        meshes.append(parse_obj(files[name]))
        visual.append({"file": name, "part": part, "rgba": list(obj.colors[part]),
                       "sha256": _sha256(files[name]), "triangles": len(mesh.faces)})
    if isinstance(geometry.collision, trimesh.Trimesh):
        name = f"{obj.name}.hull.obj"
        files[name] = obj_bytes(_rounded(geometry.collision))
        collision = [{"type": "mesh", "file": name, "sha256": _sha256(files[name])}]
        solids = [parse_obj(files[name])]
    else:
        collision = [{"type": p.type, "size": _nums(p.size), "pos": _nums(p.pos),
                      "quat": _nums(p.quat)} for p in geometry.collision]
        solids = [shapes.primitive_mesh(p) for p in geometry.collision]
    collision_volume, inertial = mass_properties(solids, obj.mass)
    visual_hull = trimesh.util.concatenate(meshes).convex_hull
    entry = {
        "name": obj.name, "kind": obj.role, "size": list(obj.size), "mass": obj.mass,
        "friction": obj.friction, "rolls": obj.rolls, "collision": obj.collision,
        "visual": visual, "collision_geoms": collision,
        "inertial": {"mass": inertial.mass, "com": list(inertial.com),
                     "inertia": list(inertial.inertia), "quat": list(inertial.quat)},
        "visual_volume": _num(sum(m.volume for m in meshes)),
        "visual_hull_volume": _num(visual_hull.volume),
        "collision_volume": _num(collision_volume),
    }
    return entry, files


def bake(out_dir: Path) -> tuple[int, int, int]:
    """Write every object's meshes and the manifest under ``out_dir``; remove stale meshes.

    Returns (objects, files, total bytes).
    """
    out_dir = Path(out_dir)
    mesh_dir = out_dir / MESH_DIR
    mesh_dir.mkdir(parents=True, exist_ok=True)
    objects, files = {}, {}
    for obj in OBJECTS:
        objects[obj.name], obj_files = _bake_object(obj)
        files.update(obj_files)
    for stale in sorted(mesh_dir.glob("*.obj")):
        if stale.name not in files:
            stale.unlink()
    for name, data in files.items():
        (mesh_dir / name).write_bytes(data)
    manifest = json.dumps({"format": FORMAT_VERSION, "objects": objects},
                          sort_keys=True, indent=1) + "\n"
    (out_dir / MANIFEST).write_text(manifest, encoding="ascii")
    total = sum(len(d) for d in files.values()) + len(manifest)
    return len(objects), len(files) + 1, total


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
    if _sha256(data) != sha256:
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

