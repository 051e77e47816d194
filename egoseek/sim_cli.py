"""``egoseek render`` and the ``bench render`` / ``bench env`` targets."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

RENDER_EXAMPLES = """examples:
  egoseek render --seed 3 --x 1.0 --y 2.0 --height 1.65 --pan 0.3 --tilt -0.2 --out view.npz --png view.png
  egoseek render home.glb --x 1 --y 2 --yaw 1.57 --target mustard_bottle --target-at 2.0,2.5,0.74 --out v.npz
  egoseek render --seed 3 --x 1 --y 2 --out v.npz --json     # prints depth range and mask pixels

The .npz holds depth (float32 [H,W], 1 = 5 m or nothing), mask (uint8 [H,W]) and camera_pose
(world_from_camera, camera +X forward, +Y left, +Z up). Angles in radians: pan left positive,
tilt up positive."""

BENCH_RENDER_EXAMPLES = """examples:
  egoseek bench render              # a table
  egoseek bench render --json       # {"fps_single": .., "fps_batched": .., "trimesh_fps_single": .., "ratio": ..}
  egoseek bench render --json --caster embreex   # our camera on embreex's one-ray robust path

Runs on one core (the process is pinned with sched_setaffinity; Embree's ray queries run on the
calling thread, its thread pool only builds the BVH, outside the timed loops)."""

BENCH_ENV_EXAMPLES = """examples:
  egoseek bench env --json          # {"steps_per_s": ..}
  egoseek bench env --steps 5000 --seed 7"""


class CliError(Exception):
    """A user error: printed as one line on stderr, exit code 2."""


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    render = commands.add_parser(
        "render",
        help="render depth + target mask from a camera pose in a scene",
        description="Ray-cast one 84x84 depth + mask frame (Embree) from an abstract state.",
        epilog=RENDER_EXAMPLES,
        formatter_class=fmt,
    )
    render.add_argument("scene", nargs="?", help="a mesh file (.glb, .obj, .ply); or use --seed")
    render.add_argument("--seed", type=int, help="a procedural home's seed instead of a file")
    render.add_argument("--x", type=float, default=0.0, help="body x (m)")
    render.add_argument("--y", type=float, default=0.0, help="body y (m)")
    render.add_argument("--yaw", type=float, default=0.0, help="body heading (rad, 0 = +X)")
    render.add_argument("--height", type=float, default=1.65, help="camera height (m)")
    render.add_argument("--pan", type=float, default=0.0, help="head pan (rad, + = left)")
    render.add_argument("--tilt", type=float, default=0.0, help="head tilt (rad, + = up)")
    render.add_argument("--target", help="YCB target name, e.g. mustard_bottle")
    render.add_argument(
        "--target-at", help="x,y,z of the target's base (default: a random surface)"
    )
    render.add_argument("--size", type=int, default=84, help="image side in pixels (84)")
    render.add_argument("--fov", type=float, default=90.0, help="horizontal FOV in degrees (90)")
    render.add_argument("--max-depth", type=float, default=5.0, help="range of depth 1.0 (m)")
    render.add_argument("--out", required=True, help="output .npz")
    render.add_argument("--png", help="also write a picture: depth (colour map) beside the mask")
    render.add_argument("--json", action="store_true", help="print a JSON summary")
    render.set_defaults(func=_guarded(cmd_render))

    b_render = bench.add_parser(
        "render",
        help="depth+mask frames per second, Embree direct vs trimesh's RayMeshIntersector",
        epilog=BENCH_RENDER_EXAMPLES,
        formatter_class=fmt,
    )
    b_render.add_argument("--seed", type=int, default=0, help="home seed (0, the default home)")
    b_render.add_argument("--frames", type=int, default=100, help="frames per round")
    b_render.add_argument("--repeats", type=int, default=7, help="rounds; the best counts")
    b_render.add_argument("--batch", type=int, default=16, help="cameras per batched call")
    b_render.add_argument(
        "--caster",
        choices=("auto", "packets", "embreex"),
        default="auto",
        help="our camera's ray caster: 16-ray packets from numba (auto where they run) or "
        "embreex's one robust ray per pixel; either way the run counts the pixels that differ "
        "from an embreex camera",
    )
    b_render.add_argument("--json", action="store_true", help="print JSON")
    b_render.set_defaults(func=_guarded(cmd_bench_render))

    b_env = bench.add_parser(
        "env",
        help="SearchEnv steps per second with random actions (render, agent, reward)",
        epilog=BENCH_ENV_EXAMPLES,
        formatter_class=fmt,
    )
    b_env.add_argument("--seed", type=int, default=0, help="home seed (0, the default home)")
    b_env.add_argument("--steps", type=int, default=3000, help="env steps to time")
    b_env.add_argument("--repeats", type=int, default=6, help="blocks of steps; the best counts")
    b_env.add_argument("--json", action="store_true", help="print JSON")
    b_env.set_defaults(func=_guarded(cmd_bench_env))


def _guarded(handler):
    def run(args: argparse.Namespace) -> int:
        try:
            return handler(args)
        except (CliError, ValueError, TypeError, FileNotFoundError) as exc:
            print(f"egoseek {args.command}: error: {exc}", file=sys.stderr)
            return 2

    return run


# ---------------------------------------------------------------------- render


def _load_scene(path: str | None, seed: int | None):
    if (path is None) == (seed is None):
        raise CliError("give a mesh file or --seed N (exactly one)")
    if seed is not None:
        from egoseek.sim.home import make_home

        return make_home(seed)
    if not Path(path).exists():
        raise CliError(f"{path}: no such file")
    from egoseek.sim.mesh_scene import load_scene

    return load_scene(path)


def _parse_xyz(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 3:
        raise CliError(f"--target-at wants x,y,z in metres, e.g. 2.0,1.5,0.74; got {text!r}")
    return values


def cmd_render(args: argparse.Namespace) -> int:
    import numpy as np

    from egoseek.sim.render import DepthCamera, camera_pose_from_state

    scene = _load_scene(args.scene, args.seed)
    cam = DepthCamera(
        scene.mesh, width=args.size, height=args.size, fov_deg=args.fov, max_depth=args.max_depth
    )
    target_xyz = None
    if args.target or args.target_at:
        from egoseek.sim.targets import load_target, place_target

        mesh = load_target(args.target or "mustard_bottle")
        if args.target_at:
            target_xyz = _parse_xyz(args.target_at)
        else:
            target_xyz = np.asarray(place_target(scene, np.random.default_rng(0), "everywhere"))
            target_xyz = target_xyz[:3, 3] if target_xyz.shape == (4, 4) else target_xyz
        pose = np.eye(4)
        pose[:3, 3] = target_xyz
        cam.set_target(mesh, pose)
    state = [args.x, args.y, args.yaw, args.height, args.tilt, args.pan]
    camera_pose = camera_pose_from_state(state)
    depth, mask = cam.render(camera_pose)
    out = Path(args.out)
    np.savez_compressed(out, depth=depth, mask=mask, camera_pose=camera_pose, state=state)
    if args.png:
        _save_png(Path(args.png), depth, mask, args.max_depth, f"{scene.name} at {state}")
    summary = {
        "out": str(out),
        "png": args.png,
        "scene": scene.name,
        "state": state,
        "target": None if target_xyz is None else [float(v) for v in target_xyz],
        "depth_min_m": float(depth.min() * args.max_depth),
        "depth_max_m": float(depth.max() * args.max_depth),
        "no_hit_fraction": float((depth >= 1.0).mean()),
        "mask_pixels": int(mask.sum()),
    }
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"wrote {out}: depth {summary['depth_min_m']:.2f}-{summary['depth_max_m']:.2f} m, "
            f"{summary['mask_pixels']} target pixels" + (f"; {args.png}" if args.png else "")
        )
    return 0


def _save_png(path: Path, depth, mask, max_depth: float, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_d, ax_m) = plt.subplots(1, 2, figsize=(8, 4), constrained_layout=True)
    shown = ax_d.imshow(depth * max_depth, cmap="turbo", vmin=0, vmax=max_depth)
    fig.colorbar(shown, ax=ax_d, shrink=0.8, label="depth along the optical axis (m)")
    ax_d.set_title("depth")
    ax_m.imshow(mask, cmap="gray", vmin=0, vmax=1)
    ax_m.set_title(f"target mask ({int(mask.sum())} px)")
    for ax in (ax_d, ax_m):
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=8)
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ---------------------------------------------------------------------- benchmarks


def _one_core() -> str:
    """Pin this process to one CPU so 'per core' means one core; returns what was done."""
    try:
        cpu = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
        return f"pinned to cpu {cpu}"
    except (AttributeError, OSError):
        return "not pinned (no sched_setaffinity)"


def _random_poses(scene, n: int, seed: int):
    import numpy as np

    from egoseek.sim.dimensions import SCENE_RADIUS
    from egoseek.sim.render import camera_pose_from_state

    rng = np.random.default_rng(seed)
    xy = scene.free_space.sample_free(rng, SCENE_RADIUS, n)
    states = np.column_stack(
        [xy, rng.uniform(-np.pi, np.pi, n), rng.uniform(1.0, 1.8, n),
         rng.uniform(-0.8, 0.4, n), rng.uniform(-1.2, 1.2, n)]
    )  # fmt: skip
    return np.stack([camera_pose_from_state(s) for s in states])


def _trimesh_frame(intersector, cam, pose, n_scene_faces: int):
    """The same depth+mask frame through trimesh's RayMeshIntersector (the baseline)."""
    import numpy as np

    origins, dirs = cam.world_rays(pose[None])
    tri, ray, loc = intersector.intersects_id(
        origins, dirs, multiple_hits=False, return_locations=True
    )
    depth = np.ones(cam.pixels, np.float32)
    axis = pose[:3, 0]
    z = (loc - origins[ray]) @ axis / cam.max_depth
    depth[ray] = np.minimum(z, 1.0)
    mask = np.zeros(cam.pixels, np.uint8)
    mask[ray[tri >= n_scene_faces]] = 1
    return depth.reshape(cam.height, cam.width), mask.reshape(cam.height, cam.width)


