"""A run of the learned searcher's recipe (``egoseek train --recipe search``) into a folder.

``train_search(recipe, out)`` writes ``out/checkpoint.pt`` (net, optimiser, round: resumable at
round ends, a resumed run equals an uninterrupted one), ``out/dataset.npz`` (the aggregated
steps), ``out/policy.pt`` (the policy, ``goal_policy.py``), ``out/policy-imitation.pt`` (the
policy before RL), ``out/metrics.jsonl`` and ``out/tb/`` (TensorBoard). The recipe and its
labels are ``goal_train.py``'s; the episodes are played by ``goal_collect.py``, in this process
or on Ray workers.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from .goal_collect import Collector
from .goal_policy import GoalMapPolicy, build_net, gaze_disc
from .goal_train import (
    CHECKPOINT,
    DATASET,
    IMITATION_POLICY,
    POLICY,
    SEARCH_CHECKPOINT_FORMAT,
    SearchRecipe,
    fit,
    make_search_env,
    policy_payload,
)


def _save(out: Path, name: str, payload) -> None:
    import torch

    tmp = out / (name + ".tmp")
    torch.save(payload, tmp)
    os.replace(tmp, out / name)  # a run killed while saving keeps the old file


def _load_checkpoint(out: Path, recipe: SearchRecipe) -> dict:
    from .checkpoint import PolicyError, UnsafeCheckpointError, load_checkpoint

    path = out / CHECKPOINT
    if not path.is_file():
        raise FileNotFoundError(f"--resume: no {path}; start without --resume")
    try:
        state = load_checkpoint(path, map_location="cpu")
    except UnsafeCheckpointError as exc:
        raise PolicyError(str(exc)) from None
    except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same advice
        raise PolicyError(f"{path} is not a search-recipe checkpoint ({str(exc).splitlines()[0]})") from None  # fmt: skip
    found = state.get("format") if isinstance(state, dict) else type(state).__name__
    if found != SEARCH_CHECKPOINT_FORMAT:
        raise PolicyError(f"{path}: expected a {SEARCH_CHECKPOINT_FORMAT!r} checkpoint, found "
                          f"{found!r}; resume it with the recipe that wrote it, or start a new --out")  # fmt: skip

    def fixed(d: dict) -> dict:  # what must not change: a run may go on with more RL, and
        rl_started = int(state.get("rl_iteration", 0)) > 0  # with other RL settings before it
        return {k: v for k, v in d.items() if k != "rl_iterations" and (rl_started or not k.startswith("rl_"))}  # fmt: skip

    try:  # through the dataclass: a field added since takes its default
        saved = SearchRecipe.from_dict(state["recipe"]).to_dict()
    except (TypeError, ValueError, KeyError):
        saved = None
    if saved is None or fixed(saved) != fixed(recipe.to_dict()):
        raise PolicyError(f"{path} was written by another search recipe; start a new --out")
    return state


def start_from_policy(policy: str | Path, recipe: SearchRecipe, out: str | Path,
                      seed: int = 0) -> SearchRecipe:  # fmt: skip
    """Write ``out/checkpoint.pt`` as if ``recipe``'s imitation had just ended with the weights
    of the trained searcher ``policy`` (a path or a shipped name: ``search``), its DAgger rounds
    done and a fresh optimiser, so that ``train_search(..., resume=True)`` runs only the PPO
    iterations from it; ``policy-imitation.pt`` then holds its weights unchanged, and what RL
    adds is measured against them. Returns ``recipe`` with the policy's rounds. A PolicyError
    names what does not fit; a FileExistsError when ``out`` already has a run."""
    import dataclasses

    import torch

    from .checkpoint import PolicyError
    from .policy import load_policy

    out = Path(out)
    if (out / CHECKPOINT).exists():
        raise FileExistsError(f"{out / CHECKPOINT} exists: continue that run with --resume, or "
                              "give a new --out")  # fmt: skip
    source = load_policy(policy)
    if not isinstance(source, GoalMapPolicy):
        raise PolicyError(f"{policy}: not a --recipe search policy (found {type(source).__name__})")
    if source.config.to_dict() != recipe.net.to_dict():
        raise PolicyError(f"{policy}: its network ({source.config.to_dict()}) is not this "
                          f"recipe's ({recipe.net.to_dict()})")  # fmt: skip
    if source.head_enabled != (recipe.locked_tilt is None):
        raise PolicyError(f"{policy}: its head is {'free' if source.head_enabled else 'locked'}; "
                          "give --no-head exactly for a head-locked policy")  # fmt: skip
    recipe = dataclasses.replace(recipe, rounds=int(source.meta.get("rounds", recipe.rounds)))
    net = source.net
    optimiser = torch.optim.AdamW(net.parameters(), lr=recipe.lr, weight_decay=recipe.weight_decay)
    out.mkdir(parents=True, exist_ok=True)
    _save(out, CHECKPOINT, {"format": SEARCH_CHECKPOINT_FORMAT, "seed": seed,
                            "recipe": recipe.to_dict(), "net": net.state_dict(),
                            "optimiser": optimiser.state_dict(), "round": recipe.rounds,
                            "rl_iteration": 0,
                            "wall_s": float(source.meta.get("wall_s", 0.0))})  # fmt: skip
    return recipe


def train_search(recipe: SearchRecipe, out: str | Path, *, seed: int = 0, resume: bool = False,
                 progress_bar: bool = True, pool=None) -> dict:  # fmt: skip
    """Run (or resume) the recipe into ``out``: DAgger rounds, then PPO iterations; the last
    round's or iteration's summary. With ``pool`` (a ``workers.Pool``) Ray workers play the
    episodes (goal_collect.py); the run is the same."""
    import torch

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    net = build_net(recipe.net)
    optimiser = torch.optim.AdamW(net.parameters(), lr=recipe.lr, weight_decay=recipe.weight_decay)
    run = {"round": 0, "rl_iteration": 0, "wall_s": 0.0}
    data = None
    if resume:
        state = _load_checkpoint(out, recipe)
        net.load_state_dict(state["net"])
        optimiser.load_state_dict(state["optimiser"])
        run = {k: state.get(k, 0) for k in run}
        if run["round"] < recipe.rounds:
            with np.load(out / DATASET) as stored:
                data = {k: stored[k] for k in stored.files}
    policy = GoalMapPolicy(policy_payload(net, recipe, rounds=run["round"], seed=seed, wall_s=0.0))
    policy.net = net.eval()  # the student plays with the weights being trained
    env = make_search_env(recipe, seed)
    ctx = _RunContext(out, recipe, seed, net, optimiser, run, progress_bar)
    collector = Collector(policy, env, recipe, seed, pool, ctx.bar)
    try:
        summary = {}
        if run["round"] < recipe.rounds:
            summary = _imitation(ctx, collector, data)
        if run["rl_iteration"] == 0:  # imitation alone: what RL adds is measured against it
            _save(out, IMITATION_POLICY, ctx.payload())
        if run["rl_iteration"] < recipe.rl_iterations:
            for group in optimiser.param_groups:
                group["lr"] = recipe.rl_lr
            summary = _reinforcement(ctx, collector)
        return summary
    finally:
        ctx.close()
        env.close()


class _RunContext:
    """What both phases write to: the run folder, TensorBoard, the progress bar."""

    def __init__(self, out, recipe, seed, net, optimiser, run, progress_bar):
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        self.out, self.recipe, self.seed, self.net, self.optimiser = out, recipe, seed, net, optimiser  # fmt: skip
        self.run = run
        self.writer = SummaryWriter(str(out / "tb"))
        left = (max(recipe.rounds - run["round"], 0) * recipe.episodes_per_round
                + max(recipe.rl_iterations - run["rl_iteration"], 0) * recipe.rl_episodes)  # fmt: skip
        self.bar = tqdm(total=left, desc="search recipe (episodes)", disable=not progress_bar,
                        dynamic_ncols=True)  # fmt: skip

    def record(self, phase: str, step: int, summary: dict) -> None:
        for key, value in summary.items():
            self.writer.add_scalar(f"{phase}/{key}", value, step)
        with open(self.out / "metrics.jsonl", "a") as f:
            f.write(json.dumps({"phase": phase, **summary}) + "\n")

    def save(self) -> None:
        """The checkpoint and the policy, at a round's or an iteration's end."""
        _save(self.out, CHECKPOINT, {"format": SEARCH_CHECKPOINT_FORMAT, "seed": self.seed,
                                     "recipe": self.recipe.to_dict(), "net": self.net.state_dict(),
                                     "optimiser": self.optimiser.state_dict(), **self.run})  # fmt: skip
        _save(self.out, POLICY, self.payload())

    def payload(self) -> dict:
        payload = policy_payload(self.net, self.recipe, rounds=self.run["round"], seed=self.seed,
                                 wall_s=self.run["wall_s"])  # fmt: skip
        payload["rl_iterations"] = int(self.run["rl_iteration"])
        return payload

    def close(self) -> None:
        self.bar.close()
        self.writer.close()


def _imitation(ctx: _RunContext, collector: Collector, data) -> dict:
    import torch

    recipe, run, summary = ctx.recipe, ctx.run, {}
    disc = gaze_disc(recipe.net)
    for r in range(run["round"], recipe.rounds):
        started = time.perf_counter()
        new, stats = collector.dagger_round(r)
        data = new if data is None else {k: np.concatenate([data[k], new[k]]) for k in data}
        torch.manual_seed(ctx.seed * 1000 + r)
        losses = fit(ctx.net, ctx.optimiser, data, recipe, np.random.default_rng([ctx.seed, 11, r]), disc)  # fmt: skip
        run["wall_s"] += time.perf_counter() - started
        run["round"] = r + 1
        summary = {"round": r + 1, "dataset": len(data["goal"]), **stats, **losses,
                   "wall_s": round(run["wall_s"], 1)}  # fmt: skip
        ctx.record("imitation", r + 1, summary)
        ctx.bar.set_postfix(success=f"{stats['behaviour_success']:.2f}",
                            acc=f"{losses['goal_accuracy']:.2f}")  # fmt: skip
        np.savez(ctx.out / (DATASET + ".tmp.npz"), **data)
        os.replace(ctx.out / (DATASET + ".tmp.npz"), ctx.out / DATASET)
        ctx.save()
    return summary


def _reinforcement(ctx: _RunContext, collector: Collector) -> dict:
    import torch

    from .goal_rl import update

    recipe, run, summary = ctx.recipe, ctx.run, {}
    disc = gaze_disc(recipe.net)
    for i in range(run["rl_iteration"], recipe.rl_iterations):
        started = time.perf_counter()
        rollout = collector.rollout(i)
        torch.manual_seed(ctx.seed * 1000 + 500 + i)
        losses = update(ctx.net, ctx.optimiser, rollout, recipe, np.random.default_rng([ctx.seed, 17, i]),
                        disc, value_only=i < recipe.rl_value_warmup)  # fmt: skip
        run["wall_s"] += time.perf_counter() - started
        run["rl_iteration"] = i + 1
        summary = {"iteration": i + 1, "success": rollout.successes / rollout.episodes,
                   "return": float(rollout.reward.sum() / rollout.episodes),
                   "steps": len(rollout.reward), **losses, "wall_s": round(run["wall_s"], 1)}  # fmt: skip
        ctx.record("rl", i + 1, summary)
        ctx.bar.set_postfix(success=f"{summary['success']:.2f}", ret=f"{summary['return']:.1f}")
        ctx.save()
    return summary
