"""``egoseek eval-fullbody``: the full-body evaluation of section 6.4 (in this process, or with
``--workers N`` over Ray workers)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from pathlib import Path

from egoseek.learning.workers import add_worker_arguments, pool_from_args

EVAL_EXAMPLES = """examples:
  egoseek eval-fullbody --character fetch --M 1,3,5,10 --episodes 50 --json --out results/
  egoseek eval-fullbody --character biped,fetch --M 3 --baselines 1-step:3,1-step:10 --episodes 10
  egoseek eval-fullbody --character pfnn --pfnn-weights ~/pfnn/network --M 3 --episodes 5
  egoseek eval-fullbody --policy random --character biped --M 3 --episodes 2     # a smoke run

Methods: ours:M (Algorithm 1, plans of --T steps, M executed), 1-step:N (one action, a straight
line of N steps), noisy (random actions until the target is seen), abstract (the policy on the
abstract model: the reference). Scenarios are SearchEnv's, seeded from --seed, so every method
meets the same ones. --out writes results.json (every episode and the summary), table.md and
figure7.png (SPL and attempts per method)."""


BENCH_EXAMPLES = """examples:
  egoseek bench motion                       # fetch and biped
  egoseek bench motion --pfnn-weights ~/pfnn/network --json

For each generator, following five plans of 24 steps (3.6 s) from rest: a straight line
(0.8 m/s), a turn on the spot (1 rad/s to 90 deg), an arc (r = 2 m, 0.8 m/s), a side-step and a
back-step (0.66 m/s): the position and heading error at the end of each, the sway (the farthest
the root strays from a plan's path), foot skating (the mean horizontal speed of the feet while
on the floor, cm/s; not for fetch's wheels) and the time to generate one abstract step (9 frames
at 60 Hz). With --pfnn-weights, pfnn is measured as shipped and, beside it, without its foot
locking and without any correction (the network alone). fetch runs in its 'direct' mode."""


BENCH_PIPELINE_EXAMPLES = """examples:
  egoseek bench pipeline --json     # {"control_hz": .., "latency_p50_ms": .., "latency_p99_ms": ..}
  egoseek bench pipeline --character fetch --M 1 --duration 20
  egoseek bench pipeline --foxglove --json   # also with the Foxglove bridge (and viewers) in turn

Starts a hub and the camera, policy, head (sim), motion and replanner nodes as processes; the
replanner runs as fast as its services answer. control_hz: executed steps (body/pose) per
second; latency: from a camera/depth frame's stamp to the next head/command (wall clock).
Baseline in the same run: inprocess_hz, the same replanner in one process without messages.
--foxglove then measures the same graph --duration s at a time: without the bridge, with the
bridge node (no viewer), with a viewer subscribed to every channel, with a slow viewer, and
without the bridge again; ratios are against the mean of the two windows without it."""


DEMO_EXAMPLES = """examples:
  egoseek demo                                  # 3 episodes, biped, shipped policy -> demo_out/
  egoseek demo --episodes 1 --max-steps 6 --policy random --out /tmp/demo   # a quick one
  egoseek demo --character fetch --M 5 --json

