"""Full-body evaluation (the paper's section 6.4): success, SPL and attempts per method.

Methods, as strings (``parse_method``):

- ``ours:M``: Algorithm 1 executing ``M`` steps per plan of ``T`` steps (``M`` in 1, 3, 5, 10);
- ``1-step:N``: one policy query, a straight-line extrapolation of ``N`` steps that the character
  follows and executes (two MG horizons: ``1-step:3`` and ``1-step:10`` by default);
- ``noisy``: noisy search: the trained policy while the target is visible, uniformly random
  actions otherwise (learning's ``noisy`` policy), one action executed per query (``1-step:1``);
- ``abstract``: the policy on the abstract model alone (SearchEnv) at the character's camera
  height, the reference the full-body character is compared with;
- ``abstract:body``: the same with the character's body on the abstract model
  (``abstract_body``): its ``body_radius``, its speed limit over one step, no side-steps where
  it cannot make them. What the body costs, apart from what replanning and the generator cost.
  One limit or a few: ``abstract:footprint``, ``abstract:speed``, ``abstract:sidesteps``,
  joined by ``+`` (``abstract:footprint+speed``).

An episode uses SearchEnv's scenario (scene, target, start; fixed height, no vertical noise), so
every method meets the same ones. A step counts once the character executed it; the episode
succeeds when, after a step, the target is visible and within ``success_distance`` of the body
(SearchEnv's rule), and ends after ``max_steps`` executed steps. ``attempts`` is the number of
abstract trajectories generated (section 6.4); ``penetrations`` counts chunks cut short because
the character's footprint would have entered furniture.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from .base import STEP_DT, MotionGenerator, plan_radius
from .replanner import (
    Replanner,
    ReplannerConfig,
    abstract_step,
    imagination_copies,
    policy_callable,
)


@dataclass
class FullBodyResult:
    """One episode of one method."""

    method: str
    character: str
    seed: int
    success: bool
    steps: int
    spl: float
    attempts: int
    penetrations: int
    holds: int
    path_length: float
    shortest_path: float
    policy_queries: int

    def as_dict(self) -> dict:
        return asdict(self)


def parse_method(text: str, T: int) -> tuple[str, ReplannerConfig | None]:
    """``ours:M`` | ``1-step:N`` | ``noisy`` | ``abstract`` -> (policy kind, replanner config)."""
    name, _, arg = text.partition(":")
    try:
        if name == "ours":
            m = int(arg or 3)
            return "policy", ReplannerConfig(T=max(T, m), M=m)
        if name == "1-step":
            return "policy", ReplannerConfig(
                T=1, M=1, method="1-step", one_step_horizon=int(arg or 3)
            )
        if name == "noisy" and not arg:
            return "noisy", ReplannerConfig(T=1, M=1, method="1-step", one_step_horizon=1)
        if name == "abstract" and (not arg or body_limits(arg)):
            return "policy", None
    except ValueError:
        pass
    raise ValueError(
        f"unknown method {text!r}: use ours:M, 1-step:N, noisy, abstract or abstract:LIMITS "
        f"(body, or {'+'.join(BODY_LIMITS)} or some of them)"
    )


def spl_term(success: bool, shortest: float, walked: float) -> float:
    """``S * l / max(p, l)`` for one episode (0 for a failure)."""
    if not success or not math.isfinite(shortest):
        return 0.0
    return float(shortest / max(walked, shortest, 1e-9))


def run_episode(
    env,
    policy,
    generator: MotionGenerator,
    config: ReplannerConfig,
    seed: int,
    method: str = "",
    max_steps: int = 100,
    imagine_with_copies: bool = False,
    sidesteps: bool | None = None,
) -> FullBodyResult:
    """One full-body episode of SearchEnv's scenario ``seed`` with the replanner.

    ``imagine_with_copies``: a policy with memory (the frontier baseline) imagines with a copy of
    itself, so imagined frames stay out of the memory of the policy that acts. A learned policy
    with a map always does (its ``fork`` is cheap and shares the weights).
    ``sidesteps``: whether plans may step sideways; None = what the character can do
    (``generator.holonomic``: fetch cannot)."""
    from egoseek.sim.agent import AbstractAgent, AgentConfig

    _, info = env.reset(seed=seed)
    policy.reset(info)
    base = env.agent_config or AgentConfig()
    radius = plan_radius(generator, base.body_radius)  # plans free for the footprint (and its sway)
    agent = AbstractAgent(env.scene.free_space, replace(base, body_radius=radius))
    sideways = generator.holonomic if sidesteps is None else sidesteps
    replanner = Replanner(
        env.render_state,
        policy_callable(policy, body_radius=radius, sidesteps=sideways),
        abstract_step(agent, sideways),
        generator,
        config,
        clearance=env.scene.free_space.clearance,
        imagination=imagination_copies(policy, body_radius=radius, sidesteps=sideways)
        if imagine_with_copies or getattr(policy, "needs_state", False)
        else None,
    )
    replanner.reset(info["state"])
    steps, walked, success, queries = 0, 0.0, False, 0
    while steps < max_steps and not success:
        cycle = replanner.cycle()
        queries += cycle.policy_queries
        for i in range(cycle.executed):
            here = cycle.states[i + 1]
            walked += float(np.hypot(*(here[:2] - cycle.states[i, :2])))
            steps += 1
            near = np.hypot(*(env.target[:2] - here[:2])) <= env.success_distance
            success = bool(cycle.visible[i] and near)
            if success or steps >= max_steps:
                break
    shortest = float(info["shortest_path"])
    return FullBodyResult(
        method, generator.name, seed, success, steps, spl_term(success, shortest, walked),
        replanner.attempts, replanner.penetrations, replanner.holds, walked, shortest, queries,
    )  # fmt: skip


BODY_LIMITS = ("footprint", "speed", "sidesteps")


def body_limits(text: str) -> tuple[str, ...]:
    """``"body"`` -> every limit; ``"footprint+speed"`` -> those; anything else -> ()."""
    if text == "body":
        return BODY_LIMITS
    parts = tuple(text.split("+"))
    return parts if parts and all(p in BODY_LIMITS for p in parts) else ()


def abstract_body(generator: MotionGenerator, base=None, limits=BODY_LIMITS):
    """``sim.agent.AgentConfig`` of the abstract model given ``generator``'s body, each of
    ``limits``: ``footprint``, the larger of the two radii; ``speed``, the forward/backward
    step cut to the body's speed over one step; ``sidesteps``, none for a body that cannot make
    them (``holonomic`` False)."""
    from egoseek.sim.agent import AgentConfig

    base = base or AgentConfig()
    forward, lateral, *rest = base.max_step
    if "speed" in limits:
        forward = min(forward, generator.max_speed * STEP_DT)
    if "sidesteps" in limits and not generator.holonomic:
        lateral = 0.0
    radius = plan_radius(generator, base.body_radius) if "footprint" in limits else base.body_radius
    return replace(base, body_radius=radius, max_step=(forward, lateral, *rest))


def run_abstract_episode(
    env, policy, seed: int, max_steps: int = 100, method: str = "abstract"
) -> FullBodyResult:
    """The policy on the abstract model alone, scored like the full-body episodes; a policy with
    a map plans for the model's radius (``abstract:footprint``)."""
    radius = env.agent_config.body_radius
    obs, info = env.reset(seed=seed)
    policy.reset(info)
    steps, done = 0, False
    while not done and steps < max_steps:
        body = replace(info["body"], body_radius=radius)
        action = policy.act(obs, deterministic=True, info={**info, "body": body})
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        done = terminated or truncated
    success = bool(info["success"])
    shortest, walked = float(info["shortest_path"]), float(info["path_length"])
    return FullBodyResult(
        method, "abstract", seed, success, steps, spl_term(success, shortest, walked),
        steps, 0, 0, walked, shortest, steps,
    )  # fmt: skip