def cmd_bench_render(args: argparse.Namespace) -> int:
    import numpy as np
    import trimesh
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    from egoseek.sim.render import DepthCamera

    pinned = _one_core()
    scene = _load_scene(None, args.seed)
    target = _bench_target()
    target_pose = np.eye(4)
    target_pose[:3, 3] = _bench_target_position(scene)
    cam = DepthCamera(scene.mesh, target, caster=args.caster)
    t0 = time.perf_counter()
    cam.set_target(target, target_pose)
    set_target_ms = (time.perf_counter() - t0) * 1e3
    poses = _random_poses(scene, args.frames, seed=1)
    batch = max(1, args.batch)
    combined = trimesh.util.concatenate([scene.mesh, target.copy().apply_transform(target_pose)])
    intersector = RayMeshIntersector(combined)
    n_faces = len(scene.mesh.faces)
    # check that the baseline computes the same frames before timing it
    agree = np.mean(
        [
            np.mean(np.abs(cam.render(p)[0] - _trimesh_frame(intersector, cam, p, n_faces)[0]) < 2e-4)
            for p in poses[:8]
        ]
    )  # fmt: skip
    runs = {
        "single": lambda ps: [cam.render(p) for p in ps],
        "batched": lambda ps: [cam.render_batch(ps[i : i + batch]) for i in range(0, len(ps), batch)],
        "trimesh": lambda ps: [_trimesh_frame(intersector, cam, p, n_faces) for p in ps],
        "floor": _embreex_floor(cam),
        "cast_only": _cast_only(cam),
    }  # fmt: skip
    rounds = _rounds(runs, poses, args.repeats)
    best = {name: max(rates) for name, rates in rounds.items()}
    fps_single, fps_batched, trimesh_fps = best["single"], best["batched"], best["trimesh"]

    def ratio(name: str) -> float:
        """Speed-up over trimesh within each round (back to back), median over the rounds."""
        return round(float(np.median(np.array(rounds[name]) / np.array(rounds["trimesh"]))), 2)

    result = {
        "fps_single": round(fps_single, 1),
        "fps_batched": round(fps_batched, 1),
        "trimesh_fps_single": round(trimesh_fps, 1),
        "ratio": ratio("single"),
        "caster": cam.caster,
        "embreex_floor_fps": round(best["floor"], 1),
        "cast_only_fps": round(best["cast_only"], 1),
        "cast_only_ratio": ratio("cast_only"),
        "set_target_ms": round(set_target_ms, 2),
        "image": f"{cam.width}x{cam.height}",
        "batch": batch,
        "scene": scene.name,
        "triangles": n_faces + len(target.faces),
        "depth_agreement_1mm": round(float(agree), 4),
        "repeats": args.repeats,
        "cpu": pinned,
    }
    # correctness beside the speed: pixels a robust one-ray-per-pixel camera renders otherwise
    robust = DepthCamera(scene.mesh, target, caster="embreex")
    robust.set_target(target, target_pose)
    result["pixels_differing_from_robust"] = int(sum(_differing(cam, robust, p) for p in poses))
    result["pixels_compared"] = len(poses) * cam.pixels
    _print_result(result, args.json, "render (frames/s, one core)")
    return 0


