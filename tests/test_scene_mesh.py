"""The any-mesh loader on meshes the tests build: a room with a table and a low open cabinet."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import shapely
import trimesh

from egoseek.scene_cli import export_scene
from egoseek.sim import load_scene, make_home
from egoseek.sim.mesh_scene import SceneError


def _box(x0, y0, z0, x1, y1, z1) -> trimesh.Trimesh:
    lo, hi = np.array([x0, y0, z0]), np.array([x1, y1, z1])
    return trimesh.creation.box(hi - lo, trimesh.transformations.translation_matrix((lo + hi) / 2))


def room_mesh() -> trimesh.Trimesh:
    """A 5 x 4 m room: floor, walls, a table (top at 0.75 m) and an open cabinet on the floor
    (interior floor at 0.08 m, roof at 0.48 m, open towards +y)."""
    parts = [_box(0, 0, -0.05, 5, 4, 0)]  # floor
    parts += [_box(-0.1, -0.1, 0, 5.1, 0, 2.5), _box(-0.1, 4, 0, 5.1, 4.1, 2.5)]
    parts += [_box(-0.1, 0, 0, 0, 4, 2.5), _box(5, 0, 0, 5.1, 4, 2.5)]
    parts += [_box(2.0, 1.5, 0.71, 3.2, 2.3, 0.75)]  # table top
    parts += [_box(x, y, 0, x + 0.05, y + 0.05, 0.71) for x in (2.05, 3.1) for y in (1.55, 2.2)]
    c = (1.0, 0.0)  # cabinet: x 1.0-1.8, y 0.0-0.4, against the wall at y = 0
    parts += [_box(c[0], 0, 0, c[0] + 0.8, 0.4, 0.08), _box(c[0], 0, 0.48, c[0] + 0.8, 0.4, 0.5)]
    parts += [_box(c[0], 0, 0.08, c[0] + 0.02, 0.4, 0.48)]
    parts += [_box(c[0] + 0.78, 0, 0.08, c[0] + 0.8, 0.4, 0.48)]
    return trimesh.util.concatenate(parts)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("mesh")
    mesh = room_mesh()
    out = {}
    for suffix in (".glb", ".obj", ".ply"):
        path = d / f"room{suffix}"
        if suffix == ".glb":  # a plain glTF file: Y up as the specification says
            y_up = mesh.copy()
            y_up.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
            trimesh.Scene(y_up).export(path)
        else:
            mesh.export(path)
        out[suffix] = path
    return out


@pytest.mark.parametrize("suffix", [".glb", ".obj", ".ply"])
def test_room_loads_with_floor_free_space_and_surfaces(files, suffix):
    scene = load_scene(files[suffix])
    lo, hi = scene.bounds
    assert lo[2] == pytest.approx(-0.05, abs=1e-4) and hi[2] == pytest.approx(2.5, abs=1e-4)
    assert scene.free_space.floor.area == pytest.approx(20.0, rel=0.01)
    assert scene.free_space.connected_components(0.27) == 1
    table = [s for s in scene.surfaces if abs(s.z - 0.75) < 0.01]
    assert table and table[0].kind == "table" and not table[0].low_cabinet
    inside = [s for s in scene.surfaces if abs(s.z - 0.08) < 0.01]
    assert inside and all(s.kind == "cabinet" and s.low_cabinet for s in inside)
    top = [s for s in scene.surfaces if abs(s.z - 0.5) < 0.01]
    assert top and not top[0].low_cabinet
    # the table blocks the body; the middle of the room does not
    assert not scene.free_space.is_free(np.array([[2.6, 1.9]]), 0.25)[0]
    assert scene.free_space.is_free(np.array([[4.0, 3.0]]), 0.25)[0]


def test_y_up_obj_is_turned_when_z_up_finds_no_floor(tmp_path):
    mesh = room_mesh()
    mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    path = tmp_path / "y_up.obj"
    mesh.export(path)
    scene = load_scene(path)
    assert scene.free_space.floor.area == pytest.approx(20.0, rel=0.01)
    assert scene.bounds[1, 2] == pytest.approx(2.5, abs=1e-4)


def test_z_up_glb_is_read_z_up_with_one_warning(tmp_path):
    """trimesh writes a Z-up mesh into a .glb unturned: read Y up, a wall would be the floor."""
    path = tmp_path / "room.glb"
    room_mesh().export(path)
    with pytest.warns(UserWarning, match="read as Z up") as caught:
        scene = load_scene(path)
    assert len(caught) == 1
    assert scene.free_space.floor.area == pytest.approx(20.0, rel=0.01)
    path.with_suffix(".json").write_text(json.dumps({"up": "y"}))  # the sidecar still wins
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        y_up = load_scene(path)
    assert y_up.free_space.floor.area < 15.0  # a wall taken for the floor, as the sidecar asked


def test_deep_surfaces_are_cut_to_what_the_body_can_reach(tmp_path):
    # A 2 x 2 m table in the middle of the room: only a band along its edges is within 0.45 m
    # of a place where the body (radius 0.27 m) can stand.
    parts = [_box(0, 0, -0.05, 6, 6, 0), _box(2, 2, 0.7, 4, 4, 0.74)]
    parts += [_box(x, y, 0, x + 0.05, y + 0.05, 0.7) for x in (2, 3.95) for y in (2, 3.95)]
    path = tmp_path / "deep.ply"
    trimesh.util.concatenate(parts).export(path)
    scene = load_scene(path)
    (table,) = [s for s in scene.surfaces if s.z > 0.7]
    # a band 0.45 - 0.27 = 0.18 m wide at most; the grid keeps 1-3 cm on the safe side
    band = (2.0 - np.sqrt(4.0 - table.area)) / 2
    assert 0.14 < band < 0.18
    assert not table.polygon.contains(shapely.Point(3.0, 3.0))
    # the ring survives the sidecar: the unreachable middle stays out
    path.with_suffix(".json").write_text(json.dumps(scene.sidecar()))
    (again,) = [s for s in load_scene(path).surfaces if s.z > 0.7]
    assert again.area == pytest.approx(table.area, rel=1e-3)


def test_sidecar_overrides_surfaces_rooms_and_floor(files, tmp_path):
    path = tmp_path / "room.obj"
    path.write_bytes(files[".obj"].read_bytes())
    side = {
        "floor": [[0, 0], [5, 0], [5, 3], [0, 3]],
        "rooms": [{"name": "studio", "polygon": [[0, 0], [5, 0], [5, 3], [0, 3]]}],
        "surfaces": [{"kind": "table", "z": 0.75, "polygon": [[2, 1.5], [2.3, 1.5], [2.3, 1.8]]}],
    }
    path.with_suffix(".json").write_text(json.dumps(side))
    scene = load_scene(path)
    assert [r.name for r in scene.rooms] == ["studio"]
    assert scene.free_space.floor.area == pytest.approx(15.0)
    assert len(scene.surfaces) == 1 and scene.surfaces[0].z == 0.75


def test_exported_home_reloads_with_the_same_surfaces(tmp_path):
    home = make_home(2)
    glb, side = export_scene(home, tmp_path / "home.glb")
    assert side.name == "home.json"
    again = load_scene(glb)
    assert [s.to_json() for s in again.surfaces] == [s.to_json() for s in home.surfaces]
    assert np.allclose(again.mesh.bounds, home.mesh.bounds, atol=1e-5)
    rng = np.random.default_rng(0)
    xy = home.free_space.sample_free(rng, 0.27, 2000)
    assert np.abs(again.free_space.clearance(xy) - home.free_space.clearance(xy)).max() < 0.03


def test_millimetres_are_refused_with_the_scale(tmp_path):
    mesh = room_mesh()
    mesh.apply_scale(1000)
    path = tmp_path / "mm.ply"
    mesh.export(path)
    with pytest.raises(SceneError, match=r"millimetres.*0\.001"):
        load_scene(path)
    path.with_suffix(".json").write_text(json.dumps({"scale": 0.001}))
    assert load_scene(path).free_space.floor.area == pytest.approx(20.0, rel=0.01)


def test_too_small_is_refused(tmp_path):
    mesh = room_mesh()
    mesh.apply_scale(0.05)
    path = tmp_path / "tiny.obj"
    mesh.export(path)
    with pytest.raises(SceneError, match="too small"):
        load_scene(path)


def test_no_floor_is_refused(tmp_path):
    path = tmp_path / "ball.obj"
    trimesh.creation.icosphere(subdivisions=3, radius=2.0).export(path)  # no flat level anywhere
    with pytest.raises(SceneError, match="no floor"):
        load_scene(path)


def test_no_free_space_is_refused(tmp_path):
    mesh = trimesh.util.concatenate([_box(0, 0, -0.05, 3, 3, 0), _box(0, 0, 0, 3, 3, 1.0)])
    path = tmp_path / "full.obj"
    mesh.export(path)
    with pytest.raises(SceneError, match="no free space"):
        load_scene(path)


@pytest.mark.parametrize(
    ("name", "content", "message"),
    [
        ("empty.obj", b"", "no triangles|cannot read"),
        ("junk.glb", b"not a gltf file", "cannot read"),
        ("room.fbx", b"x", "unsupported format"),
    ],
)
def test_unreadable_files_are_refused(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(SceneError, match=message):
        load_scene(path)


def test_missing_file_is_refused(tmp_path):
    with pytest.raises(SceneError, match="no such file"):
        load_scene(tmp_path / "nothing.glb")
