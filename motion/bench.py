"""``egoseek bench pipeline``: the simulated pipeline's control rate and latency.

The graph: a hub and the camera, policy, head (sim), motion and replanner nodes as separate
processes, the replanner running as fast as the services answer (``rate = 0``). A watcher node
in this process counts executed steps (``body/pose``) and, for every ``camera/depth`` frame,
the time until the next ``head/command`` arrives (the depth-frame-to-head-command latency; both
stamps are wall-clock times on this machine).

Baseline, measured in the same run: the same :class:`Replanner` in one process on SearchEnv's
renderer and the abstract agent (no messages), so the graph's overhead is the difference.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from .graph import nominal


def inprocess_steps_per_s(
    character: str, policy_name: str, T: int, M: int, steps: int, seed: int
) -> float:
    """Executed steps per second of the replanner in one process (the baseline)."""
    from egoseek.learning.policy import load_policy
    from egoseek.sim.agent import AbstractAgent, AgentConfig
    from egoseek.sim.task import SearchEnv

    from .base import plan_radius
    from .generators import make_generator
    from .replanner import Replanner, ReplannerConfig, abstract_step, policy_callable

    gen = make_generator(character)
    env = SearchEnv(scene=seed, randomize_height=False, height_noise=0.0)
    _, info = env.reset(seed=seed)
    policy = load_policy(policy_name, seed=seed)
    policy.reset(info)
    radius = plan_radius(gen)
    agent = AbstractAgent(env.scene.free_space, AgentConfig(body_radius=radius))
    replanner = Replanner(
        env.render_state, policy_callable(policy, body_radius=radius), abstract_step(agent), gen,
        ReplannerConfig(T=T, M=M), clearance=env.scene.free_space.clearance,
    )  # fmt: skip
    replanner.reset(info["state"])
    start, done = time.perf_counter(), 0
    while done < steps:
        done += replanner.cycle().executed
    return done / (time.perf_counter() - start)


def pipeline(
    character: str, policy_name: str, T: int, M: int, duration: float, seed: int,
    foxglove: bool = False,
) -> dict:  # fmt: skip
    """Run the graph for ``duration`` seconds of stepping; return rates and latencies. With
    ``foxglove``, then also the control rate without and with the Foxglove bridge node in turn
    (egoseek.foxglove.bench.bridge_windows), in the same graph."""
    from egoseek.messages import BodyPose, DepthImage, HeadCommand
    from egoseek.runtime import Node
    from egoseek.runtime.queues import EVERY_MESSAGE
    from egoseek.runtime.testing import HubProcess, NodeProcess, node_environment

    logs = Path(tempfile.mkdtemp(prefix="eg-bench-pipeline-"))
    scene = {"scene_seed": seed}
    nodes = {
        "camera": {**scene, "seed": seed, "rate": 0.0, "body_radius": nominal(character)[0], "max_steps": 0},
        "policy": {"policy": policy_name, "stream": False, "seed": seed},
        "head": {"driver": "sim"},
        "motion": {"character": character, "rate": 1000.0},
        "replanner": {**scene, "character": character, "T": T, "M": M, "rate": 0.0,
                      "max_steps": 1_000_000},
    }  # fmt: skip
    with HubProcess() as hub:
        procs = []
        watcher = Node("bench-watcher", environ=node_environment(hub.env), handle_signals=False)
        steps: list[float] = []
        depth_stamps: list[float] = []
        latencies: list[float] = []

        def on_head(msg: HeadCommand) -> None:
            now = time.time()
            while depth_stamps:
                latencies.append(now - depth_stamps.pop(0))

        every = EVERY_MESSAGE  # it counts every step and frame
        watcher.subscribe("body/pose", BodyPose, lambda m: steps.append(time.monotonic()), every)
        watcher.subscribe("camera/depth", DepthImage, lambda m: depth_stamps.append(m.stamp), every)
        watcher.subscribe("head/command", HeadCommand, on_head)
        try:
            for name, params in nodes.items():
                if name == "replanner":
                    for other in ("camera", "policy", "head", "motion"):
                        hub.wait_for_node(other, timeout=120)
                env = node_environment(hub.env, name, params)
                procs.append(NodeProcess(f"egoseek.nodes.{name}", env, logs / f"{name}.log"))
            if not watcher.spin_until(lambda: len(steps) >= 5, timeout=120):
                raise RuntimeError("the pipeline did not start stepping; node logs in " + str(logs))
            latencies.clear()
            first = len(steps)
            watcher.spin_until(lambda: False, timeout=duration)
            window = steps[first:]
            if foxglove:
                from egoseek.foxglove.bench import bridge_windows

                def measure(seconds: float) -> float:
                    start = len(steps)
                    watcher.spin_until(lambda: False, timeout=seconds)
                    span = steps[start:]
                    return (len(span) - 1) / (span[-1] - span[0]) if len(span) > 1 else 0.0

                spin = lambda s: watcher.spin_until(lambda: False, timeout=s)  # noqa: E731
                bridge = bridge_windows(hub.env, logs, spin, measure, duration)
        finally:
            for proc in reversed(procs):
                proc.stop()
            watcher.close()
    elapsed = window[-1] - window[0] if len(window) > 1 else float("nan")
    lat = np.array(latencies) * 1000.0
    return {
        **({"foxglove": bridge} if foxglove else {}),
        "control_hz": (len(window) - 1) / elapsed if len(window) > 1 else 0.0,
        "latency_p50_ms": float(np.percentile(lat, 50)) if len(lat) else float("nan"),
        "latency_p99_ms": float(np.percentile(lat, 99)) if len(lat) else float("nan"),
        "steps": len(window),
        "logs": str(logs),
    }
