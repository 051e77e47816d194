"""Training's episodes played by Ray workers (``egoseek train --workers N``, docs/scale.md).

Two kinds of collection, both for the ``cpu`` and the ``paper`` recipes:

- **Demonstrations and DAgger rounds.** Within a phase the student's weights are fixed, so
  every episode is one task (``workers.run_batches``: a worker builds its env, the teacher and
  the phase's student once and plays the episodes it is given). An episode's random draws come
  from its own stream (:func:`episode_rng`), and the learner adds the episodes to the
  demonstration buffer in episode order, so ``--workers N`` fills the very buffer the serial
  run fills.
- **RL rollouts (SAC)**, actor-learner: each Ray actor (:class:`RolloutActor`) owns an env and
  a copy of the actor network, plays whole episodes and sends them back; the learner (this
  process, on ``--device``) keeps the replay buffer, adds each episode as it arrives, does the
  updates the serial run would do for those steps, and sends new weights every
  ``Config.refresh_every`` updates. This is asynchronous: seeded per episode, not bit for bit
  the serial run.

An episode travels as a :class:`Recorder`: the replay writes it made (``add_reset``, then one
``add_step`` per env step), re-issued on the learner's buffer. The serial path writes through a
Recorder too, so both paths write the same calls.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .train_env import episode_seed, make_env, memory_builder, newest_frame

RL_STREAM = 2
"""``episode_seed``'s stream for the actor-learner's episodes (0: serial SAC, 1: demos)."""


# -- an episode as the replay writes it made ------------------------------------------------


@dataclass
class Recorder:
    """What one episode writes into a replay (``FrameReplay``'s two calls), kept to be re-issued
    on another buffer, here or after a trip through Ray; ``ret``/``success`` for the logs."""

    reset: tuple = ()
    steps: list[dict] = field(default_factory=list)
    ret: float = 0.0
    success: bool = False

    def add_reset(self, frame, mask, head, memory=None) -> None:
        self.reset = (_copy(frame), _copy(mask), _copy(head), _copy(memory))

    def add_step(self, action, reward, terminated, frame, mask, head, expert=None,
                 memory=None) -> None:  # fmt: skip
        self.steps.append(dict(action=np.asarray(action, np.float32).copy(), reward=reward,
                               terminated=terminated, frame=_copy(frame), mask=_copy(mask),
                               head=_copy(head), expert=_copy(expert), memory=_copy(memory)))  # fmt: skip

    def into(self, replay) -> None:
        """Write the whole episode into ``replay``."""
        replay.add_reset(*self.reset)
        for step in self.steps:
            replay.add_step(**step)


def _copy(value):
    """An array (or a tuple of them) copied: the env and the memory may reuse their buffers,
    which a replay copies at once but a Recorder keeps until later."""
    if value is None:
        return None
    if isinstance(value, tuple):
        return tuple(np.array(v, copy=True) for v in value)
    return np.array(value, copy=True)


def episode_rng(seed: int, phase: int, episode: int) -> np.random.Generator:
    """The random stream of one imitation episode (DAgger's teacher-or-student draws): a
    function of the run's seed, the phase and the episode alone, whoever plays it."""
    return np.random.default_rng([seed, phase, episode])


# -- demonstrations and DAgger rounds -------------------------------------------------------


def teach_episode(env, teacher, student, beta: float, seed: int, rng: np.random.Generator,
                  cfg) -> Recorder:  # fmt: skip
    """One episode, every step labelled by ``teacher``; the teacher's action is executed with
    probability ``beta`` (drawn from ``rng``), else the student's (None: always the teacher)."""
    record = Recorder()
    obs, info = env.reset(seed=seed)
    teacher.reset(info)
    memory = memory_builder(cfg)
    record.add_reset(newest_frame(obs, cfg), obs["mask"], obs["head"], memory(obs, info, None))
    if student is not None:
        student.reset(info)
    done = False
    while not done:
        label = teacher.act(obs, info=info)
        use_teacher = student is None or rng.random() < beta
        if student is not None:  # always asked: its memory must see every step
            proposal = student.act(obs, deterministic=True, info=info)
        action = label if use_teacher else proposal
        executed = np.asarray(action, np.float32)
        if student is not None:
            student.last_action = executed
        if hasattr(teacher, "last_action"):  # a teacher with a memory marks the same moves
            teacher.last_action = executed
        obs, reward, terminated, truncated, info = env.step(action)
        record.add_step(action, reward, terminated, newest_frame(obs, cfg), obs["mask"],
                        obs["head"], expert=label, memory=memory(obs, info, action))  # fmt: skip
        done = terminated or truncated
    record.success = bool(info.get("success", False))
    return record


@dataclass(frozen=True)
class TeachJob:
    """One imitation episode: its phase and number (the random stream), its reset seed, beta."""

    phase: int
    episode: int
    seed: int
    beta: float


_ENVS: dict[tuple, Any] = {}
"""In a worker process: the training env, built once and kept across phases (its homes are the
slow part); an episode depends on its reset seed alone, so reusing it changes nothing."""


def cached_env(cfg, seed: int, head_enabled: bool, overrides: dict):
    key = (repr(sorted(cfg.to_dict().items())), seed, head_enabled, repr(sorted(overrides.items())))
    if key not in _ENVS:
        _ENVS[key] = make_env(cfg, seed, head_enabled, **overrides)
    return _ENVS[key]


@dataclass
class Teaching:
    """What a worker keeps for one phase: the env (shared by the phases), teacher, student."""

    cfg: Any
    run_seed: int
    env: Any
    teacher: Any
    student: Any


@dataclass(frozen=True)
class TeachSetup:
    """Builds a :class:`Teaching` (picklable: the recipe and the phase's student payload)."""

    cfg: Any
    run_seed: int
    head_enabled: bool
    env_overrides: dict
    student: dict | None  # policy.pt's payload, None in the demonstrations

    def __call__(self) -> Teaching:
        return self.build(
            cached_env(self.cfg, self.run_seed, self.head_enabled, self.env_overrides)
        )

    def build(self, env) -> Teaching:
        """The phase's teacher and student around ``env`` (the serial run passes its own)."""
        from .policy import LearnedPolicy
        from .teachers import make_teacher

        student = None if self.student is None else LearnedPolicy(self.student)
        return Teaching(self.cfg, self.run_seed, env, make_teacher(self.cfg.teacher, self.cfg),
                        student)  # fmt: skip


def play_teach_job(built: Teaching, job: TeachJob) -> Recorder:
    """``workers.Batch.play`` of an imitation episode: the one function of both paths."""
    rng = episode_rng(built.run_seed, job.phase, job.episode)
    return teach_episode(built.env, built.teacher, built.student, job.beta, job.seed, rng,
                         built.cfg)  # fmt: skip


def teach_batch(cfg, run_seed: int, head_enabled: bool, env_overrides: dict,
                student: dict | None, jobs: list[TeachJob]):  # fmt: skip
    from .workers import Batch

    return Batch(TeachSetup(cfg, run_seed, head_enabled, dict(env_overrides), student),
                 play_teach_job, jobs)  # fmt: skip


# -- RL rollouts: the actor-learner ---------------------------------------------------------


def rollout_episode(env, actor, cfg, seed: int, episode: int, explore: bool) -> Recorder:
    """One SAC episode: uniform random actions (``explore``, before ``learning_starts``) or
    actions sampled from ``actor``; every draw from the episode's own streams."""
    import torch

    from .policy import network_obs
    from .sac_curl import obs_tensors

    rng = np.random.default_rng([seed, RL_STREAM, episode])
    generator = torch.Generator().manual_seed(int(rng.integers(2**63)))
    record = Recorder()
    obs, info = env.reset(seed=episode_seed(seed, episode, stream=RL_STREAM))
    memory = memory_builder(cfg)
    packed = memory(obs, info, None)
    record.add_reset(newest_frame(obs, cfg), obs["mask"], obs["head"], packed)
    action, done = np.zeros(5, np.float32), False
    while not done:
        if explore:
            action = rng.uniform(-1, 1, 5).astype(np.float32)
        else:
            with torch.no_grad():
                o = obs_tensors(network_obs(obs, cfg, packed, action), "cpu")
                action = actor(o, generator)[1][0].numpy().astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        packed = memory(obs, info, action)
        record.add_step(action, reward, terminated, newest_frame(obs, cfg), obs["mask"],
                        obs["head"], memory=packed)  # fmt: skip
        record.ret += float(reward)
        done = terminated or truncated
    record.success = bool(info.get("success", False))
    return record


class RolloutActor:
    """A Ray actor: an env and a copy of the learner's actor network (one torch thread); all an
    episode needs comes with the call, so a fresh actor can play any episode."""

    def __init__(self, cfg, seed: int, head_enabled: bool, env_overrides: dict):
        import torch

        from .sac_curl import Actor, Encoder

        torch.set_num_threads(1)
        self.cfg, self.seed = cfg, seed
        self.env = make_env(cfg, seed, head_enabled, **env_overrides)
        encoder = Encoder(cfg)  # the weights come with the first episode
        self.actor = Actor(cfg, (encoder.convs, encoder.memory_convs)).eval()
        self.version = -1

    def play(self, episode: int, explore: bool, version: int, weights: list) -> Recorder:
        """Episode ``episode`` with the weights of ``version`` (fetched only when they changed:
        ``weights`` holds their reference inside a list, so Ray passes it unresolved)."""
        if version != self.version:
            import ray

            self.actor.load_state_dict(ray.get(weights[0]))
            self.version = version
        return rollout_episode(self.env, self.actor, self.cfg, self.seed, episode, explore)


def actor_weights(agent) -> dict:
    return {k: v.detach().cpu().clone() for k, v in agent.actor.state_dict().items()}


def remote_episodes(trainer, pool, writer, bar) -> Iterator[None]:
    """The SAC phase as actor-learner: yields after each episode the learner took in (the
    caller checkpoints there); the actors end when the generator is closed. An actor that died
    (``kill -9``, a lost node) is replaced and its episode played again, up to ``RETRIES``."""
    from .workers import RETRIES

    ray, cfg, p = pool.ray, trainer.cfg, trainer.progress
    options = {"memory": pool.memory_per_task} if pool.memory_per_task else {}
    remote = ray.remote(num_cpus=1, max_restarts=0)(RolloutActor).options(**options)

    def start():
        return remote.remote(cfg, trainer.seed, trainer.head_enabled, trainer.env_overrides)

    actors = [start() for _ in range(pool.workers)]
    version, weights = 0, [ray.put(actor_weights(trainer.agent))]
    refreshed_at, rerun, tries = trainer.agent.updates, 0, 0
    running: dict[Any, tuple[Any, int, bool]] = {}  # ref -> (actor, episode, explore)

    def submit(actor, episode: int, explore: bool) -> None:
        running[actor.play.remote(episode, explore, version, weights)] = (actor, episode, explore)

    def submit_next(actor) -> None:
        submit(actor, p.submitted, p.step < cfg.learning_starts)
        p.submitted += 1

    try:
        for actor in actors:
            submit_next(actor)
        while p.step < cfg.total_steps:
            [ref], _ = ray.wait(list(running), num_returns=1)
            actor, episode, explore = running.pop(ref)
            try:
                record = ray.get(ref)
            except ray.exceptions.RayActorError:
                tries += 1
                if tries > RETRIES * pool.workers:
                    raise
                actors[actors.index(actor)] = actor = start()
                rerun += 1
                submit(actor, episode, explore)
                continue
            trainer.learn_episode(record, writer, bar)
            if trainer.agent.updates - refreshed_at >= cfg.refresh_every:
                version, weights = version + 1, [ray.put(actor_weights(trainer.agent))]
                refreshed_at = trainer.agent.updates
            if p.step < cfg.total_steps:
                submit_next(actor)
            yield
    finally:
        for actor in actors:
            ray.kill(actor)
        if rerun:
            import sys

            plural = "episode" if rerun == 1 else "episodes"
            print(f"egoseek train: a rollout actor died; started another and re-ran {rerun} "
                  f"{plural} (each from its own seed)", file=sys.stderr)  # fmt: skip
