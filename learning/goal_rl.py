"""The search recipe's reinforcement-learning phase: PPO on the paper's reward (equation 2),
starting from the imitation policy.

The policy's action each step is a pair of choices, the go cell and the look cell, drawn from the
network's two softmaxes (the executor turns them into the abstract action); its log-probability
is the sum of the two. Each iteration plays ``rl_episodes`` episodes with the current weights in
the training homes (each with its own odometry noise and random stream: goal_collect.py, in this
process or on Ray workers), computes generalised advantage estimates with the network's value head, and
takes ``rl_epochs`` passes of clipped-surrogate updates (Schulman et al. 2017) over them. The
value head was not trained by imitation, so the first ``rl_value_warmup`` iterations update it
alone (the policy's advantages would otherwise be noise).

Two choices protect what imitation taught: the value head reads the trunk's features detached
(``goal_policy.build_net``), so regressing returns never reshapes the features the heatmaps use;
the choices are drawn at ``rl_temperature`` (below 1: nearer the argmax that evaluation takes,
so RL improves the behaviour that is measured, not a much noisier one); and an iteration's
updates stop once the policy has moved ``rl_target_kl`` from the one that played (a 1000-way
softmax fitted to a few dozen episodes otherwise flattens, and evaluation's argmax drifts).
Rewards are scaled by ``rl_reward_scale`` for the value regression and the advantages.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from egoseek.sim.task import REWARD_WEIGHTS

from .goal_policy import GoalMapPolicy, to_tensors
from .goal_train import DISTANCE_REWARDS


@dataclass
class Rollout:
    """One iteration's steps (a leading step axis on every array)."""

    inputs: dict[str, np.ndarray]
    goal: np.ndarray
    gaze: np.ndarray
    logp: np.ndarray
    value: np.ndarray
    reward: np.ndarray
    done: np.ndarray  # the episode ended after this step (terminated or truncated)
    terminal: np.ndarray  # ... by success: no value beyond it
    successes: int = 0
    episodes: int = 0


def progress_reward(reward: float, distance: float, last_distance: float, visible: bool) -> float:
    """Equation 2 with its distance term read as Savva et al.'s (whom the paper cites for it):
    the distance gained towards the target while it is visible, not the distance itself. As
    written (``-distance`` while visible, else 0) a target seen from afar costs metres a step
    until it is reached, and not looking at it costs nothing: against the paper's own reason
    for the term ("encourages the agent to move toward and look at the target")."""
    if not visible:
        return reward
    undo_written, gained = distance, last_distance - distance
    return reward + REWARD_WEIGHTS[1] * (undo_written + gained)


def play_episode(policy: GoalMapPolicy, env, seed: int, rng: np.random.Generator,
                 temperature: float = 1.0, distance_reward: str = "negative") -> Rollout:  # fmt: skip
    """One episode from reset ``seed``, its choices sampled from the policy's softmaxes at
    ``temperature`` with ``rng``, the episode's own stream: so an episode's steps do not depend
    on which episodes were played before it, nor where (a Ray worker, goal_collect.py).
    ``distance_reward``: ``negative``, the env's reward (equation 2 as written); ``progress``,
    its distance term as ``progress_reward`` reads it."""
    import torch

    keys = ("map", "depth", "vector")
    steps: dict[str, list] = {k: [] for k in (*keys, "goal", "gaze", "logp", "value", "reward",
                                               "done", "terminal")}  # fmt: skip
    if distance_reward not in DISTANCE_REWARDS:
        raise ValueError(f"distance_reward must be one of {DISTANCE_REWARDS}, got {distance_reward!r}")
    obs, info = env.reset(seed=int(seed))
    policy.reset(info)
    last_distance = float(info["distance"])
    done = False
    while not done:
        state, inputs = policy.observe(obs, info)
        with torch.no_grad():
            goal_logits, gaze_logits, value = policy.net(*to_tensors({k: v[None] for k, v in inputs.items()}, "cpu"))  # fmt: skip
        goal_p = torch.softmax(goal_logits[0].double() / temperature, 0).numpy()
        gaze_l = gaze_logits[0].double().masked_fill(torch.as_tensor(~policy.disc), -np.inf) / temperature  # fmt: skip
        gaze_p = torch.softmax(gaze_l, 0).numpy()
        goal = int(rng.choice(goal_p.size, p=goal_p / goal_p.sum()))
        gaze = int(rng.choice(gaze_p.size, p=gaze_p / gaze_p.sum()))
        action = policy.execute(state, goal, gaze)
        obs, reward, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        if distance_reward == "progress":
            reward = progress_reward(reward, info["distance"], last_distance, info["visible"])
        last_distance = float(info["distance"])
        for k in keys:
            steps[k].append(inputs[k])
        steps["goal"].append(goal)
        steps["gaze"].append(gaze)
        steps["logp"].append(np.log(goal_p[goal] + 1e-12) + np.log(gaze_p[gaze] + 1e-12))
        steps["value"].append(float(value[0]))
        steps["reward"].append(float(reward))
        steps["done"].append(done)
        steps["terminal"].append(bool(terminated))
    arrays = {k: np.asarray(v) for k, v in steps.items()}
    return Rollout(inputs={k: np.stack(steps[k]) for k in keys}, goal=arrays["goal"],
                   gaze=arrays["gaze"], logp=arrays["logp"].astype(np.float32),
                   value=arrays["value"].astype(np.float32), reward=arrays["reward"].astype(np.float32),
                   done=arrays["done"], terminal=arrays["terminal"], successes=int(bool(info["success"])),
                   episodes=1)  # fmt: skip


