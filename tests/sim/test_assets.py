"""Baked object assets: determinism, integrity, geometry and a drop test per object."""

import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

from bila_sim.errors import AssetError, UnknownNameError
from bila_sim.world import assets, bake, shapes
from bila_sim.world.catalog import OBJECTS, get_object
from bila_sim.world.physics import (
    COLLISION_GROUP,
    CONTACT_SOLREF,
    ROLLING_FRICTION,
    VISUAL_GROUP,
    collision_warnings,
    new_spec,
)

NAMES = [o.name for o in OBJECTS]
PRIMITIVE_NAMES = [o.name for o in OBJECTS if o.collision == "primitives"]
DROP_HEIGHT = 0.02
SETTLE_STEPS = 750  # 1.5 s at TIMESTEP = 0.002


@pytest.fixture(scope="module")
def fresh_bake(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("bake")
    bake.bake(out)
    return out


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_bake_is_deterministic_and_committed_assets_are_fresh(fresh_bake, tmp_path):
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "stale.obj").write_text("v 0 0 0\n")
    bake.bake(tmp_path)
    again = _tree(tmp_path)
    assert again == _tree(fresh_bake), "two bakes differ (or a stale mesh survived)"
    assert _tree(assets.ASSET_DIR) == again, "bila_sim/assets/ is stale: run `make assets`"


def test_every_catalogue_object_has_a_builder():
    assert sorted(shapes.object_names()) == sorted(NAMES)


def test_manifest_lists_every_object_with_valid_checksums():
    manifest = assets.load_manifest()
    assert sorted(manifest) == sorted(NAMES)
    for name in NAMES:
        asset = assets.object_asset(name)
        assert asset.mass == get_object(name).mass
        assert asset.inertial.mass == pytest.approx(asset.mass)


def test_assets_stay_small():
    total = sum(p.stat().st_size for p in assets.ASSET_DIR.rglob("*") if p.is_file())
    assert total < 4e6
    for asset in assets.load_manifest().values():
        assert sum(v.triangles for v in asset.visual) <= 2500, asset.name


def test_corrupt_or_missing_files_raise_asset_error(tmp_path):
    copy = tmp_path / "assets"
    shutil.copytree(assets.ASSET_DIR, copy)
    mesh = copy / "meshes" / "apple.body.obj"
    mesh.write_bytes(mesh.read_bytes().replace(b"v ", b"v 1", 1))
    with pytest.raises(AssetError, match="make assets"):
        assets.object_asset("apple", copy)
    (copy / "meshes" / "lemon.peel.obj").unlink()
    with pytest.raises(AssetError, match="make assets"):
        assets.attach_object(new_spec("t"), new_spec("t").worldbody.add_body(), "lemon", "x", copy)
    with pytest.raises(AssetError, match="make assets"):
        assets.load_manifest(tmp_path / "nowhere")


def test_unknown_object_is_a_name_error():
    with pytest.raises(UnknownNameError):
        assets.object_asset("unicorn")


@pytest.mark.parametrize("name", NAMES)
def test_visual_box_matches_catalogue(name):
    asset = assets.object_asset(name)
    colors = get_object(name).colors
    vertices = []
    for vis in asset.visual:
        assert vis.rgba == colors[vis.part]
        data = assets.mesh_bytes(vis.file, vis.sha256)
        vertices.append(np.asarray(bake.parse_obj(data).vertices))
    points = np.vstack(vertices)
    lo, hi = points.min(0), points.max(0)
    np.testing.assert_allclose(hi - lo, asset.size, atol=0.005)
    np.testing.assert_allclose([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]], 0, atol=1e-4)


@pytest.mark.parametrize("name", PRIMITIVE_NAMES)
def test_primitives_are_tighter_than_the_hull(name):
    asset = assets.object_asset(name)
    assert asset.collision_volume < 0.95 * asset.visual_hull_volume
    if name == "teddy_bear":
        assert asset.collision_volume < 0.6 * asset.visual_hull_volume


def _lowest_point(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> float:
    """Height of the lowest point of a collision geom in the world."""
    z, rot, size = data.geom_xpos[geom][2], data.geom_xmat[geom].reshape(3, 3), model.geom_size[geom]
    kind, up = model.geom_type[geom], rot[2]
    if kind == mujoco.mjtGeom.mjGEOM_MESH:
        mesh = model.geom_dataid[geom]
        start = model.mesh_vertadr[mesh]
        vertices = model.mesh_vert[start:start + model.mesh_vertnum[mesh]]
        return float(z + (vertices @ up).min())
    if kind == mujoco.mjtGeom.mjGEOM_SPHERE:
        return z - size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
        return z - abs(up[2]) * size[1] - size[0]
    if kind == mujoco.mjtGeom.mjGEOM_CYLINDER:
        return z - abs(up[2]) * size[1] - size[0] * np.sqrt(max(0.0, 1 - up[2] ** 2))
    if kind == mujoco.mjtGeom.mjGEOM_BOX:
        return z - np.abs(up) @ size
    return z - np.linalg.norm(up * size)  # ellipsoid


def _drop(name: str, spec: mujoco.MjSpec | None = None) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = new_spec(f"drop_{name}")
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=(1, 1, 0.01),
                            solref=CONTACT_SOLREF)
    yaw = 0.7
    body = spec.worldbody.add_body(name="object", pos=(0, 0, DROP_HEIGHT),
                                   quat=(np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)))
    body.add_freejoint()
    assets.attach_object(spec, body, name, "object")
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, SETTLE_STEPS)
    return model, data


@pytest.mark.parametrize("name", NAMES)
def test_object_drops_and_comes_to_rest(name):
    obj = get_object(name)
    model, data = _drop(name)
    assert collision_warnings(data) == []
    assert np.linalg.norm(data.qvel[:3]) < 0.01
    assert np.linalg.norm(data.qvel[3:6]) < 0.2
    assert data.ncon > 0
    body = model.body("object").id
    assert data.xmat[body][8] > np.cos(0.06), "tipped over instead of resting upright"
    assert min(c.dist for c in data.contact) > -0.002
    assert model.body_mass[body] == pytest.approx(obj.mass)
    collision = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body
                 and model.geom_group[g] == COLLISION_GROUP]
    lowest = min(_lowest_point(model, data, g) for g in collision)
    assert abs(lowest) < 0.002
    for g in collision:
        assert model.geom_condim[g] == (6 if obj.rolls else 3)
        assert model.geom_contype[g] == model.geom_conaffinity[g] == 1
        if obj.rolls:
            assert model.geom_friction[g][2] == pytest.approx(ROLLING_FRICTION)
    visual = [g for g in range(model.ngeom) if model.geom_bodyid[g] == body
              and model.geom_group[g] == VISUAL_GROUP]
    assert visual and all(model.geom_contype[g] == model.geom_conaffinity[g] == 0 for g in visual)


def test_two_instances_share_one_spec():
    spec = new_spec("pair")
    for prefix, x in (("a", -0.2), ("b", 0.2)):
        body = spec.worldbody.add_body(name=prefix, pos=(x, 0, 0.1))
        body.add_freejoint()
        assets.attach_object(spec, body, "teddy_bear", prefix)
    model = spec.compile()
    assert model.body("a").mass[0] == model.body("b").mass[0] == pytest.approx(0.25)
