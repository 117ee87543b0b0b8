"""Baking the object assets: the geometry of `bila_sim.world.shapes` into OBJ files and a manifest.

Run ``bila-sim assets`` (``make assets``) after changing the shapes or the catalogue. The bake
gives the same bytes on every machine and with any BLAS kernel or thread count: meshes on the
1e-5 m grid, every number of the manifest written by the rules of `bila_sim.world.canonical`
(docs/reproducibility.md). This is the only module that needs trimesh; `bila_sim.world.assets`
reads what it writes.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import trimesh

from bila_sim.files import write_bytes
from bila_sim.world import canonical, shapes
from bila_sim.world.assets import FORMAT_VERSION, MANIFEST, MESH_DIR, Inertial
from bila_sim.world.catalog import OBJECTS, ObjectType
from bila_sim.world.solids import primitive_mesh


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


def mass_properties(meshes: list[trimesh.Trimesh], mass: float) -> tuple[float, Inertial]:
    """Volume and uniform-density inertial of the union of ``meshes``, in `canonical` numbers.

    Overlaps are counted twice: primitives barely overlap, and the error only moves mass
    towards the overlapping core. Sums are `canonical.fixed_sum` (no BLAS ``dot``), so their bits
    do not depend on the machine.
    """
    volumes = np.array([m.volume for m in meshes])
    centres = np.array([m.center_mass for m in meshes])
    volume = float(canonical.fixed_sum(volumes))
    com = canonical.fixed_sum(volumes[:, None] * centres, axis=0) / volume
    tensor = np.zeros((3, 3))
    for m, v, c in zip(meshes, volumes, centres, strict=True):
        d = c - com
        tensor += m.moment_inertia + v * (canonical.fixed_sum(d * d) * np.eye(3) - d[:, None] * d[None, :])
    moments, frame = canonical.principal_frame(tensor * mass / volume)
    inertial = Inertial(canonical.stored(mass), tuple(canonical.stored_list(com)),
                        tuple(canonical.stored_list(moments)),
                        tuple(canonical.stored_list(canonical.rotation_quat(frame))))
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
                       "sha256": hashlib.sha256(files[name]).hexdigest(), "triangles": len(mesh.faces)})
    if isinstance(geometry.collision, trimesh.Trimesh):
        name = f"{obj.name}.hull.obj"
        files[name] = obj_bytes(_rounded(geometry.collision))
        collision = [{"type": "mesh", "file": name, "sha256": hashlib.sha256(files[name]).hexdigest()}]
        solids = [parse_obj(files[name])]
    else:
        collision = [{"type": p.type, "size": canonical.stored_list(p.size), "pos": canonical.stored_list(p.pos),
                      "quat": canonical.stored_list(p.quat)} for p in geometry.collision]
        solids = [primitive_mesh(p) for p in geometry.collision]
    collision_volume, inertial = mass_properties(solids, obj.mass)
    visual_hull = trimesh.util.concatenate(meshes).convex_hull
    entry = {
        "name": obj.name, "kind": obj.role, "size": list(obj.size), "mass": obj.mass,
        "friction": obj.friction, "rolls": obj.rolls, "collision": obj.collision,
        "visual": visual, "collision_geoms": collision,
        "inertial": {"mass": inertial.mass, "com": list(inertial.com),
                     "inertia": list(inertial.inertia), "quat": list(inertial.quat)},
        "visual_volume": canonical.stored(sum(m.volume for m in meshes)),
        "visual_hull_volume": canonical.stored(visual_hull.volume),
        "collision_volume": canonical.stored(collision_volume),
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
        write_bytes(mesh_dir / name, data)
    manifest = json.dumps({"format": FORMAT_VERSION, "objects": objects},
                          sort_keys=True, indent=1) + "\n"
    write_bytes(out_dir / MANIFEST, manifest.encode("ascii"))
    total = sum(len(d) for d in files.values()) + len(manifest)
    return len(objects), len(files) + 1, total
