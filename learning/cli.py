"""``egoseek train``, ``egoseek eval``, ``egoseek bench train`` and ``egoseek bench scale``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .workers import add_worker_arguments, pool_from_args

TRAIN_EXAMPLES = """examples:
  egoseek train --recipe cpu --out runs/cpu                      # the CPU recipe (estimated 1-1.5 h, docs/bench/train.md)
  egoseek train --recipe cpu --out runs/cpu --resume             # continue an interrupted run
  egoseek train --recipe paper --steps 750000 --out runs/paper --device cuda   # Table 2 exactly
  egoseek train --recipe cpu --no-head --out runs/cpu-nohead     # the head-locked ablation
  egoseek train --recipe cpu --workers 4 --out runs/cpu          # demonstrations, DAgger, RL rollouts on 4 Ray workers
  egoseek train --recipe paper --workers 16 --device cuda --out runs/paper   # CPU actors, one GPU learner
  egoseek train --recipe search --out runs/search                # the learned searcher: DAgger, then PPO
  egoseek train --recipe search --workers 2 --out runs/search    # its episodes on 2 Ray workers (docs/scale.md)
  egoseek train --recipe search --no-head --out runs/search-nohead   # its head locked at -0.35 rad
  egoseek train --recipe search --from-policy search --rl-iterations 20 --out runs/search-rl   # PPO from the shipped weights
  tensorboard --logdir runs/                                     # the scalars

