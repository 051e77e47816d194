"""The search recipe's episodes, played in this process or by Ray workers (``--workers N``).

Within a DAgger round the student's weights are fixed, and within a PPO iteration too, so each
of their episodes is a job of its own: its reset seed, its own random stream (the odometry
noise drawn and the beta coin flips of a DAgger episode, the sampled choices of a PPO one,
``episode_rng``) and the round's weights. The same function (:func:`play_job`) plays a job in
this process and in a worker, and the learner concatenates the results in episode order, so a
round's dataset and an iteration's rollout are the same, bit for bit, whatever the number of
workers (with one torch thread in the learner, as in every worker).

A worker builds its env and policy once (:class:`PlayerSetup`, kept across rounds by
``workers.py``) and loads new weights when a job names weights it has not loaded: the learner
puts each round's ``state_dict`` in Ray's object store once (:class:`Weights`), not once per
episode. A worker that dies has its episodes played again elsewhere (``workers.run_batches``).
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass
from typing import Any

import numpy as np

from .goal_policy import GoalMapPolicy, build_net
from .goal_rl import Rollout, concatenate, play_episode
from .goal_train import SearchRecipe, make_search_env, policy_payload, teacher_cells
from .workers import Batch, Pool, run_batches

DAGGER, PPO = 7, 13
"""``episode_rng``'s streams: a DAgger round's episodes, a PPO iteration's."""
INPUTS = ("map", "depth", "vector")


def episode_rng(seed: int, stream: int, index: int, episode: int) -> np.random.Generator:
    """Episode ``episode`` of round (or iteration) ``index``'s own generator."""
    return np.random.default_rng([seed, stream, index, episode])


@dataclass(frozen=True)
class Weights:
    """A round's ``state_dict`` in Ray's object store (the reference in a list: a task gets the
    reference, and fetches the weights only when it has not loaded them), with a unique key."""

    key: str
    ref: list


@dataclass(frozen=True)
class Job:
    """One episode: ``index``-th round (``kind`` DAGGER) or iteration (PPO), its ``episode``;
    ``weights`` None where the learner's own policy plays (in this process)."""

    kind: int
    index: int
    episode: int
    weights: Weights | None = None


@dataclass
class Player:
    """An env and a policy that play jobs; ``loaded`` is the key of the weights in its net."""

    env: Any
    policy: GoalMapPolicy
    recipe: SearchRecipe
    seed: int
    loaded: str | None = None

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class PlayerSetup:
    """Builds a worker's :class:`Player` (picklable; no weights: they come with the jobs)."""

    recipe: SearchRecipe
    seed: int

    def __call__(self) -> Player:
        recipe, seed = self.recipe, self.seed
        net = build_net(recipe.net)
        policy = GoalMapPolicy(policy_payload(net, recipe, rounds=0, seed=seed, wall_s=0.0))
        return Player(make_search_env(recipe, seed), policy, recipe, seed)


def play_job(player: Player, job: Job) -> dict[str, Any] | Rollout:
    """``workers.Batch.play`` of the recipe: one episode, in this process or in a worker."""
    if job.weights is not None and job.weights.key != player.loaded:
        import ray

        player.policy.net.load_state_dict(ray.get(job.weights.ref[0]))
        player.policy.net.eval()
        player.loaded = job.weights.key
    rng = episode_rng(player.seed, job.kind, job.index, job.episode)
    draw_odometry_noise(player, rng)
    if job.kind == PPO:
        return play_episode(player.policy, player.env, rl_seed(player.seed, job.index, job.episode),
                            rng, player.recipe.rl_temperature, player.recipe.rl_distance_reward)  # fmt: skip
    return dagger_episode(player, job.index, job.episode, rng)


def draw_odometry_noise(player: Player, rng: np.random.Generator) -> None:
    """The episode's odometry noise, one of the recipe's (domain randomisation), set on the env
    before its reset: an env's noise must not depend on the episode it played before."""
    from egoseek.sim.body_sense import OdometryNoise

    noises = player.recipe.odometry_noise
    player.env.odometry.noise = OdometryNoise(*noises[rng.integers(len(noises))])