def _rounds(runs: dict, items, repeats: int) -> dict[str, list[float]]:
    """Items per second of each run in each of ``repeats`` rounds. The runs take turns inside a
    round, so load from other processes hits them alike: compare within a round, and take the
    best round of each for the absolute rate (the least disturbed, as ``timeit`` advises)."""
    rates: dict[str, list[float]] = {name: [] for name in runs}
    for fn in runs.values():
        fn(items[:8])  # warm up
    for _ in range(max(1, repeats)):
        for name, fn in runs.items():
            t0 = time.perf_counter()
            fn(items)
            rates[name].append(len(items) / (time.perf_counter() - t0))
    return rates


def _embreex_floor(cam):
    """The same rays cast into a one-box scene far away: what embreex's per-ray loop costs with
    no traversal at all, the ceiling of any renderer built on it."""
    import trimesh

    from egoseek.sim.render import DepthCamera

    far = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    far.apply_translation((1e4, 1e4, 1e4))
    far_cam = DepthCamera(
        far, width=cam.width, height=cam.height, fov_deg=cam.fov_deg, caster="embreex"
    )
    return _cast_only(far_cam)


def _cast_only(cam):
    """The one embreex call a frame makes into the scene, on the same rays, and nothing else:
    the ceiling of any renderer that casts every pixel once with embreex (one robust ray each)."""
    limit = cam._ray_limit

    def run(poses) -> None:
        for pose in poses:
            origins, dirs = cam.world_rays(pose[None])
            cam._scene.run(origins, dirs, dists=limit.copy(), query="DISTANCE")

    return run


