"""``egoseek bench train``: update cost of each recipe and env throughput, measured in one run."""

from __future__ import annotations

import time

import numpy as np


def _filled_replay(cfg, steps: int, seed: int):
    """A replay with ``steps`` random-action steps of the real SearchEnv at the recipe's size."""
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
    ``cfg`` already (else one a little larger than a batch is played: an update's cost does not
    depend on how many steps the replay holds)."""
    from .sac_curl import SacCurl

    if replay is None:
        replay = _filled_replay(cfg, cfg.batch_size + 4 * cfg.history, seed)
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
    cpu_replay = _filled_replay(cpu(), cpu().batch_size + 4 * cpu().history, 0)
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
