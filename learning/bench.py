"""``egoseek bench train`` (update cost of each recipe, env throughput) and ``egoseek bench scale``
(evaluation episodes and training's collection steps per second, in-process and over Ray
workers), each measured against a baseline in one run."""

from __future__ import annotations

import dataclasses
import time

import numpy as np


def _filled_replay(cfg, seed: int):
    """A replay of random-action steps of the real SearchEnv at the recipe's size, a little
    more than one batch (an update's cost does not depend on how many steps the replay holds)."""
    steps = cfg.batch_size + 4 * cfg.history
    from .memory import vector_width
    from .replay import FrameReplay
    from .train import make_env, memory_builder, newest_frame

    env = make_env(cfg, seed, scene=[0])
    replay = FrameReplay(steps + 200, cfg.frame_size, cfg.history, is_demo=True,
                         memory_size=cfg.memory_size, memory_vector_dim=vector_width(cfg))  # fmt: skip
    memory = memory_builder(cfg)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    replay.add_reset(newest_frame(obs, cfg), obs["mask"], obs["head"], memory(obs, info, None))
    for _ in range(steps):
        action = rng.uniform(-1, 1, 5).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        replay.add_step(action, reward, terminated, newest_frame(obs, cfg), obs["mask"],
                        obs["head"], memory=memory(obs, info, action))  # fmt: skip
        if terminated or truncated:
            obs, info = env.reset()
            memory = memory_builder(cfg)
            replay.add_reset(newest_frame(obs, cfg), obs["mask"], obs["head"],
                             memory(obs, info, None))  # fmt: skip
    env.close()
    return replay


def time_updates(cfg, updates: int, device: str, seed: int = 0, cloning: bool = False,
                 replay=None) -> float:  # fmt: skip
    """Mean seconds of one full SAC+CURL update (or, with ``cloning``, one behaviour-cloning
    update), sampling and cropping included, after one warm-up. ``replay``: one filled for
    ``cfg`` already (else ``_filled_replay`` plays one)."""
    from .sac_curl import SacCurl

    if replay is None:
        replay = _filled_replay(cfg, seed)
    agent = SacCurl(cfg, device=device, seed=seed)
    rng = np.random.default_rng(seed)
    update = agent.update_bc if cloning else agent.update
    update(replay.sample(rng, cfg.batch_size), rng)
    _sync(device)
    start = time.perf_counter()
    for _ in range(updates):
        update(replay.sample(rng, cfg.batch_size), rng)
    _sync(device)
    return (time.perf_counter() - start) / updates


def env_steps_per_s(cfg, steps: int, device: str, seed: int = 0) -> float:
    """SearchEnv steps per second with the CPU recipe's (untrained) policy choosing the actions."""
    from .policy import LearnedPolicy, policy_payload
    from .sac_curl import SacCurl
    from .train import make_env

    agent = SacCurl(cfg, device=device, seed=seed)
    policy = LearnedPolicy(policy_payload(agent, recipe="cpu", steps=0, seed=seed, head_enabled=True,
                                          wall_s=0.0), device=device)  # fmt: skip
    env = make_env(cfg, seed, scene=[0])
    obs, info = env.reset(seed=seed)
    policy.reset(info)
    start = time.perf_counter()
    for _ in range(steps):
        action = policy.act(obs, deterministic=False, info=info)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            obs, info = env.reset()
            policy.reset(info)
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def bench_train(
    updates: int = 5, env_steps: int = 300, threads: int = 0, device: str = "cpu"
) -> dict:
    import torch

    from .sac_config import cpu, paper

    if threads:
        torch.set_num_threads(threads)
    cpu_replay = _filled_replay(cpu(), seed=0)  # one replay for both of its timings
    cpu_update = time_updates(cpu(), updates, device, cloning=True, replay=cpu_replay)
    return {
        "paper_update_s": round(time_updates(paper(), updates, device), 4),
        # the CPU recipe's update is behaviour cloning (SAC after it is optional: --steps)
        "cpu_update_s": round(cpu_update, 4),
        "cpu_sac_update_s": round(time_updates(cpu(), updates, device, replay=cpu_replay), 4),
        "env_steps_per_s": round(env_steps_per_s(cpu(), env_steps, device), 1),
        "torch_threads": torch.get_num_threads(),
        "device": device,
    }


def _sync(device: str) -> None:
    if str(device).startswith("cuda"):
        import torch

        torch.cuda.synchronize()