def concatenate(parts: list[Rollout]) -> Rollout:
    """Episodes' rollouts one after the other, in the order given (one iteration's)."""

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts])

    return Rollout(inputs={k: np.concatenate([p.inputs[k] for p in parts]) for k in parts[0].inputs},
                   goal=cat("goal"), gaze=cat("gaze"), logp=cat("logp"), value=cat("value"),
                   reward=cat("reward"), done=cat("done"), terminal=cat("terminal"),
                   successes=sum(p.successes for p in parts),
                   episodes=sum(p.episodes for p in parts))  # fmt: skip


def advantages(r: Rollout, gamma: float, lam: float, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """GAE advantages and value targets of the rewards times ``scale``. A truncated episode's
    last step bootstraps from its own value (the next observation is not kept); a successful
    one from nothing."""
    n = len(r.reward)
    adv = np.zeros(n, np.float32)
    running = 0.0
    for t in reversed(range(n)):
        if r.done[t]:
            next_value = 0.0 if r.terminal[t] else float(r.value[t])
            running = 0.0
        else:
            next_value = float(r.value[t + 1])
        delta = scale * r.reward[t] + gamma * next_value - r.value[t]
        running = delta + gamma * lam * running
        adv[t] = running
    return adv, adv + r.value


def update(net, optimiser, r: Rollout, recipe, rng: np.random.Generator, disc: np.ndarray,
           value_only: bool) -> dict:  # fmt: skip
    """``rl_epochs`` passes of PPO minibatches over the rollout; mean losses."""
    import torch

    adv, returns = advantages(r, recipe.rl_gamma, recipe.rl_lambda, recipe.rl_reward_scale)
    tau = recipe.rl_temperature
    adv = (adv - adv.mean()) / (adv.std() + 1e-6)
    mask = torch.as_tensor(~disc)
    n = len(r.reward)
    totals = {"policy_loss": 0.0, "value_loss": 0.0, "entropy": 0.0, "clip_fraction": 0.0,
              "approx_kl": 0.0}  # fmt: skip
    batches = 0
    stopped = False
    net.train()
    for _ in range(recipe.rl_epochs):
        if stopped:
            break
        order = rng.permutation(n)
        for start in range(0, n, recipe.rl_minibatch):
            idx = order[start : start + recipe.rl_minibatch]
            goal_logits, gaze_logits, value = net(*to_tensors({k: v[idx] for k, v in r.inputs.items()}, "cpu"))  # fmt: skip
            goal_logp = torch.log_softmax(goal_logits / tau, 1)
            gaze_logp = torch.log_softmax(gaze_logits.masked_fill(mask, -1e9) / tau, 1)
            goal, gaze = torch.as_tensor(r.goal[idx]), torch.as_tensor(r.gaze[idx])
            logp = goal_logp.gather(1, goal[:, None])[:, 0] + gaze_logp.gather(1, gaze[:, None])[:, 0]  # fmt: skip
            log_ratio = logp - torch.as_tensor(r.logp[idx])
            ratio = torch.exp(log_ratio)
            with torch.no_grad():  # Schulman's k3 estimate of KL(old || new), in float64:
                d = log_ratio.double()  # in float32 a small KL cancels to 0
                approx_kl = float((torch.expm1(d) - d).mean())
            if not value_only and recipe.rl_target_kl > 0 and approx_kl > recipe.rl_target_kl:
                stopped = True  # the policy moved as far as one iteration's data can say
                break
            a = torch.as_tensor(adv[idx])
            clipped = torch.clamp(ratio, 1 - recipe.rl_clip, 1 + recipe.rl_clip)
            policy_loss = -torch.min(ratio * a, clipped * a).mean()
            value_loss = ((value - torch.as_tensor(returns[idx])) ** 2).mean()
            entropy = -(goal_logp.exp() * goal_logp).sum(1).mean()
            loss = recipe.rl_value_coef * value_loss
            if not value_only:
                loss = loss + policy_loss - recipe.rl_entropy * entropy
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 0.5)
            optimiser.step()
            totals["policy_loss"] += policy_loss.item()
            totals["value_loss"] += value_loss.item()
            totals["entropy"] += entropy.item()
            totals["clip_fraction"] += float(((ratio - 1).abs() > recipe.rl_clip).float().mean())
            totals["approx_kl"] += approx_kl
            batches += 1
    net.eval()
    return {**{k: v / max(batches, 1) for k, v in totals.items()}, "minibatches": batches}