Writes OUT/checkpoint.pt (resumable), OUT/policy.pt (the policy: pass it to --policy), OUT/tb/
(TensorBoard) and OUT/metrics.jsonl (periodic evaluations). A resumed run gives the same result
as an uninterrupted one. --workers N plays the episodes on Ray workers: the demonstrations and
DAgger rounds (and the search recipe's PPO iterations) are the serial ones, the SAC phase is
an actor-learner, seeded per episode but not bit for bit the serial run (docs/scale.md)."""

EVAL_EXAMPLES = """examples:
  egoseek eval --policy search --episodes 100 --camera-height 1.65 --placement no-cabinets --seed 0 --json
  egoseek eval --policy runs/cpu/policy.pt --split held-out --placement everywhere --json
  egoseek eval --policy frontier --scene some_home.glb --episodes 50 --json
  egoseek eval --table1 --out results/          # Table 1, the head ablation and the baselines

  egoseek eval --policy search --zero-input depth,map --json      # an input ablation
  egoseek eval --policy planner --odometry-noise 0.02,0.02 --json # noisy odometry
  egoseek eval --policy search --episodes 100 --workers 2 --json  # over 2 local Ray workers
  egoseek eval --table1 --workers 8 --address auto --out results/ # over a `ray start` cluster

--json prints {"success_rate", "spl", "mean_steps", "collisions_per_episode", "episodes"}.
--workers N plays the episodes on N Ray workers (pip install 'egoseek[ray]'), with the same
results episode by episode as --workers 1, which plays them in this process (docs/scale.md).

--zero-input NAME[,NAME] zeroes inputs while everything else runs unchanged. A trained policy
zeroes inputs of its network (its map and memory are still built from the real frames):
  search (a --recipe search policy): depth, map, mask, head, height, target, blocked
  planner-clone (a --recipe cpu policy): depth, mask, head, map, target, blocked, hint, prev_action
A policy without a network has its observation zeroed before it acts:
  planner, frontier, random: depth, mask, head, odometry (the body seems never to move)
An unknown name is refused with the list of the policy's own.

--executor NAME=VALUE[,NAME=VALUE] changes how a search policy's executor walks to the cells its
network picks (learning/executor.py, ExecutorConfig), e.g. closer_after=1000,slide_after=1000
turns off going nearer a target not yet found and sliding along an edge that blocks the body;
--table1 applies it to --policy and its noisy row. An unknown name is refused with the list.

--odometry-noise XY,YAW adds zero-mean Gaussian noise to each moving step of the odometry a
policy builds its map with: XY metres on the forward and left components, YAW radians
(the issue's protocol: 0.02,0.02). The scenarios are the same with or without it.
Policies: search (the shipped policy, the learned searcher, learning/policies/search.md;
default is another name for it; search-nohead: its head locked at -0.35 rad), planner-clone
(shipped for comparison: the behaviour-cloned planner, the default before search,
learning/policies/planner-clone.md), a policy.pt path (or a run folder), random, noisy (random
until the target is seen, then search; noisy:PATH for another), frontier (map + frontiers +
gaze sweeps, using odometry), planner (the hand-written searcher planner-clone copies)."""

BENCH_EXAMPLES = """examples:
  egoseek bench train --json    # {"paper_update_s": .., "cpu_update_s": .., "env_steps_per_s": ..}

Times a handful of updates of each recipe on a replay filled with real SearchEnv frames, and the
env's steps per second with the CPU policy acting, in one run (torch threads as set by --threads)."""


SCALE_EXAMPLES = """examples:
  egoseek bench scale --json     # {"results": [{"workers", "ray", "episodes_per_s", ..}], "speedup_2", ..}

Plays the same seeded episodes (one home, the planner) in this process and with 1 and 2 episodes
in flight on a local Ray of 2 workers, the modes taking turns for --rounds rounds, each keeping
its fastest; every round must give the serial episodes. speedup_2: 2 workers' episodes/s over
the in-process run's; ray_overhead_ms_per_episode: what Ray adds to an episode (1 in flight
against in-process). collect_steps_per_s: env steps per second of the CPU recipe's
demonstration episodes (its planner teacher, the memory, the stored frames), timed the same way,
collect_speedup_2 its 2 workers over in-process (docs/scale.md).
actor_learner: the paper recipe's SAC+CURL phase with its learner on --device, in this process
and with 1 and 2 rollout actors: env steps/s while the actors explore (no updates yet) and while
the learner does one update per step, with its updates/s:
  egoseek bench scale --device cuda --workers 1,2,4,8 --update-steps 500 --json   # on a GPU machine
On a CPU learner give it one thread beside its actors (--threads 1): two threads on two shared
cores measured a quarter of the updates per second.
Measure on a quiet machine: the JSON carries the load average before and after."""


def _check_device(device: str) -> None:
    import torch

    if device.startswith("cuda") and not torch.cuda.is_available():
        raise CliError(f"--device {device}: torch sees no CUDA device here; use --device cpu")


class CliError(Exception):
    """A user error: one line on stderr, exit code 2."""


def _guarded(fn):
    def run(args: argparse.Namespace) -> int:
        from .policy import PolicyError
        from .workers import WorkerError

        try:
            return fn(args)
        except (CliError, PolicyError, WorkerError, FileNotFoundError, ValueError) as exc:
            print(f"egoseek {args.command}: {exc}", file=sys.stderr)
            return 2

    return run


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    fmt = argparse.RawDescriptionHelpFormatter
    train = commands.add_parser("train", help="train a search policy (SAC + CURL)",
                                description="Train the search policy with the paper's recipe or the CPU recipe.",
                                epilog=TRAIN_EXAMPLES, formatter_class=fmt)  # fmt: skip
    train.add_argument("--recipe", choices=("paper", "cpu", "search"), default="cpu",
                       help="cpu (default), paper, or search (the learned searcher: goal_train.py)")  # fmt: skip
    train.add_argument("--out", required=True, help="run folder (checkpoint, policy, TensorBoard)")
    train.add_argument(
        "--steps", type=int, help="environment steps of SAC (paper: 750000; cpu: 0, imitation only)"
    )
    train.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    train.add_argument("--seed", type=int, default=0, help="seed of everything (0)")
    train.add_argument("--device", default="cpu", help="cpu or cuda")
    train.add_argument(
        "--no-head", action="store_true", help="lock the head (section 6.2 ablation)"
    )
    train.add_argument(
        "--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)"
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    search = train.add_argument_group("--recipe search")
    search.add_argument("--rounds", type=int, help="DAgger rounds (10)")
    search.add_argument("--episodes-per-round", type=int, help="episodes played per round (40)")
    search.add_argument("--updates-per-round", type=int, help="gradient steps per round (800)")
    search.add_argument(
        "--rl-iterations", type=int, help="PPO iterations after imitation (20; 0: none)"
    )
    search.add_argument("--rl-episodes", type=int, help="episodes per PPO iteration (16)")
    search.add_argument("--homes", dest="train_homes", type=int, help="training homes 0..N-1 (50)")
    search.add_argument("--rl-lr", type=float, help="PPO's learning rate (1e-4)")
    search.add_argument("--rl-epochs", type=int, help="PPO passes over each iteration's steps (3)")
    search.add_argument("--rl-distance-reward", choices=("negative", "progress"),
                        help="equation 2's distance term for PPO: negative (as written: minus the "
                             "distance while the target is visible; the default) or progress (the "
                             "distance gained towards it while visible, as Savva et al.)")  # fmt: skip
    search.add_argument("--rl-target-kl", type=float,
                        help="stop an iteration's PPO updates once the policy's approximate KL "
                             "from the one that played passes this (0: never; 0)")  # fmt: skip
    search.add_argument("--from-policy", metavar="POLICY",
                        help="skip imitation: start the PPO iterations from this trained "
                             "searcher's weights (a policy.pt, or search); its policy-imitation.pt "
                             "is them unchanged")  # fmt: skip
    search.add_argument("--teacher", choices=("exit", "target"),
                        help="go labels: target (default: the target's cell) or exit (where the way "
                             "to the target enters unseen space on the student's own map)")  # fmt: skip
    add_worker_arguments(train)  # every recipe's episodes over Ray workers
    train.set_defaults(func=_guarded(cmd_train))

    ev = commands.add_parser("eval", help="evaluate a policy with the paper's protocol",
                             description="Success rate and SPL over seeded random scenarios (section 6.1).",
                             epilog=EVAL_EXAMPLES, formatter_class=fmt)  # fmt: skip
    ev.add_argument(
        "--policy",
        default="search",
        help="search (the shipped policy; default: the same) | search-nohead | planner-clone | "
        "PATH | random | noisy | frontier | frontier-simple | frontier-smooth | planner | "
        "planner-forward",  # policy.BASELINES, not imported: keeps --help fast
    )
    ev.add_argument("--episodes", type=int, default=100, help="scenarios per cell (100)")
    ev.add_argument(
        "--camera-height", "--head-height", dest="camera_height", type=float, default=1.65,
        help="camera height in m (1.65); --head-height is the same option",
    )  # fmt: skip
    ev.add_argument("--placement", choices=("no-cabinets", "everywhere"), default="no-cabinets")
    ev.add_argument("--split", choices=("train", "held-out"), default="train",
                    help="homes: training seeds (0..homes-1) or held-out seeds (1000..)")  # fmt: skip
    ev.add_argument(
        "--homes", type=int, default=50, help="homes per split (50: seeds 0-49 / 1000-1049)"
    )
    ev.add_argument("--scene", help="a mesh file (.glb, .obj, .ply) instead of procedural homes")
    ev.add_argument("--seed", type=int, default=0, help="scenario seed (0)")
    ev.add_argument("--zero-input", default="", metavar="NAME[,NAME]",
                    help="zero these inputs of the policy (names: see below)")  # fmt: skip
    ev.add_argument("--odometry-noise", default=None, metavar="XY,YAW",
                    help="Gaussian odometry noise per moving step, metres and radians (0,0)")  # fmt: skip
    ev.add_argument("--executor", default="", metavar="NAME=VALUE[,...]",
                    help="set fields of a search policy's executor (see below)")  # fmt: skip
    ev.add_argument("--device", default="cpu", help="cpu or cuda")
    ev.add_argument("--json", action="store_true", help="print JSON")
    ev.add_argument(
        "--table1", action="store_true", help="the full Table 1 with ablation and baselines"
    )
    ev.add_argument("--out", help="--table1: output folder for table1.md/.json/.png")
    ev.add_argument("--no-head-policy", help="--table1: the head-locked policy.pt (ablation row)")
    ev.add_argument("--no-progress", action="store_true", help="no progress bars")
    ev.add_argument("--episodes-out", metavar="FILE",
                    help="write every episode's result (success, steps, spl, ...) as JSON")  # fmt: skip
    add_worker_arguments(ev)
    ev.set_defaults(func=_guarded(cmd_eval))

    bt = bench.add_parser("train", help="seconds per update of each recipe, env steps per second",
                          epilog=BENCH_EXAMPLES, formatter_class=fmt)  # fmt: skip
    bt.add_argument("--updates", type=int, default=5, help="timed updates per recipe (5)")
    bt.add_argument("--env-steps", type=int, default=300, help="timed env steps (300)")
    bt.add_argument(
        "--threads", type=int, default=0, help="torch CPU threads (0 = torch's default)"
    )
    bt.add_argument("--device", default="cpu", help="cpu or cuda")
    bt.add_argument("--json", action="store_true", help="print JSON")
    bt.set_defaults(func=_guarded(cmd_bench_train))

    bs = bench.add_parser("scale", help="eval episodes/s and collection steps/s in-process and over Ray workers",
                          epilog=SCALE_EXAMPLES, formatter_class=fmt)  # fmt: skip
    bs.add_argument("--episodes", type=int, default=6, help="timed episodes per round (6)")
    bs.add_argument("--rounds", type=int, default=3, help="rounds; each mode keeps its fastest (3)")
    bs.add_argument("--workers", default="1,2", help="Ray worker counts, comma-separated (1,2)")
    bs.add_argument("--policy", default="planner", help="the policy playing (planner)")
    bs.add_argument("--device", default="cpu",
                    help="the actor-learner's learner: cpu or cuda (its actors are on CPU)")  # fmt: skip
    bs.add_argument("--threads", type=int, default=0,
                    help="torch CPU threads of this process (0 = torch's default)")  # fmt: skip
    bs.add_argument("--explore-steps", type=int, default=1000,
                    help="actor-learner: env steps before the updates begin, timed (1000)")  # fmt: skip
    bs.add_argument("--update-steps", type=int, default=30,
                    help="actor-learner: env steps with one SAC+CURL update each (30; "
                         "0 and --explore-steps 0: no actor-learner)")  # fmt: skip
    bs.add_argument("--json", action="store_true", help="print JSON")
    bs.set_defaults(func=_guarded(cmd_bench_scale))


def cmd_train(args: argparse.Namespace) -> int:
    import dataclasses

    if args.steps is not None and args.steps < 0:
        raise CliError(f"--steps must be 0 or more, got {args.steps}")
    import torch

    from .sac_config import RECIPES
    from .train import train

    if args.threads:
        torch.set_num_threads(args.threads)
    _check_device(args.device)
    if args.recipe == "search":
        return _train_search(args)
    given = [k for k in (*SEARCH_COUNTS, "teacher", "rl_lr", "rl_target_kl", "rl_distance_reward",
                           "from_policy")
             if getattr(args, k) is not None]  # fmt: skip
    if given:
        flags = ", ".join(_flag(k) for k in given)
        raise CliError(
            f"{flags}: only --recipe search takes these (this is --recipe {args.recipe})"
        )
    cfg = RECIPES[args.recipe]()
    if args.steps is not None:
        cfg = dataclasses.replace(cfg, total_steps=args.steps)
    with pool_from_args(args, "egoseek train") as pool:  # --workers 1: no Ray
        progress = train(cfg, args.out, recipe=args.recipe, seed=args.seed, device=args.device,
                         resume=args.resume, head_enabled=not args.no_head,
                         progress_bar=not args.no_progress, pool=pool)  # fmt: skip
    print(json.dumps({"out": str(args.out), "steps": progress.step, "episodes": progress.episode,
                      "wall_s": round(progress.wall_s, 1),
                      "policy": str(Path(args.out) / "policy.pt")}))  # fmt: skip
    return 0


NO_HEAD_TILT = -0.35
"""``--recipe search --no-head``: the locked head's tilt (rad)."""
SEARCH_COUNTS = ("rounds", "episodes_per_round", "updates_per_round", "rl_iterations",
                 "rl_episodes", "rl_epochs", "train_homes")  # fmt: skip
"""The ``SearchRecipe`` counts ``train --recipe search`` takes as flags."""


def _flag(field: str) -> str:
    return "--homes" if field == "train_homes" else f"--{field.replace('_', '-')}"


def _train_search(args: argparse.Namespace) -> int:
    import dataclasses

    from .goal_run import start_from_policy, train_search
    from .goal_train import SearchRecipe

    if args.steps is not None or args.device != "cpu":
        raise CliError("--recipe search takes --rounds, --episodes-per-round, --updates-per-round, "
                       "--rl-iterations, --rl-episodes, --rl-epochs, --rl-lr, --rl-target-kl, "
                       "--rl-distance-reward, "
                       "--homes, --teacher, --from-policy and --no-head (not --steps or "
                       "--device)")  # fmt: skip
    changes = {k: v for k in SEARCH_COUNTS if (v := getattr(args, k)) is not None}
    for key, value in changes.items():
        if value < (0 if key == "rl_iterations" else 1):
            raise CliError(f"{_flag(key)} must be positive, got {value}")
    if args.no_head:  # locked at the tilt the searcher walks with, not level (SearchRecipe)
        changes["locked_tilt"] = NO_HEAD_TILT
    if args.teacher is not None:
        changes["teacher"] = args.teacher
    if args.rl_lr is not None:
        if not 0 < args.rl_lr < 1:
            raise CliError(f"--rl-lr must be in (0, 1), got {args.rl_lr}")
        changes["rl_lr"] = args.rl_lr
    if args.rl_distance_reward is not None:
        changes["rl_distance_reward"] = args.rl_distance_reward
    if args.rl_target_kl is not None:
        if not 0 <= args.rl_target_kl < 1:
            raise CliError(f"--rl-target-kl must be in [0, 1), got {args.rl_target_kl}")
        changes["rl_target_kl"] = args.rl_target_kl
    recipe = dataclasses.replace(SearchRecipe(), **changes)
    resume = args.resume
    if args.from_policy is not None:
        if args.resume:
            raise CliError("--from-policy starts a run and --resume continues one: give one")
        try:
            recipe = start_from_policy(args.from_policy, recipe, args.out, seed=args.seed)
        except FileExistsError as exc:
            raise CliError(str(exc)) from None
        resume = True
    with pool_from_args(args, "egoseek train") as pool:
        summary = train_search(recipe, args.out, seed=args.seed, resume=resume,
                               progress_bar=not args.no_progress, pool=pool)  # fmt: skip
    print(json.dumps({"out": str(args.out), **summary,
                      "policy": str(Path(args.out) / "policy.pt")}))  # fmt: skip
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from .evaluate import evaluate
    from .policy import load_policy

    if args.episodes < 1:
        raise CliError(f"--episodes must be positive, got {args.episodes}")
    if args.scene and not Path(args.scene).is_file():
        raise CliError(f"--scene {args.scene}: no such file")
    noise = _odometry_noise(args)
    if args.table1:
        return _table1(args, noise)
    from .ablation import parse_names, zero_inputs

    policy = load_policy(args.policy, device=args.device, seed=args.seed)
    policy = zero_inputs(_with_executor(policy, args), parse_names(args.zero_input))
    episodes: list[dict] = []
    with pool_from_args(args, "egoseek eval") as pool:
        summary = evaluate(policy, episodes=args.episodes, camera_height=args.camera_height,
                           placement=args.placement, split=args.split, scene=args.scene,
                           seed=args.seed, homes=args.homes, progress=not args.no_progress,
                           odometry_noise=noise, episodes_out=episodes, pool=pool)  # fmt: skip
    if args.episodes_out:
        Path(args.episodes_out).write_text(json.dumps(episodes, indent=1))
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{args.policy}: success {summary['success_rate']:.1%}, SPL {summary['spl']:.3f}, "
              f"{summary['mean_steps']:.1f} steps, {summary['collisions_per_episode']:.2f} "
              f"collisions per episode ({summary['episodes']} episodes)")  # fmt: skip
    return 0


def _with_executor(policy, args: argparse.Namespace):
    """``policy`` with ``--executor``'s fields set on its executor (a search policy's only)."""
    if not args.executor:
        return policy
    import dataclasses

    from .executor import parse_overrides

    if not hasattr(policy, "executor"):
        raise CliError(f"--executor: {args.policy} has no executor (only a --recipe search "
                       "policy has: search, search-nohead, its policy.pt)")  # fmt: skip
    try:
        policy.executor = dataclasses.replace(policy.executor, **parse_overrides(args.executor))
    except ValueError as exc:
        raise CliError(f"--executor: {exc}") from None
    return policy


def _odometry_noise(args: argparse.Namespace):
    if args.odometry_noise is None:
        return None
    from egoseek.sim.body_sense import OdometryNoise

    try:
        return OdometryNoise.parse(args.odometry_noise)
    except ValueError as exc:
        raise CliError(f"--odometry-noise: {exc}") from None


def _table1(args: argparse.Namespace, noise=None) -> int:
    from .policy import load_policy
    from .table1 import run_table1

    if not args.out:
        raise CliError("--table1 needs --out FOLDER")
    main = _with_executor(load_policy(args.policy, device=args.device), args)
    rows = {args.policy: main}
    if args.no_head_policy:
        rows["no-head (ablation)"] = load_policy(args.no_head_policy, device=args.device)
    else:
        print(
            "egoseek eval: no --no-head-policy given, the ablation row is left out", file=sys.stderr
        )
    learned = hasattr(main, "actor") or hasattr(main, "net")  # a trained policy of either kind
    if learned:  # the paper's noisy search wraps the policy under evaluation
        rows["noisy"] = load_policy(f"noisy:{args.policy}", device=args.device, seed=args.seed)
        if args.executor:
            _with_executor(rows["noisy"].inner, args)
    else:
        print("egoseek eval: --policy is not a trained policy, the noisy row is left out",
              file=sys.stderr)  # fmt: skip
    for name in ("frontier", "planner", "random"):  # planner: the CPU recipe's teacher
        if name != args.policy:
            rows[name] = load_policy(name, seed=args.seed)
    with pool_from_args(args, "egoseek eval") as pool:
        report = run_table1(rows, args.out, episodes=args.episodes, seed=args.seed,
                            homes=args.homes, progress=not args.no_progress,
                            odometry_noise=noise, pool=pool)  # fmt: skip
    print(json.dumps(report) if args.json else (Path(args.out) / "table1.md").read_text())
    return 0


def cmd_bench_train(args: argparse.Namespace) -> int:
    from .bench import bench_train

    result = bench_train(updates=args.updates, env_steps=args.env_steps, threads=args.threads,
                         device=args.device)  # fmt: skip
    if args.json:
        print(json.dumps(result))
    else:
        for k, v in result.items():
            print(f"{k:>20}  {v}")
    return 0


def cmd_bench_scale(args: argparse.Namespace) -> int:
    from .bench import bench_scale

    try:
        workers = tuple(int(w) for w in args.workers.split(",") if w.strip())
    except ValueError:
        raise CliError(f"--workers {args.workers!r}: expected counts like 1,2") from None
    if not workers or min(workers) < 1 or args.episodes < 1 or args.rounds < 1:
        raise CliError(
            "--workers needs counts of 1 or more, --episodes and --rounds positive numbers"
        )
    if args.explore_steps < 0 or args.update_steps < 0:
        raise CliError("--explore-steps and --update-steps must be 0 or more")
    _check_device(args.device)
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    result = bench_scale(episodes=args.episodes, workers=workers, policy=args.policy,
                         rounds=args.rounds, device=args.device,
                         explore_steps=args.explore_steps, update_steps=args.update_steps)  # fmt: skip
    print(json.dumps(result) if args.json else json.dumps(result, indent=2))
    return 0