def bench_scale(episodes: int = 6, workers: tuple[int, ...] = (1, 2), policy: str = "planner",
                homes: int = 1, seed: int = 0, rounds: int = 3, device: str = "cpu",
                explore_steps: int = 1000, update_steps: int = 30) -> dict:  # fmt: skip
    """Evaluation episodes per second, and training's collection steps per second, in this
    process (``--workers 1``, the baseline) and with 1, 2, ... episodes in flight on one local
    Ray of ``max(workers)`` CPUs, in one run.

    The modes take turns, ``rounds`` times, and each keeps its fastest round: a machine shared
    with other work slows some rounds, and taking turns spreads that over every mode. Every mode
    is warmed up first (the env built, the home generated, the Ray workers started), so what is
    timed is steady playing, and every round must give the serial episodes. Ray's own cost per
    episode is the time of one episode in flight over the in-process time. Collection is the
    CPU recipe's demonstration episodes (its ``planner`` teacher labelling every step, the
    memory built, the frames stored) in ``homes`` training homes. Then the paper recipe's
    actor-learner, its learner on ``device`` (:func:`bench_actor_learner`; skipped when
    ``explore_steps`` and ``update_steps`` are both 0)."""
    import os

    from .evaluate import cell_batch, summarise
    from .policy import load_policy
    from .workers import ray_pool, run_batches

    agent = load_policy(policy, seed=seed)
    cell = {"camera_height": 1.65, "placement": "no-cabinets", "homes": homes}
    timed = cell_batch(agent, episodes, seed=seed, **cell)
    collect = _collect_batch(range(episodes), homes, seed)
    load = os.getloadavg()[0]
    built, teaching = timed.setup(), collect.setup()
    timed.play(built, timed.jobs[0])  # warm-up: the home, numba's compilation
    collect.play(teaching, collect.jobs[0])
    with ray_pool(max(workers), command="egoseek bench scale") as pool:
        warm = cell_batch(agent, max(workers), seed=seed + 1, **cell)
        run_batches(
            [warm, _collect_batch(range(episodes, episodes + max(workers)), homes, seed)],
            pool,
            progress=False,
        )
        best, serial = _race(timed, built, pool, workers, rounds, lambda a, b: a == b)
        collect_best, demos = _race(collect, teaching, pool, workers, rounds, _same_records)
        actor_learner = None
        if explore_steps or update_steps:
            actor_learner = bench_actor_learner(pool, workers, device, explore_steps,
                                                update_steps, seed)  # fmt: skip
    built.close()
    steps = sum(r.steps for r in serial)
    collect_steps = sum(len(r.steps) for r in demos)
    rows = [_scale_row(mode, steps, episodes, wall, collect_steps / collect_best[mode])
            for mode, wall in best.items()]  # fmt: skip
    return {
        "results": rows,
        "speedup_2": round(best["in-process"] / best[2], 3) if 2 in best else None,
        "collect_speedup_2": round(collect_best["in-process"] / collect_best[2], 3)
        if 2 in best else None,
        "ray_overhead_ms_per_episode": round((best[1] - best["in-process"]) / episodes * 1e3, 1)
        if 1 in best else None,
        "policy": policy, "episodes": episodes, "rounds": rounds, "homes": homes,
        "success_rate": summarise(serial)["success_rate"],
        "collect_steps": collect_steps, "collect_teacher": "planner",
        "actor_learner": actor_learner,
        "load_average_1m_before": round(load, 2),
        "load_average_1m_after": round(os.getloadavg()[0], 2),
    }  # fmt: skip


def bench_actor_learner(pool, workers: tuple[int, ...], device: str = "cpu",
                        explore_steps: int = 1000, update_steps: int = 30, seed: int = 0,
                        recipe=None) -> dict:  # fmt: skip
    """The paper recipe's SAC+CURL phase (Table 2's networks, or the Config ``recipe``'s; one
    home, a buffer of this run's size) with its learner on ``device``: in this process (the
    serial loop, the baseline) and as actor-learner with ``n`` rollout actors of ``pool`` for
    each ``n`` of ``workers``.

    Each mode plays ``explore_steps`` steps of uniform random actions (``learning_starts``: no
    updates, so what is timed is the actors' collection) and then ``update_steps`` steps with
    one SAC+CURL update each (the learner's pace: it takes in a step only with its update, and
    the actors' episodes wait for it). The first episode of each actor is its warm-up (the env
    built, the actor started) and is not timed (``_actor_learner_row``)."""
    import tempfile

    import torch
    from torch.utils.tensorboard import SummaryWriter
    from tqdm import tqdm

    from .sac_config import paper
    from .train import Trainer
    from .train_env import make_env

    cfg = dataclasses.replace(recipe or paper(), learning_starts=explore_steps,
                              total_steps=explore_steps + update_steps,
                              buffer_size=explore_steps + update_steps + 200,
                              eval_every=10**9, checkpoint_every=10**9, log_every=10**9)  # fmt: skip
    modes = ["in-process", *workers]
    rows = []
    for mode in modes:
        in_process = mode == "in-process"
        with tempfile.TemporaryDirectory() as out:
            trainer = Trainer(cfg, out, recipe="paper", seed=seed, device=device,
                              progress_bar=False, env_overrides={"scene": [0]},
                              pool=None if in_process else dataclasses.replace(pool, workers=mode))  # fmt: skip
            env = make_env(cfg, seed, True, **trainer.env_overrides) if in_process else None
            writer, bar = SummaryWriter(out), tqdm(disable=True)
            marks = []  # (seconds, env steps, updates) after each episode taken in
            episodes = trainer.episodes(env, writer, bar)
            for _ in episodes:
                marks.append((time.perf_counter(), trainer.progress.step, trainer.agent.updates))
            episodes.close()
            _sync(device)
            writer.close()
            if env is not None:
                env.close()
        rows.append(_actor_learner_row(mode, marks, explore_steps, 1 if in_process else mode))
    by_mode = dict(zip(modes, rows, strict=True))
    speedup = {}
    for name in ("explore", "update"):
        key = f"{name}_steps_per_s"
        if 2 in by_mode and by_mode[2][key] and by_mode["in-process"][key]:
            speedup[f"{name}_steps_speedup_2"] = round(
                by_mode[2][key] / by_mode["in-process"][key], 3
            )
    return {"recipe": "paper" if recipe is None else "custom", "device": device,
            "learner_torch_threads": torch.get_num_threads(), "explore_steps": explore_steps,
            "update_steps": update_steps, "batch_size": cfg.batch_size, "results": rows,
            **speedup}  # fmt: skip


