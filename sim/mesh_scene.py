"""Any mesh file as a scene: ``load_scene("flat.glb")``.

What is found automatically (docs/scenes.md has the details and the sidecar schema):

- **Up axis.** The sidecar's ``"up"`` wins; else a glTF file (.glb/.gltf) is Y up, as its
  specification says (its scene extras may declare ``"up": "z"`` instead), and is turned to Z
  up, unless Z up finds the larger floor (a Z-up mesh written unturned, as trimesh does):
  then it is read Z up, with a warning; for an .obj/.ply/.stl/.off file both Z up and Y up are tried and the one with the larger
  floor wins.
- **Units.** A flat is metres across; horizontal extents over 100 or under 0.5 are refused with
  the scale that would fix them (the sidecar's ``"scale"`` applies one).
- **Floor.** The level (1 cm bins) holding the most upward-facing area (normal z > 0.95), which
  must lie at the bottom of the mesh; the mesh is shifted so that it is at z = 0. The free
  floor is its faces' outline minus the obstacle footprints between 0.02 and 1.9 m.
- **Placement surfaces.** Upward faces between 0.05 and 2.0 m, merged per level into polygons
  big enough for a target, with at least 0.22 m of headroom; one with something above it
  within 0.6 m is a cabinet interior, and a low cabinet below 0.6 m. Only the parts a body can
  come within 0.45 m of are kept (scene.reachable_surfaces).

A JSON sidecar (``flat.json`` beside ``flat.glb``) can override the up axis, scale, floor
polygon, rooms and surfaces. A mesh that cannot serve raises :class:`SceneError` saying why
and what to do.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import shapely
import trimesh
from shapely.geometry import Polygon

from egoseek.sim.dimensions import SCENE_RADIUS
from egoseek.sim.furniture import LOW_CABINET_TOP
from egoseek.sim.occupancy import FreeSpace
from egoseek.sim.scene import TARGET_MARGIN, Room, Scene, Surface, reachable_surfaces

SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")
UP_NORMAL = 0.95  # face normal z above this: facing up
SURFACE_Z = (0.05, 2.0)  # m: heights of placement surfaces
CABINET_ROOF = 0.6  # m: something this close above a surface makes it a cabinet interior
HEADROOM = 0.22  # m: a YCB object must fit above a surface


class SceneError(ValueError):
    """A mesh that cannot serve as a scene; the message says why and what to do."""


def load_scene(
    path: str | Path, sidecar: str | Path | None = None, clearance: float = SCENE_RADIUS
) -> Scene:
    """Load a mesh file (.glb, .gltf, .obj, .ply, .stl, .off) as a :class:`Scene`.

    ``sidecar`` names a JSON file; by default ``PATH.json`` beside the mesh is used if present.
    ``clearance``: the radius (m) its free floor and reachable surfaces are found for, a body's
    radius plus the safety margin (``sim.agent.SCENE_RADIUS`` for the abstract agent).
    """
    path = Path(path)
    side = _read_sidecar(path, sidecar)
    mesh, declared_up = _read_mesh(path)
    mesh.apply_scale(float(side.get("scale", 1.0)))
    up = side.get("up") or declared_up
    if up is None and path.suffix.lower() in (".glb", ".gltf"):
        mesh, floor_z, floor_faces = _orient_gltf(mesh, path)
    else:
        mesh, floor_z, floor_faces, _ = _orient(mesh, [up] if up else ["z", "y"], path)
    mesh.apply_translation([0, 0, -floor_z])
    mesh.metadata["up"] = "z"
    keep = np.ones(len(mesh.faces), bool)
    keep[floor_faces] = False
    obstacles = mesh.submesh([np.flatnonzero(keep)], append=True) if keep.any() else None

    if side.get("floor"):
        floor = Polygon(side["floor"])
    else:
        floor = _faces_outline(mesh, floor_faces)
    free = FreeSpace.from_obstacles(floor, [obstacles] if obstacles is not None else [])
    try:
        free.region(clearance)
    except ValueError as exc:
        raise SceneError(
            f"{path.name}: no free space for the body: {exc}. Check the floor ({floor.area:.1f} "
            "m2 found) and that furniture does not fill it; a sidecar 'floor' polygon can fix it"
        ) from exc

    if "surfaces" in side:
        surfaces = [Surface.from_json(s) for s in side["surfaces"]]
    else:
        surfaces = reachable_surfaces(find_surfaces(mesh), free, clearance)
    rooms = [Room.from_json(r) for r in side.get("rooms", [])] or [Room("floor", floor)]
    name = side.get("name") or path.stem
    parts = [obstacles] if obstacles is not None else []
    return Scene(name, side.get("seed"), mesh, parts, surfaces, free, rooms)


# ---------------------------------------------------------------------------- reading


def _read_sidecar(path: Path, sidecar: str | Path | None) -> dict:
    side_path = Path(sidecar) if sidecar else path.with_suffix(".json")
    if not side_path.is_file():
        if sidecar:
            raise SceneError(f"sidecar {side_path} does not exist")
        return {}
    try:
        data = json.loads(side_path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SceneError(f"sidecar {side_path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise SceneError(f"sidecar {side_path}: expected a JSON object, got {type(data).__name__}")
    if data.get("up") not in (None, "y", "z"):
        raise SceneError(f'sidecar {side_path}: \'up\' must be "y" or "z", not {data["up"]!r}')
    return data


def _read_mesh(path: Path) -> tuple[trimesh.Trimesh, str | None]:
    """The file flattened to one mesh, and the up axis its metadata declares (or None)."""
    if not path.is_file():
        raise SceneError(f"{path}: no such file")
    if path.suffix.lower() not in SUFFIXES:
        raise SceneError(f"{path.name}: unsupported format; use one of {', '.join(SUFFIXES)}")
    try:
        loaded = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many types for a bad file
        raise SceneError(f"{path.name}: cannot read it as a mesh ({exc})") from exc
    declared = None
    if isinstance(loaded, trimesh.Scene):
        declared = loaded.metadata.get("up")
        loaded = loaded.to_geometry() if loaded.geometry else None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise SceneError(f"{path.name}: the file holds no triangles (empty, or only points/lines)")
    mesh = trimesh.Trimesh(loaded.vertices, loaded.faces, process=True)
    return mesh, declared if declared in ("y", "z") else None


def _orient(
    mesh: trimesh.Trimesh, axes: list[str], path: Path
) -> tuple[trimesh.Trimesh, float, np.ndarray, str]:
    """The mesh turned Z up, its floor height, its floor faces and the up axis that won.

    Each of ``axes`` is tried and the one with the larger floor wins (a wall lying down is
    smaller than the floor it stood on); the first of them on a tie.
    """
    found, error = [], None
    for axis in axes:
        oriented = _to_z_up(mesh, axis)
        _check_units(oriented, path)
        try:
            floor_z, faces = _find_floor(oriented, path)
        except SceneError as exc:
            error = error or exc
            continue
        area = float(oriented.area_faces[faces].sum())
        found.append((area, -len(found), oriented, floor_z, faces, axis))
    if not found:
        raise error
    _, _, oriented, floor_z, faces, axis = max(found, key=lambda f: f[:2])
    return oriented, floor_z, faces, axis


def _orient_gltf(mesh: trimesh.Trimesh, path: Path) -> tuple[trimesh.Trimesh, float, np.ndarray]:
    """A glTF file without a declared up axis: Y up, as its specification says, unless Z up finds
    the larger floor, as for the other formats.

    Most Python tools (trimesh among them) write a Z-up mesh into a .glb unturned; read Y up, a
    wall of it would pass for the floor, or no floor would be found. Z up is then used, and one
    warning line says so.
    """
    oriented, floor_z, faces, axis = _orient(mesh, ["y", "z"], path)
    if axis == "z":
        warnings.warn(
            f"{path.name}: glTF is Y up, but Z up finds the floor; read as Z up "
            '(a sidecar "up": "y" or "z" decides)',
            stacklevel=3,
        )
    return oriented, floor_z, faces


def _to_z_up(mesh: trimesh.Trimesh, up: str) -> trimesh.Trimesh:
    out = mesh.copy()
    if up == "y":  # (x, y, z) -> (x, -z, y): +Y becomes +Z
        out.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return out


def _check_units(mesh: trimesh.Trimesh, path: Path) -> None:
    ext = mesh.extents
    span = float(max(ext[0], ext[1]))
    shown = " x ".join(f"{v:.3g}" for v in ext)
    if span > 100:
        scale, unit = (0.01, "centimetres") if span < 5000 else (0.001, "millimetres")
        raise SceneError(
            f"{path.name}: extents {shown} are too large for metres (probably {unit}); "
            f'rescale by {scale} (a sidecar with "scale": {scale} does it)'
        )
    if span < 0.5:
        raise SceneError(
            f"{path.name}: extents {shown} are too small for a room in metres (under 0.5 m "
            f'across); if it is in another unit, rescale it (a sidecar "scale" does it: '
            f"{1 / max(span, 1e-9):.3g} makes it 1 m across)"
        )


def _find_floor(mesh: trimesh.Trimesh, path: Path) -> tuple[float, np.ndarray]:
    """Height of the floor and the indices of its faces."""
    up = mesh.face_normals[:, 2] > UP_NORMAL
    if not up.any():
        raise SceneError(f"{path.name}: no floor found: no upward-facing faces (is Z up?)")
    z = mesh.triangles_center[:, 2]
    area = mesh.area_faces
    bins = np.round(z[up] / 0.01).astype(int)
    levels, inverse = np.unique(bins, return_inverse=True)
    level_area = np.bincount(inverse, weights=area[up])
    best = int(np.argmax(level_area))
    floor_z = levels[best] * 0.01
    zmin = float(mesh.bounds[0, 2])
    if level_area[best] < 1.0:
        raise SceneError(
            f"{path.name}: no floor found: the largest level area is {level_area[best]:.2f} m2 "
            "(at least 1 m2 of upward faces at one height is needed)"
        )
    if floor_z - zmin > 0.3:
        raise SceneError(
            f"{path.name}: no floor found at the bottom: the largest upward area is at "
            f"z = {floor_z:.2f} m, {floor_z - zmin:.2f} m above the lowest point (is Z up? "
            'a sidecar "up": "y" turns a Y-up mesh)'
        )
    faces = np.flatnonzero(up & (np.abs(z - floor_z) < 0.02))
    return float(floor_z), faces


def _faces_outline(mesh: trimesh.Trimesh, faces: np.ndarray) -> Polygon:
    """The largest polygon of the faces projected on XY (the floor)."""
    pieces = _faces_polygons(mesh, faces)
    if not pieces:
        raise SceneError("no floor found: the floor faces have no area")
    return max(pieces, key=lambda g: g.area)


# ---------------------------------------------------------------------------- surfaces


def find_surfaces(mesh: trimesh.Trimesh, margin: float = TARGET_MARGIN) -> list[Surface]:
    """Placement surfaces of a Z-up mesh with its floor at z = 0 (before the reach cut)."""
    up = mesh.face_normals[:, 2] > UP_NORMAL
    z = mesh.triangles_center[:, 2]
    candidate = up & (z >= SURFACE_Z[0]) & (z <= SURFACE_Z[1])
    if not candidate.any():
        return []
    bins = np.round(z / 0.02).astype(int)
    out: list[Surface] = []
    for level in np.unique(bins[candidate]):
        faces = np.flatnonzero(candidate & (bins == level))
        height = float(np.average(z[faces], weights=mesh.area_faces[faces]))
        for poly in _faces_polygons(mesh, faces):
            if poly.buffer(-margin).is_empty:
                continue
            roof = _roof_distance(mesh, poly, height)
            if roof is None or roof < HEADROOM:
                continue
            cabinet = roof <= CABINET_ROOF
            kind = "cabinet" if cabinet else _kind(height)
            low = cabinet and height < LOW_CABINET_TOP
            out.append(Surface(poly, height, kind, low, f"{kind} at {height:.2f} m"))
    return out


def _faces_polygons(mesh: trimesh.Trimesh, faces: np.ndarray) -> list[Polygon]:
    """Faces projected on XY, merged into polygons (triangles that touch join)."""
    tris = shapely.polygons(mesh.triangles[faces][:, :, :2])
    tris = tris[shapely.area(tris) > 1e-10]
    # One tiny grow-and-shrink closes float-sized cracks between neighbouring triangles.
    shape = shapely.union_all(tris).buffer(1e-4, join_style=2).buffer(-1e-4, join_style=2)
    geoms = [shape] if shape.geom_type == "Polygon" else list(getattr(shape, "geoms", []))
    return [g.simplify(0.005) for g in geoms if g.geom_type == "Polygon" and g.area > 0.005]


def _roof_distance(mesh: trimesh.Trimesh, poly: Polygon, z: float) -> float | None:
    """Median distance to the mesh straight above points of ``poly`` (inf when open above);
    None when the points sit under something closer than the headroom (a covered contact)."""
    inner = poly.buffer(-0.02)
    if inner.is_empty:
        return None
    rng = np.random.default_rng(0)
    pts = Surface(inner, z).sample(rng, 9)
    origins = pts + [0, 0, 0.005]
    dirs = np.tile([0.0, 0.0, 1.0], (len(origins), 1))
    locs, idx, _ = mesh.ray.intersects_location(origins, dirs, multiple_hits=False)
    dist = np.full(len(origins), np.inf)
    dist[idx] = locs[:, 2] - origins[idx, 2]
    return float(np.median(dist))


def _kind(z: float) -> str:
    if 0.6 <= z <= 0.8:
        return "table"
    if 0.8 < z <= 1.1:
        return "counter"
    if z > 1.1:
        return "shelf"
    return "furniture"