def summarise(results: list[FullBodyResult]) -> list[dict]:
    """Mean metrics per (character, method), in first-seen order."""
    groups: dict[tuple[str, str], list[FullBodyResult]] = {}
    for r in results:
        groups.setdefault((r.character, r.method), []).append(r)
    rows = []
    for (character, method), rs in groups.items():
        rows.append(
            {
                "character": character,
                "method": method,
                "episodes": len(rs),
                "success_rate": float(np.mean([r.success for r in rs])),
                "spl": float(np.mean([r.spl for r in rs])),
                "attempts": float(np.mean([r.attempts for r in rs])),
                "penetrations": float(np.mean([r.penetrations for r in rs])),
                "mean_steps": float(np.mean([r.steps for r in rs])),
                "policy_queries": float(np.mean([r.policy_queries for r in rs])),
            }
        )
    return rows


def markdown_table(rows: list[dict]) -> str:
    """The summary as a Markdown table."""
    head = "| character | method | episodes | success | SPL | attempts | penetrations | steps |"
    lines = [head, "|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['character']} | {r['method']} | {r['episodes']} | {r['success_rate']:.2f} | "
            f"{r['spl']:.3f} | {r['attempts']:.1f} | {r['penetrations']:.2f} | "
            f"{r['mean_steps']:.1f} |"
        )
    return "\n".join(lines)


def figure7(rows: list[dict], path) -> None:
    """A Figure 7-like picture: SPL (left) and attempts (right) per method, one bar group per
    character; baselines left of the dashed line, ours right of it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    methods = list(dict.fromkeys(r["method"] for r in rows))
    methods.sort(key=lambda m: m.startswith("ours"))  # stable: baselines, then ours, as given
    characters = list(dict.fromkeys(r["character"] for r in rows))
    lookup = {(r["character"], r["method"]): r for r in rows}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / max(len(characters), 1)
    x = np.arange(len(methods))
    for ax, key, label in ((axes[0], "spl", "SPL"), (axes[1], "attempts", "attempts / episode")):
        for j, character in enumerate(characters):
            values = [lookup.get((character, m), {}).get(key, np.nan) for m in methods]
            ax.bar(x + (j - (len(characters) - 1) / 2) * width, values, width, label=character)
        split = sum(not m.startswith("ours") for m in methods) - 0.5
        ax.axvline(split, color="k", linestyle="--", linewidth=1)
        ax.set_xticks(x, methods, rotation=30)
        ax.set_ylabel(label)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