def dagger_seed(seed: int, round_index: int, episode: int) -> int:
    from .train import episode_seed

    return episode_seed(seed, round_index * 10_000 + episode, stream=2)


def rl_seed(seed: int, iteration: int, episode: int) -> int:
    from .train import episode_seed

    return episode_seed(seed, iteration * 1000 + episode, stream=3)


def dagger_episode(player: Player, round_index: int, episode: int,
                   rng: np.random.Generator) -> dict[str, Any]:  # fmt: skip
    """One DAgger episode: every step's inputs and the teacher's labels; each step the
    teacher's with probability ``beta ** round_index``, else the student's."""
    policy, env, recipe = player.policy, player.env, player.recipe
    beta = recipe.beta**round_index
    obs, info = env.reset(seed=dagger_seed(player.seed, round_index, episode))
    policy.reset(info)
    steps: dict[str, list] = {k: [] for k in (*INPUTS, "goal", "gaze")}
    teacher_steps, done = 0, False
    while not done:
        state, inputs = policy.observe(obs, info)
        goal, gaze = teacher_cells(policy, info["state"], info["target"], state, recipe.teacher)
        for key in INPUTS:
            steps[key].append(inputs[key])
        steps["goal"].append(goal)
        steps["gaze"].append(gaze)
        own_goal, own_gaze = policy.choose(inputs)
        if rng.random() < beta:
            teacher_steps += 1
        else:
            goal, gaze = own_goal, own_gaze
        action = policy.execute(state, goal, gaze, chosen=own_goal)
        obs, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
    data = {k: np.stack(v) if k in INPUTS else np.asarray(v, np.int64) for k, v in steps.items()}
    return {"data": data, "success": bool(info["success"]), "teacher_steps": teacher_steps}


class Collector:
    """Plays the recipe's rounds and iterations: with ``pool`` None in this process (the
    learner's own env and policy), else as Ray tasks; ``bar`` counts finished episodes."""

    def __init__(self, policy: GoalMapPolicy, env, recipe: SearchRecipe, seed: int,
                 pool: Pool | None = None, bar=None):  # fmt: skip
        self.player = Player(env, policy, recipe, seed)
        self.setup = PlayerSetup(recipe, seed)
        self.recipe, self.seed, self.pool, self.bar = recipe, seed, pool, bar

    def dagger_round(self, round_index: int) -> tuple[dict[str, np.ndarray], dict]:
        """One DAgger round's steps (episode after episode) and its stats."""
        episodes = self._play(DAGGER, round_index, self.recipe.episodes_per_round)
        data = {k: np.concatenate([e["data"][k] for e in episodes]) for k in episodes[0]["data"]}
        total = len(data["goal"])
        stats = {"behaviour_success": sum(e["success"] for e in episodes) / len(episodes),
                 "beta": self.recipe.beta**round_index,
                 "teacher_share": sum(e["teacher_steps"] for e in episodes) / max(total, 1),
                 "steps": total}  # fmt: skip
        return data, stats

    def rollout(self, iteration: int) -> Rollout:
        """One PPO iteration's episodes, one after the other."""
        return concatenate(self._play(PPO, iteration, self.recipe.rl_episodes))

    def _play(self, kind: int, index: int, episodes: int) -> list:
        if self.pool is None:
            results = []
            for e in range(episodes):
                results.append(play_job(self.player, Job(kind, index, e)))
                if self.bar is not None:
                    self.bar.update(1)
            return results
        from .evaluate import report_rerun

        weights = self._shipped()
        jobs = [Job(kind, index, e, weights) for e in range(episodes)]
        outcome = run_batches([Batch(self.setup, play_job, jobs)], self.pool, bar=self.bar,
                              progress=self.bar is not None)  # fmt: skip
        if outcome.rerun:
            report_rerun(outcome.rerun)
        return outcome.results[0]

    def _shipped(self) -> Weights:
        """The learner's weights now, in Ray's object store once for the round's jobs."""
        net = self.player.policy.net
        state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        return Weights(uuid.uuid4().hex, [self.pool.ray.put(state)])