def _differing(cam, reference, pose) -> int:
    """Pixels whose depth (by more than 1 mm) or mask differ between two cameras."""
    import numpy as np

    (depth, mask), (ref_depth, ref_mask) = cam.render(pose), reference.render(pose)
    far = np.abs(depth - ref_depth) * cam.max_depth > 1e-3
    return int(np.count_nonzero(far | (mask != ref_mask)))


def _bench_target():
    try:
        from egoseek.sim.targets import load_target

        return load_target("mustard_bottle")
    except ImportError:
        import trimesh

        return trimesh.creation.cylinder(radius=0.04, height=0.19, sections=32)


def _bench_target_position(scene):
    import numpy as np

    surface = max(scene.surfaces, key=lambda s: s.area) if scene.surfaces else None
    if surface is None:
        return np.array([*scene.free_space.sample_free(np.random.default_rng(0), 0.3, 1)[0], 0.0])
    return surface.sample(np.random.default_rng(0), 1)[0]


def cmd_bench_env(args: argparse.Namespace) -> int:
    import numpy as np

    from egoseek.sim.task import SearchEnv

    pinned = _one_core()
    env = SearchEnv(scene=args.seed, seed=0)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(args.steps, 5)).astype(np.float32)
    episodes = 0

    def run(block) -> None:
        nonlocal episodes
        for action in block:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
                episodes += 1

    block = max(1, args.steps // max(1, args.repeats))
    blocks = [actions[i : i + block] for i in range(0, len(actions) - block + 1, block)]
    rates, frame_rates = [], []
    for chunk in blocks:
        t0 = time.perf_counter()
        run(chunk)
        rates.append(len(chunk) / (time.perf_counter() - t0))
        # the same number of bare frames from where the agent stands: the render share
        t0 = time.perf_counter()
        for _ in range(len(chunk)):
            env.render_state(env.agent.state)
        frame_rates.append(len(chunk) / (time.perf_counter() - t0))
    result = {
        "steps_per_s": round(max(rates), 1),
        "steps_per_s_median": round(float(np.median(rates)), 1),
        "frames_per_s_same_run": round(max(frame_rates), 1),
        "steps": args.steps,
        "episodes": episodes,
        "scene": env.scene.name,
        "image": f"{env.image_size}x{env.image_size}",
        "cpu": pinned,
    }
    _print_result(result, args.json, "env (random actions, one core)")
    return 0


def _print_result(result: dict, as_json: bool, title: str) -> None:
    if as_json:
        print(json.dumps(result))
        return
    print(title)
    for key, value in result.items():
        print(f"  {key:22s} {value}")