def _actor_learner_row(mode, marks: list, explore_steps: int, actors: int) -> dict:
    """Steps per second while exploring (from the end of the ``actors``-th episode, when every
    actor has played one, to the last episode before the updates began) and while updating
    (from the end of the episode they began in to the end; when that episode is the last, from
    the end of the one before), and the learner's updates per second there."""
    explore = [m for m in marks if m[1] < explore_steps]
    updating = [m for m in marks if m[1] >= explore_steps]
    if len(updating) == 1 and explore:
        updating = [explore[-1], *updating]
    return {"workers": 1 if mode == "in-process" else mode, "ray": mode != "in-process",
            "env_steps": marks[-1][1], "updates": marks[-1][2],
            "explore_steps_per_s": _rate(explore[actors - 1 :], 1),
            "update_steps_per_s": _rate(updating, 1), "updates_per_s": _rate(updating, 2)}  # fmt: skip


def _rate(marks: list, column: int) -> float | None:
    """Per second, of ``column`` (1: env steps, 2: updates) between the first and last mark."""
    if len(marks) < 2 or marks[-1][0] <= marks[0][0]:
        return None
    return round((marks[-1][column] - marks[0][column]) / (marks[-1][0] - marks[0][0]), 2)


def _collect_batch(episodes: range, homes: int, seed: int):
    """The CPU recipe's demonstration episodes ``episodes`` (``train --recipe cpu``'s phase 0)
    in ``homes`` training homes, as a ``workers.Batch``."""
    from .actor_learner import TeachJob, teach_batch
    from .sac_config import cpu
    from .train import episode_seed

    cfg = dataclasses.replace(cpu(), train_homes=homes)
    jobs = [TeachJob(0, e, episode_seed(seed, e, stream=1), 1.0) for e in episodes]
    return teach_batch(cfg, seed, True, {}, None, jobs)


def _race(batch, built, pool, workers, rounds: int, same) -> tuple[dict, list]:
    """The fastest wall time of each mode (in this process on ``built``, then ``n`` Ray
    workers of ``pool`` for each ``n`` of ``workers``), taking turns; and the serial results.
    A mode whose results differ from the serial ones (``same``) is an error."""
    from .workers import run_batches

    best = {"in-process": float("inf"), **{n: float("inf") for n in workers}}
    for _ in range(rounds):
        start = time.perf_counter()
        serial = [batch.play(built, job) for job in batch.jobs]
        best["in-process"] = min(best["in-process"], time.perf_counter() - start)
        for n in workers:
            start = time.perf_counter()
            outcome = run_batches([batch], dataclasses.replace(pool, workers=n), progress=False)
            best[n] = min(best[n], time.perf_counter() - start)
            if not same(outcome.results[0], serial):
                raise RuntimeError(f"{n} Ray workers gave other episodes than the serial run")
    return best, serial


def _same_records(a: list, b: list) -> bool:
    """Whether two lists of ``Recorder``s hold the same episodes, array for array."""
    import pickle

    return len(a) == len(b) and all(
        pickle.dumps(x) == pickle.dumps(y) for x, y in zip(a, b, strict=False)
    )


def _scale_row(mode, steps: int, episodes: int, wall_s: float, collect_steps_per_s: float) -> dict:
    in_process = mode == "in-process"
    return {"workers": 1 if in_process else mode, "ray": not in_process,
            "wall_s": round(wall_s, 3), "episodes_per_s": round(episodes / wall_s, 3),
            "eval_steps_per_s": round(steps / wall_s, 1),
            "collect_steps_per_s": round(collect_steps_per_s, 1)}  # fmt: skip
