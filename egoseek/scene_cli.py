"""``egoseek scene show|export|info``: look at, export and describe scenes.

The drawing and the export live here too (``draw_top_view``, ``export_scene``) so the tests and
the docs use exactly what the command does.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from egoseek.sim.dimensions import SCENE_RADIUS

if TYPE_CHECKING:
    from egoseek.sim.scene import Scene

EPILOG_SHOW = """examples:
  egoseek scene show --seed 3 --out home.png
  egoseek scene show --scene my_flat.glb --out flat.png --radius 0.3
"""
EPILOG_EXPORT = """examples:
  egoseek scene export --seed 3 --out home.glb     # also writes home.json (the sidecar)
  egoseek scene export --seed 3 --out home.obj --no-sidecar
"""
EPILOG_INFO = """examples:
  egoseek scene info --seed 3
  egoseek scene info --scene home.glb --json
"""

EPILOG_BENCH = """examples:
  egoseek bench scene
  egoseek bench scene --json --seed 7
"""

EXPORT_SUFFIXES = (".glb", ".gltf", ".obj", ".ply", ".stl", ".off")

# Colours by surface kind (tab10), low cabinet interiors drawn hatched in red.
KIND_COLOURS = {
    "table": "#1f77b4",
    "counter": "#ff7f0e",
    "shelf": "#2ca02c",
    "cabinet": "#9467bd",
    "furniture": "#8c564b",
    "floor": "#7f7f7f",
}
ROOM_COLOURS = ["#fdf3e7", "#f1f7ec", "#eef3fa", "#f9f0f7", "#fafaea", "#eef9f7"]


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    """Add ``scene show|export|info`` to the ``egoseek`` command line."""
    scene = commands.add_parser(
        "scene",
        help="procedural homes and mesh scenes: picture, export, info",
        description="Look at, export and describe the scenes the search task runs in.",
    )
    verbs = scene.add_subparsers(dest="verb", metavar="VERB")
    scene.set_defaults(func=lambda args: scene.print_help() or 2)

    show = verbs.add_parser(
        "show",
        help="draw a top view (rooms, furniture, placement surfaces, free floor) to a PNG",
        epilog=EPILOG_SHOW,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _source_args(show)
    show.add_argument("--out", default="home.png", help="PNG to write (default home.png)")
    show.add_argument(
        "--radius",
        type=float,
        default=SCENE_RADIUS,
        help="clearance radius (m) for the free floor: the body's plus its safety margin",
    )
    show.add_argument("--dpi", type=int, default=110)
    show.set_defaults(func=_cmd_show)

    export = verbs.add_parser(
        "export",
        help="write the scene mesh (.glb/.obj/.ply; Z up, metres) and its JSON sidecar",
        epilog=EPILOG_EXPORT,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _source_args(export)
    export.add_argument("--out", default="home.glb", help="mesh file to write (default home.glb)")
    export.add_argument("--no-sidecar", action="store_true", help="do not write NAME.json")
    export.set_defaults(func=_cmd_export)

    info = verbs.add_parser(
        "info",
        help="rooms, surfaces, areas and triangle count",
        epilog=EPILOG_INFO,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _source_args(info)
    info.add_argument(
        "--radius",
        type=float,
        default=SCENE_RADIUS,
        help="clearance radius (m) for the free area: the body's plus its safety margin",
    )
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=_cmd_info)

    b_scene = bench.add_parser(
        "scene",
        help="scene building, clearance queries and shortest paths, against exact geometry",
        description=(
            "Times make_home, FreeSpace.clearance (grid lookup against shapely's exact "
            "distance to the same footprints, in the same run), geodesic_field and load_scene."
        ),
        epilog=EPILOG_BENCH,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    b_scene.add_argument("--seed", type=int, default=3, help="home to measure (default 3)")
    b_scene.add_argument("--points", type=int, default=20000, help="clearance batch size")
    b_scene.add_argument("--json", action="store_true", help="print JSON")
    b_scene.set_defaults(func=_cmd_bench, verb="bench")


def _source_args(p: argparse.ArgumentParser) -> None:
    src = p.add_mutually_exclusive_group()
    src.add_argument("--seed", type=int, default=None, help="procedural home seed (default 0)")
    src.add_argument("--scene", default=None, help="a mesh file (.glb, .gltf, .obj, .ply)")


def _load(args: argparse.Namespace) -> Scene:
    if args.scene:
        from egoseek.sim.mesh_scene import load_scene

        return load_scene(args.scene)
    from egoseek.sim.home import make_home

    return make_home(0 if args.seed is None else args.seed)


def _run(fn, args) -> int:
    """Run a handler; known failures become one line on stderr and exit code 2."""
    try:
        return fn(args)
    except (ValueError, FileNotFoundError, RuntimeError, OSError) as exc:
        print(f"egoseek scene {args.verb}: error: {exc}", file=sys.stderr)
        return 2


def _cmd_show(args: argparse.Namespace) -> int:
    def go(args):
        scene = _load(args)
        draw_top_view(scene, args.out, radius=args.radius, dpi=args.dpi)
        print(f"wrote {args.out}")
        return 0

    return _run(go, args)


def _cmd_export(args: argparse.Namespace) -> int:
    def go(args):
        if Path(args.out).suffix.lower() not in EXPORT_SUFFIXES:  # before the slow part
            raise ValueError(f"cannot export to {Path(args.out).name!r}: use .glb, .obj or .ply")
        scene = _load(args)
        written = export_scene(scene, args.out, sidecar=not args.no_sidecar)
        print("wrote " + ", ".join(str(p) for p in written))
        return 0

    return _run(go, args)


def _cmd_info(args: argparse.Namespace) -> int:
    def go(args):
        info = scene_info(_load(args), args.radius)
        if args.json:
            print(json.dumps(info, indent=2))
            return 0
        print(
            f"{info['name']}: {info['triangles']} triangles, seed {info['seed']} ({info['split']})"
        )
        print(
            f"  extent {info['extent_m'][0]:.2f} x {info['extent_m'][1]:.2f} m, "
            f"free floor {info['free_area_m2']:.1f} m2 for radius {args.radius} m"
        )
        for r in info["rooms"]:
            print(f"  room {r['name']:<10} {r['area_m2']:6.1f} m2")
        print(
            f"  {len(info['surfaces'])} placement surfaces, "
            f"{info['surface_area_m2']:.2f} m2 ({info['low_cabinet_area_m2']:.2f} m2 in low cabinets)"
        )
        for s in info["surfaces"]:
            low = " low cabinet" if s["low_cabinet"] else ""
            print(f"    {s['kind']:<9} z={s['z']:.2f} m {s['area_m2']:.3f} m2 {s['name']}{low}")
        return 0

    return _run(go, args)


def _cmd_bench(args: argparse.Namespace) -> int:
    def go(args):
        result = bench_scene(args.seed, args.points)
        if args.json:
            print(json.dumps(result, indent=2))
        else:
            width = max(len(k) for k in result)
            for key, value in result.items():
                print(f"{key:<{width}}  {value}")
        return 0

    return _run(go, args)


def bench_scene(seed: int = 3, points: int = 20000) -> dict:
    """Median timings (ms unless named otherwise) of the scene operations the task relies on."""
    import statistics
    import tempfile
    import time

    import numpy as np
    import shapely
    from shapely.ops import unary_union

    from egoseek.sim.home import make_home
    from egoseek.sim.mesh_scene import load_scene

    def median_ms(fn, repeat):
        times = []
        for _ in range(repeat):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        return statistics.median(times) * 1e3

    make_ms = median_ms(lambda: make_home(seed), 3)
    scene = make_home(seed)
    fs = scene.free_space
    rng = np.random.default_rng(0)
    lo, hi = scene.bounds[0, :2], scene.bounds[1, :2]
    xy = rng.uniform(lo, hi, size=(points, 2))
    grid_ms = median_ms(lambda: fs.clearance(xy), 20)
    one_us = median_ms(lambda: fs.clearance(xy[:1]), 200) * 1e3
    # Baseline: exact distance to the same footprints (boxes in the band) and the floor edge.
    shapes = [
        shapely.box(*o.bounds[0, :2], *o.bounds[1, :2])
        for o in scene.obstacles
        if o.bounds[0, 2] <= 1.9 and o.bounds[1, 2] >= 0.02
    ]
    exact_geom = unary_union([*shapes, fs.floor.exterior])
    pts = shapely.points(xy)
    shapely.prepare(exact_geom)
    exact_ms = median_ms(lambda: shapely.distance(exact_geom, pts), 3)
    exact = shapely.distance(exact_geom, pts)
    inside = shapely.contains_xy(unary_union(shapes), xy[:, 0], xy[:, 1])
    band = ~inside & (exact > 0.05) & shapely.contains_xy(fs.floor, xy[:, 0], xy[:, 1])
    err = fs.clearance(xy[band]) - exact[band]  # < 0: the grid is on the safe side
    goals = fs.sample_free(rng, SCENE_RADIUS, 10)
    fs.geodesic_field(goals[0], SCENE_RADIUS)  # builds the path graph once per radius
    field_ms = statistics.median(
        median_ms(lambda g=g: fs.geodesic_field(g, SCENE_RADIUS), 1) for g in goals[1:]
    )
    with tempfile.TemporaryDirectory() as tmp:
        glb = Path(tmp) / "home.glb"
        export_scene(scene, glb, sidecar=False)
        load_ms = median_ms(lambda: load_scene(glb), 1)
    return {
        "seed": seed,
        "triangles": int(len(scene.mesh.faces)),
        "make_home_ms": round(make_ms, 1),
        f"clearance_{points}_ms": round(grid_ms, 3),
        f"exact_distance_{points}_ms": round(exact_ms, 1),
        "clearance_speedup": round(exact_ms / grid_ms, 1),
        "clearance_1_point_us": round(one_us, 1),
        "clearance_most_short_outside_5cm_m": round(float(-err.min()), 4),
        "clearance_most_long_outside_5cm_m": round(float(max(err.max(), 0.0)), 4),
        "geodesic_field_ms": round(field_ms, 2),
        "load_scene_glb_ms": round(load_ms, 1),
    }


# ---------------------------------------------------------------------------- library functions


def scene_info(scene: Scene, radius: float = SCENE_RADIUS) -> dict:
    """A JSON-ready summary: rooms, surfaces with areas, triangle count, free area."""
    from egoseek.sim.home import seed_split

    b = scene.bounds
    surfaces = [
        {
            "name": s.name,
            "kind": s.kind,
            "z": round(s.z, 3),
            "area_m2": round(s.area, 4),
            "low_cabinet": s.low_cabinet,
        }
        for s in scene.surfaces
    ]
    return {
        "name": scene.name,
        "seed": scene.seed,
        "split": seed_split(scene.seed) if scene.seed is not None else "mesh",
        "triangles": int(len(scene.mesh.faces)),
        "extent_m": [round(float(v), 3) for v in (b[1] - b[0])],
        "free_area_m2": round(scene.free_space.free_area(radius), 2),
        "rooms": [{"name": r.name, "area_m2": round(r.polygon.area, 2)} for r in scene.rooms],
        "surfaces": surfaces,
        "surface_area_m2": round(sum(s.area for s in scene.surfaces), 3),
        "low_cabinet_area_m2": round(sum(s.area for s in scene.surfaces if s.low_cabinet), 3),
    }


def export_scene(scene: Scene, out: str | Path, sidecar: bool = True) -> list[Path]:
    """Write ``scene.mesh`` to ``out`` (format from the suffix) and ``out.json`` beside it.

    .obj and .ply hold the mesh as it is: Z up, metres, floor at z = 0. glTF's world is Y up by
    specification, so a .glb holds the same Z-up vertex data under a root node that turns Z up
    into Y up (as Blender's exporter does): viewers show it upright and ``load_scene`` turns it
    back. The sidecar holds surfaces, rooms and floor in the Z-up scene frame.
    """
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in EXPORT_SUFFIXES:
        raise ValueError(f"cannot export to {out.name!r}: use .glb, .obj or .ply")
    out.parent.mkdir(parents=True, exist_ok=True)
    mesh = scene.mesh.copy()
    if suffix in (".glb", ".gltf"):
        import numpy as np
        import trimesh

        z_to_y = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])
        holder = trimesh.Scene()
        holder.add_geometry(mesh, node_name=scene.name, transform=z_to_y)
        holder.metadata.update({"up": "y", "units": "m"})  # the glTF scene's extras
        holder.export(out)
    else:
        mesh.export(out)
    written = [out]
    if sidecar:
        side = out.with_suffix(".json")
        data = scene.sidecar()
        data["up"] = "y" if suffix in (".glb", ".gltf") else "z"  # the file's up axis
        side.write_text(json.dumps(data, indent=1))
        written.append(side)
    return written


def draw_top_view(
    scene: Scene, out: str | Path, radius: float = SCENE_RADIUS, dpi: int = 110
) -> None:
    """A labelled top view: rooms, obstacle footprints, free floor, surfaces, scale bar, legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Patch

    fs = scene.free_space
    (x0, y0, _), (x1, y1, _) = scene.bounds
    w, h = x1 - x0, y1 - y0
    fig, ax = plt.subplots(figsize=(min(14, 1.0 * w + 3.5), min(12, 1.0 * h + 0.8)), dpi=dpi)
    extent = (
        fs.origin[0] - fs.resolution / 2,
        fs.origin[0] + (fs.shape[1] - 0.5) * fs.resolution,
        fs.origin[1] - fs.resolution / 2,
        fs.origin[1] + (fs.shape[0] - 0.5) * fs.resolution,
    )
    for k, room in enumerate(scene.rooms):
        _patch(ax, room.polygon, fc=ROOM_COLOURS[k % len(ROOM_COLOURS)], ec="none", z=0)
        _patch(ax, room.polygon, fc="none", ec="#7a7a7a", z=6.5, lw=0.8, ls=(0, (4, 3)))
        x, y = _label_point(fs, room.polygon)
        ax.text(x, y, room.name, ha="center", va="center", fontsize=11, color="#444", zorder=7)
    free = np.ma.masked_where(~fs.region(radius), np.ones(fs.shape))
    ax.imshow(
        free,
        origin="lower",
        extent=extent,
        cmap="Greens",
        vmin=0,
        vmax=3,
        alpha=0.6,
        zorder=1,
        interpolation="nearest",
    )
    occ = np.ma.masked_where(~fs.occupied, np.ones(fs.shape))
    ax.imshow(
        occ,
        origin="lower",
        extent=extent,
        cmap="Greys",
        vmin=0,
        vmax=1.6,
        alpha=0.9,
        zorder=2,
        interpolation="nearest",
    )
    # Higher surfaces drawn over lower ones, as seen from above; cabinet interiors, hidden
    # under their tops, are outlined on top of everything (low ones hatched red).
    for s in sorted(scene.surfaces, key=lambda s: s.z):
        colour = KIND_COLOURS.get(s.kind, "#17becf")
        _patch(ax, s.polygon, fc=colour, ec="k", alpha=0.8, lw=0.5, z=3 + min(s.z, 2.0))
    for s in scene.surfaces:
        if s.low_cabinet:
            _patch(ax, s.polygon, fc="none", ec="red", lw=1.2, hatch="xxxx", z=6)
        elif s.kind == "cabinet":
            _patch(ax, s.polygon, fc="none", ec=KIND_COLOURS["cabinet"], lw=1.6, z=6)
    handles = [
        Patch(fc=c, ec="k", label=k)
        for k, c in KIND_COLOURS.items()
        if any(s.kind == k for s in scene.surfaces)
    ]
    handles += [
        Patch(fc="white", ec="red", hatch="xxxx", label="low cabinet interior"),
        Patch(fc="#555", label="obstacle (0.02-1.9 m)"),
        Patch(fc="#b7dfb0", label=f"free floor (r = {radius} m)"),
    ]
    ax.legend(
        handles=handles,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=9,
        frameon=False,
        title="placement surfaces",
        title_fontsize=9,
    )
    bar = 1.0 if w < 6 else 2.0
    ax.plot([x0 + 0.2, x0 + 0.2 + bar], [y0 - 0.35] * 2, "k-", lw=3, solid_capstyle="butt")
    ax.text(x0 + 0.2 + bar / 2, y0 - 0.45, f"{bar:g} m", ha="center", va="top", fontsize=9)
    n_low = sum(s.low_cabinet for s in scene.surfaces)
    ax.set_title(
        f"{scene.name}: {len(scene.surfaces)} surfaces ({n_low} in low cabinets), "
        f"free floor {fs.free_area(radius):.1f} m2",
        fontsize=10,
    )
    ax.set_xlim(x0 - 0.3, x1 + 0.3)
    ax.set_ylim(y0 - 0.8, y1 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def _label_point(fs, poly) -> tuple[float, float]:
    """The most open spot of a room (largest clearance), so its name covers no furniture."""
    import numpy as np
    import shapely

    h, w = fs.shape
    jj, ii = np.meshgrid(np.arange(0, w, 4), np.arange(0, h, 4))
    x = fs.origin[0] + jj * fs.resolution
    y = fs.origin[1] + ii * fs.resolution
    score = np.where(shapely.contains_xy(poly, x, y), fs.distance[ii, jj], -1.0)
    i = np.unravel_index(np.argmax(score), score.shape)
    return float(x[i]), float(y[i])


def _patch(ax, poly, fc, ec, z, alpha=1.0, lw=0.5, hatch=None, ls="-") -> None:
    """Draw a shapely polygon (holes included) or each part of a multi-polygon."""
    import numpy as np
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    for g in getattr(poly, "geoms", [poly]):
        if g.is_empty:
            continue
        rings = [np.asarray(g.exterior.coords)] + [np.asarray(r.coords) for r in g.interiors]
        path = MplPath.make_compound_path(*[MplPath(r, closed=True) for r in rings])
        patch = PathPatch(
            path, fc=fc, ec=ec, lw=lw, alpha=alpha, hatch=hatch, ls=ls, zorder=z, fill=fc != "none"
        )
        ax.add_patch(patch)