Runs launch/sim.yaml through the launcher (`egoseek launch sim ...`: hub, camera, policy,
replanner, motion, head, recorder and viewer as separate processes) until the replanner has
run its episodes, with a progress bar from episode/status; then checks and lists what it wrote:
OUT/run.mcap (every message), OUT/demo.mp4 (the live viewer's frames: a third-person view of
the home with the character, its plan, gaze and the target; the first-person depth beside it),
OUT/summary.png (the paths on the home's map) and OUT/launch.log (every node's output).
--policy auto: the shipped policy, the learned searcher (search: learning/policies/search.pt),
if there is one, else random.
Exit code: 0 done, 1 the run failed (the log's last lines are printed), 2 a bad argument."""


class CliError(Exception):
    """A user error: one line on stderr, exit code 2."""


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    demo = commands.add_parser(
        "demo",
        help="run the simulated pipeline for a few episodes; write a log, a video, a picture",
        description="The whole simulated search pipeline as processes, recorded and filmed.",
        epilog=DEMO_EXAMPLES,
        formatter_class=fmt,
    )
    demo.add_argument("--episodes", type=int, default=3, help="episodes to run (3)")
    demo.add_argument("--character", default="biped", choices=["fetch", "biped", "pfnn"])
    demo.add_argument("--pfnn-weights", default="", help="PFNN weights folder (--character pfnn)")
    demo.add_argument("--policy", default="auto", help="auto (the shipped policy, else random)")
    demo.add_argument("--max-steps", type=int, default=100, help="steps per episode (100)")
    demo.add_argument("--scene-seed", type=int, default=0, help="the home (0, the default home)")
    demo.add_argument("--seed", type=int, default=0, help="first episode's scenario seed (0)")
    demo.add_argument("--T", type=int, default=10, help="plan horizon (10)")
    demo.add_argument("--M", type=int, default=3, help="executed steps per plan (3)")
    demo.add_argument("--out", default="demo_out", help="output folder (demo_out)")
    demo.add_argument("--no-video", action="store_true", help="skip the video (faster)")
    demo.add_argument("--json", action="store_true", help="print the results as JSON")
    demo.set_defaults(func=_guarded(cmd_demo))

    ev = commands.add_parser(
        "eval-fullbody",
        help="success, SPL and attempts of full-body characters with online replanning",
        description=(
            "Section 6.4: our replanning (Algorithm 1) for several M, the 1-step baselines and "
            "noisy search, per character, on the same seeded scenarios."
        ),
        epilog=EVAL_EXAMPLES,
        formatter_class=fmt,
    )
    ev.add_argument("--character", default="biped", help="fetch, biped, pfnn, comma-separated")
    ev.add_argument("--M", default="1,3,5,10", help="executed steps per plan, comma-separated")
    ev.add_argument("--T", type=int, default=10, help="plan horizon in steps (10)")
    ev.add_argument(
        "--baselines",
        default="1-step:3,1-step:10,noisy,abstract",
        help="comma-separated from 1-step:N, noisy, abstract, abstract:body (the abstract model "
        "given the character's body: its footprint, speed and side-steps; or some of them, "
        "abstract:footprint+speed); '' for none",
    )
    ev.add_argument("--episodes", type=int, default=20, help="episodes per method (20)")
    ev.add_argument("--seed", type=int, default=1000, help="first scenario seed (held-out: 1000)")
    ev.add_argument("--scene", default="1000", help="home seed(s) or a mesh file (1000)")
    ev.add_argument("--placement", default="no-cabinets", choices=["no-cabinets", "everywhere"])
    ev.add_argument("--max-steps", type=int, default=100, help="executed steps per episode (100)")
    ev.add_argument("--policy", default="search",
                    help="search (the shipped policy; default: the same), a policy.pt, "
                         "planner-clone, random, frontier")  # fmt: skip
    ev.add_argument("--pfnn-weights", help="folder of the PFNN weights (for --character pfnn)")
    ev.add_argument(
        "--fetch-mode", default="direct", choices=["direct", "pursuit"], help="fetch's controller"
    )
    ev.add_argument(
        "--sidesteps",
        default="auto",
        choices=["auto", "yes", "no"],
        help="plans may step sideways: auto = unless the character cannot (fetch)",
    )
    ev.add_argument(
        "--imagine-with-copies",
        action="store_true",
        help="a policy with memory (frontier, noisy) plans with a copy of itself",
    )
    ev.add_argument("--json", action="store_true", help="print the summary as JSON")
    ev.add_argument("--out", help="folder for results.json, table.md, figure7.png")
    add_worker_arguments(ev)
    ev.set_defaults(func=_guarded(cmd_eval_fullbody))

    bm = bench.add_parser(
        "motion",
        help="motion generators: time per abstract step, tracking errors",
        epilog=BENCH_EXAMPLES,
        formatter_class=fmt,
    )
    bm.add_argument("--pfnn-weights", help="also measure pfnn with the weights in this folder")
    bm.add_argument("--repeats", type=int, default=3, help="timed runs per plan (3)")
    bm.add_argument("--json", action="store_true", help="print JSON")
    bm.set_defaults(func=_guarded(cmd_bench_motion))

    bp = bench.add_parser(
        "pipeline",
        help="the simulated pipeline's control rate and frame-to-head-command latency",
        epilog=BENCH_PIPELINE_EXAMPLES,
        formatter_class=fmt,
    )
    bp.add_argument("--character", default="biped", choices=["fetch", "biped"])
    bp.add_argument("--policy", default="auto", help="auto (search if shipped, else random), ...")
    bp.add_argument("--T", type=int, default=10, help="plan horizon (10)")
    bp.add_argument("--M", type=int, default=3, help="executed steps per plan (3)")
    bp.add_argument("--duration", type=float, default=15.0, help="seconds measured (15)")
    bp.add_argument("--seed", type=int, default=0, help="home seed and scenario (0)")
    bp.add_argument("--foxglove", action="store_true",
                    help="also measure with the Foxglove bridge node, in the same graph")  # fmt: skip
    bp.add_argument("--json", action="store_true", help="print JSON")
    bp.set_defaults(func=_guarded(cmd_bench_pipeline))


def _guarded(fn):
    def run(args: argparse.Namespace) -> int:
        from egoseek.learning.workers import WorkerError

        try:
            return fn(args)
        except (CliError, WorkerError) as exc:
            print(f"egoseek: error: {exc}", file=sys.stderr)
            return 2

    return run


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _scene_arg(text: str):
    parts = _split(text)
    if all(p.isdigit() for p in parts):
        return [int(p) for p in parts] if len(parts) > 1 else int(parts[0])
    if not Path(text).is_file():
        raise CliError(f"--scene {text!r} is neither home seeds nor a mesh file")
    return text


def _fetch_options(character: str, args: argparse.Namespace) -> dict:
    return {"mode": args.fetch_mode} if character == "fetch" else {}


def cmd_eval_fullbody(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from egoseek.learning.policy import PolicyError, load_policy

    from .evaluate import figure7, markdown_table, parse_method, summarise
    from .fullbody import FullBodyRun, run_fullbody
    from .generators import GENERATORS, make_generator
    from .pfnn import PFNNWeightsError

    characters = _split(args.character)
    unknown = [c for c in characters if c not in GENERATORS]
    if unknown or not characters:
        raise CliError(f"--character {args.character!r}: choose from {', '.join(GENERATORS)}")
    try:
        methods = [f"ours:{int(m)}" for m in _split(args.M)]
    except ValueError:
        raise CliError(f"--M {args.M!r}: expected whole numbers like 1,3,5,10") from None
    methods += _split(args.baselines)
    try:
        specs = {m: parse_method(m, args.T) for m in methods}
    except ValueError as exc:
        raise CliError(str(exc)) from None
    if args.episodes < 1:
        raise CliError("--episodes must be at least 1")
    try:
        generators = {
            c: make_generator(c, pfnn_weights=args.pfnn_weights, **_fetch_options(c, args))
            for c in characters
        }
        policies = {"policy": load_policy(args.policy, seed=args.seed)}
        if any(kind == "noisy" for kind, _ in specs.values()):
            policies["noisy"] = load_policy(f"noisy:{args.policy}", seed=args.seed)
    except (PolicyError, PFNNWeightsError, ValueError) as exc:
        raise CliError(str(exc)) from None

    run = FullBodyRun(
        characters=tuple(characters),
        methods=tuple(methods),
        specs=specs,
        seeds=range(args.seed, args.seed + args.episodes),
        scene=_scene_arg(args.scene),
        placement=args.placement,
        max_steps=args.max_steps,
        sidesteps={"yes": True, "no": False}.get(args.sidesteps),  # auto: None
        imagine_with_copies=args.imagine_with_copies,
    )
    with pool_from_args(args, "egoseek eval-fullbody") as pool:
        if pool is not None:
            results = run_fullbody(run, generators, policies, pool=pool)
        else:
            with tqdm(total=run.episodes, desc="eval-fullbody", file=sys.stderr) as bar:

                def done(label: str) -> None:
                    bar.set_postfix_str(label)
                    bar.update()

                results = run_fullbody(run, generators, policies, on_episode=done)
    rows = summarise(results)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        payload = {
            "summary": rows,
            "episodes": [r.as_dict() for r in results],
            "args": {k: v for k, v in vars(args).items() if k != "func"},
        }
        (out / "results.json").write_text(json.dumps(payload, indent=2))
        (out / "table.md").write_text(markdown_table(rows) + "\n")
        figure7(rows, out / "figure7.png")
        print(
            f"wrote {out / 'results.json'}, {out / 'table.md'}, {out / 'figure7.png'}",
            file=sys.stderr,
        )
    print(json.dumps(rows, indent=2) if args.json else markdown_table(rows))
    return 0


PFNN_VARIANTS = {  # bench rows beside pfnn: the same network without the keeping-to-the-plan
    "pfnn (no foot lock)": {"foot_lock": False},
    "pfnn (uncorrected)": {"root_correction": False, "foot_lock": False},
}
PLAN_NAMES = ("line", "turn", "arc", "side", "back")


def _bench_generators(weights: str | None) -> dict:
    from .generators import make_generator
    from .pfnn import PFNNWeightsError

    rows = {"fetch": {}, "biped": {}}
    if weights:
        rows.update({"pfnn": {}, **PFNN_VARIANTS})
    generators = {}
    for label, options in rows.items():
        try:
            generators[label] = make_generator(label.split()[0], pfnn_weights=weights, **options)
        except (PFNNWeightsError, ValueError) as exc:
            raise CliError(str(exc)) from None
    return generators


def cmd_bench_motion(args: argparse.Namespace) -> int:
    import math

    from .measures import measure

    results = {}
    for label, gen in _bench_generators(args.pfnn_weights).items():
        results[label] = measure(gen, repeats=args.repeats)
        if gen.wheeled:  # wheels roll on the floor: skating does not apply
            results[label]["skating_cm_s"] = None
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print("| generator | " + " | ".join(PLAN_NAMES) + " | sway | skating | ms per step |")
    print("|---|" + "---|" * len(PLAN_NAMES) + "---:|---:|---:|")
    for label, row in results.items():
        cells = [
            f"{row[f'{p}_position_error_m']:.3f} m, {row[f'{p}_yaw_error_rad']:.3f} rad"
            for p in PLAN_NAMES
        ]
        skating = row["skating_cm_s"]
        skate = "-" if skating is None or math.isnan(skating) else f"{skating:.1f} cm/s"
        cells += [f"{row['sway_m']:.3f} m", skate, f"{row['ms_per_step']:.2f}"]
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


def cmd_bench_pipeline(args: argparse.Namespace) -> int:
    from egoseek.learning.policy import DEFAULT_POLICY

    from .bench import inprocess_steps_per_s, pipeline

    policy = args.policy
    if policy == "auto":
        policy = "search" if DEFAULT_POLICY.is_file() else "random"
    if not 1 <= args.M <= args.T:
        raise CliError(f"need 1 <= M <= T, got M={args.M} T={args.T}")
    try:
        result = pipeline(args.character, policy, args.T, args.M, args.duration, args.seed,
                          args.foxglove)  # fmt: skip
    except RuntimeError as exc:
        raise CliError(str(exc)) from None
    result["inprocess_hz"] = inprocess_steps_per_s(
        args.character, policy, args.T, args.M, max(30, int(result["steps"])), args.seed
    )
    result.update(character=args.character, policy=policy, T=args.T, M=args.M)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        for key in ("control_hz", "latency_p50_ms", "latency_p99_ms", "inprocess_hz", "steps"):
            print(f"{key:>16}: {result[key]:.2f}")
        print(f"{'logs':>16}: {result['logs']}")
        for key, value in result.get("foxglove", {}).items():
            print(f"{'foxglove ' + key:>28}: {value}")
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    import time

    from egoseek.learning.policy import DEFAULT_POLICY
    from egoseek.viewer.run_view import check_output

    from .demo import DemoError, DemoFiles, check_outputs, launch_arguments, run_launch

    if args.episodes < 1 or args.max_steps < 1:
        raise CliError("--episodes and --max-steps must be at least 1")
    if not 1 <= args.M <= args.T:
        raise CliError(f"need 1 <= M <= T, got M={args.M} T={args.T}")
    if args.character == "pfnn" and not args.pfnn_weights:
        raise CliError("--character pfnn needs --pfnn-weights DIR (see docs/motion.md)")
    policy = args.policy
    if policy == "auto":
        policy = "search" if DEFAULT_POLICY.is_file() else "random"
        if policy == "random":
            print(f"egoseek: no shipped policy at {DEFAULT_POLICY}: the demo uses random actions",
                  file=sys.stderr)  # fmt: skip
    shipped = f"the shipped policy, the learned searcher ({DEFAULT_POLICY})"
    policy_text = {"search": shipped, "default": shipped,
                   "random": "random actions"}.get(policy, policy)  # fmt: skip
    files = DemoFiles(Path(args.out), video_wanted=not args.no_video)
    try:  # an --out that cannot be created or written: now, not after the run
        check_output(files.summary, (".png",), "--out's summary")
    except ValueError as exc:
        raise CliError(str(exc)) from None
    arguments = launch_arguments(
        files, args.character, policy, args.episodes, args.max_steps, args.scene_seed,
        args.seed, args.T, args.M, args.pfnn_weights,
    )  # fmt: skip
    print(f"egoseek: launch/sim.yaml, {args.episodes} episodes of {args.character} with "
          f"{policy_text}; its output goes to {files.launch_log}", file=sys.stderr)  # fmt: skip
    started = time.monotonic()
    try:
        with _demo_bar(args.episodes, args.max_steps) as progress:
            run_launch(files, arguments, progress)
        episodes, frames = check_outputs(files)
    except DemoError as exc:
        print(f"egoseek: error: {exc}\negoseek: the logs are in {files.launch_log}",
              file=sys.stderr)  # fmt: skip
        return 1
    except KeyboardInterrupt:
        print(f"egoseek: stopped by Ctrl-C; the logs are in {files.launch_log}", file=sys.stderr)
        return 130
    paths = {"log": files.log, "video": files.video, "summary": files.summary,
             "node_logs": files.launch_log}  # fmt: skip
    results = {
        "episodes": [vars(e) for e in episodes],
        "success_rate": sum(e.state == "success" for e in episodes) / max(len(episodes), 1),
        "files": {k: str(v) for k, v in paths.items() if v is not None},
        "policy": policy,
        "character": args.character,
        "wall_s": round(time.monotonic() - started, 1),
    }
    if files.video is not None:
        results["files"]["video_frames"] = frames
    if args.json:
        print(json.dumps(results, indent=2))
        return 0
    print(f"{'episode':>7}  {'state':<8} {'steps':>5}  {'path (m)':>8}  {'shortest (m)':>12}")
    for e in episodes:
        print(f"{e.episode:>7}  {e.state:<8} {e.steps:>5}  {e.path_length:>8.1f}  "
              f"{e.shortest_path:>12.1f}")  # fmt: skip
    print(f"\n{'policy':>12}: {policy_text}")
    for name, value in results["files"].items():
        note = " (the launcher's and every node's output)" if name == "node_logs" else ""
        print(f"{name:>12}: {value}{note}")
    print(f"{'took':>12}: {results['wall_s']:.0f} s")
    return 0


@contextlib.contextmanager
def _demo_bar(episodes: int, max_steps: int):
    """A tqdm bar on stderr fed by ``episode/status``: steps done; episode k/N, step, state."""
    from tqdm import tqdm

    bar = tqdm(total=episodes * max_steps, desc="demo", unit="step", file=sys.stderr)
    steps: dict[int, int] = {}

    def progress(msg) -> None:
        steps[msg.episode] = min(msg.step, max_steps) if msg.state == "running" else max_steps
        bar.n = min(sum(steps.values()), bar.total)
        bar.set_postfix_str(f"episode {len(steps)}/{episodes} step {msg.step} {msg.state}")

    try:
        yield progress
    finally:
        bar.close()
