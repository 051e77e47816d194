"""The training loop for both recipes: environment, replay, updates, evaluation, checkpoints.

``train(cfg, out)`` writes into ``out``: ``checkpoint.pt`` (everything needed to resume),
``policy.pt`` (the actor alone, see policy.py), ``metrics.jsonl`` (one line per evaluation) and
``tb/`` (TensorBoard scalars).

With a ``pool`` (``train --workers N``) the episodes are played by Ray workers
(``actor_learner.py``): the demonstrations and DAgger rounds are the serial ones, the SAC phase
is an asynchronous actor-learner (seeded per episode, resumable, not bit for bit).

In this process, resuming gives the same result as an uninterrupted run: every episode starts with
``env.reset(seed=episode_seed(seed, episode))``, checkpoints are taken only at episode ends, and a
checkpoint holds the networks, the optimisers, the replay buffers and every random generator
(numpy's for exploration, sampling and crops; torch's for the actor's noise).
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .checkpoint import load_checkpoint
from .memory import vector_width
from .policy import network_obs, policy_payload
from .replay import FrameReplay, concat_batches
from .sac_config import Config
from .sac_curl import SacCurl
from .train_env import episode_seed, make_env, memory_builder, newest_frame

CHECKPOINT = "checkpoint.pt"
POLICY = "policy.pt"


@dataclass
class Progress:
    """Counters saved with each checkpoint."""

    step: int = 0
    episode: int = 0
    demos_done: bool = False
    imitation_phases: int = 0  # cloning phases finished: demonstrations, then each DAgger round
    wall_s: float = 0.0
    successes: int = 0
    finished: int = 0
    submitted: int = 0  # actor-learner episodes handed out (numbers their seeds; actor_learner.py)


class Trainer:
    """One training run; ``run()`` trains until ``cfg.total_steps`` environment steps."""

    def __init__(self, cfg: Config, out: str | Path, *, recipe: str = "custom", seed: int = 0,
                 device: str = "cpu", head_enabled: bool = True, progress_bar: bool = True,
                 env_overrides: dict | None = None, pool=None):  # fmt: skip
        self.cfg, self.out, self.recipe, self.seed = cfg, Path(out), recipe, seed
        self.head_enabled, self.progress_bar = head_enabled, progress_bar
        self.pool = pool  # a workers.Pool: episodes played by Ray workers (actor_learner.py)
        self.env_overrides = env_overrides or {}
        self.agent = SacCurl(cfg, device=device, seed=seed)
        memory = {"memory_size": cfg.memory_size, "memory_vector_dim": vector_width(cfg)}
        self.replay = FrameReplay(cfg.buffer_size, cfg.frame_size, cfg.history, **memory)
        self.demos = None
        if cfg.demo_episodes > 0:
            episodes = cfg.demo_episodes + cfg.dagger_rounds * cfg.dagger_episodes  # 101 slots each
            self.demos = FrameReplay(episodes * 101, cfg.frame_size, cfg.history, is_demo=True,
                                     **memory)  # fmt: skip
        self.rng = np.random.default_rng(seed)
        self.progress = Progress()
        self._started = time.perf_counter()  # run() restarts it, less the wall time resumed
        self._eval_env = None
        self._stats: dict[str, float] = {}

    # -- checkpoints -------------------------------------------------------------------------

    def save(self) -> None:
        import torch

        self.out.mkdir(parents=True, exist_ok=True)
        state = {
            "config": self.cfg.to_dict(),
            "recipe": self.recipe,
            "seed": self.seed,
            "head_enabled": self.head_enabled,
            "agent": self.agent.state_dict(),
            "replay": self.replay.state_dict(),
            "demos": self.demos.state_dict() if self.demos is not None else None,
            "rng": self.rng.bit_generator.state,
            "torch_rng": torch.get_rng_state(),
            "progress": self.progress.__dict__.copy(),
            "policy": self._policy_payload(),
        }
        for name, payload in ((CHECKPOINT, state), (POLICY, state["policy"])):
            tmp = self.out / (name + ".tmp")
            torch.save(payload, tmp)
            os.replace(tmp, self.out / name)  # a run killed while saving keeps the old file

    def _policy_payload(self) -> dict:
        return policy_payload(self.agent, recipe=self.recipe, steps=self.progress.step,
                              seed=self.seed, head_enabled=self.head_enabled,
                              wall_s=self.progress.wall_s)  # fmt: skip

    def load(self) -> None:
        import torch

        state = load_checkpoint(self.out / CHECKPOINT, map_location=self.agent.device)
        # through from_dict: a field added since the run began takes its default
        saved = {k: v for k, v in Config.from_dict(state["config"]).to_dict().items()
                 if k != "total_steps"}  # fmt: skip
        if saved != {k: v for k, v in self.cfg.to_dict().items() if k != "total_steps"}:
            raise ValueError(
                f"{self.out / CHECKPOINT} was trained with another recipe; resume with the same "
                "--recipe (only --steps may change), or train into a new --out"
            )
        self.agent.load_state_dict(state["agent"])
        self.replay.load_state_dict(state["replay"])
        if self.demos is not None and state["demos"] is not None:
            self.demos.load_state_dict(state["demos"])
        self.rng.bit_generator.state = state["rng"]
        torch.set_rng_state(state["torch_rng"])
        self.progress = Progress(**state["progress"])

    # -- phases ------------------------------------------------------------------------------

    def collect_demos(self, env, checkpoint: bool = False, stop_after_phase: int | None = None):
        """Imitation of the frontier searcher: demonstrations, behaviour cloning, then DAgger
        rounds (the student drives, the teacher labels), each followed by more cloning. With
        ``checkpoint``, a checkpoint after each phase (a resumed run skips the phases done);
        ``stop_after_phase`` ends after that many phases (to test resumption). The episodes
        are played on ``env`` or, with a pool, by its Ray workers (``env`` unused, may be None):
        each draws from its own stream, so the buffer is the same either way."""
        from .actor_learner import TeachJob, teach_batch

        cfg = self.cfg
        for phase in range(self.progress.imitation_phases, cfg.dagger_rounds + 1):
            student, beta, count = None, 1.0, cfg.demo_episodes
            first = 0 if phase == 0 else cfg.demo_episodes + (phase - 1) * cfg.dagger_episodes
            if phase > 0:
                student = self._policy_payload()
                beta, count = cfg.dagger_beta**phase, cfg.dagger_episodes
            label = "demonstrations" if phase == 0 else f"DAgger round {phase}"
            jobs = [TeachJob(phase, e, episode_seed(self.seed, e, stream=1), beta)
                    for e in range(first, first + count)]  # fmt: skip
            batch = teach_batch(
                cfg, self.seed, self.head_enabled, self.env_overrides, student, jobs
            )
            for record in self._play(batch, env, label):
                record.into(self.demos)  # in episode order, whoever played them
            self._clone()
            self.progress.imitation_phases = phase + 1
            self.progress.wall_s = time.perf_counter() - self._started
            if checkpoint and phase < cfg.dagger_rounds:
                self.save()
            if stop_after_phase is not None and phase + 1 >= stop_after_phase:
                return
        self.progress.demos_done = True

    def _play(self, batch, env, label: str) -> list:
        """The batch's episodes (``Recorder``s, in job order): in this process on ``env``, or
        on the Ray workers of ``self.pool``."""
        from .workers import run_batches

        if self.pool is not None:
            outcome = run_batches([batch], self.pool, self.progress_bar, desc=label)
            if outcome.rerun:
                from .evaluate import report_rerun

                report_rerun(outcome.rerun)
            return outcome.results[0]
        built = batch.setup.build(env)  # the trainer's env, kept all run
        return [batch.play(built, job) for job in self._bar(batch.jobs, label)]

    def _clone(self) -> None:
        for _ in self._bar(range(self.cfg.bc_pretrain_updates), "behaviour cloning"):
            self.agent.update_bc(self.demos.sample(self.rng, self.cfg.batch_size), self.rng)

    def sample(self):
        cfg = self.cfg
        if self.demos is None or cfg.demo_fraction <= 0:
            return self.replay.sample(self.rng, cfg.batch_size)
        n_demo = int(round(cfg.batch_size * cfg.demo_fraction))
        online = self.replay.sample(self.rng, cfg.batch_size - n_demo)
        return concat_batches(online, self.demos.sample(self.rng, n_demo))

    def run(self, stop_at_step: int | None = None, stop_after_phase: int | None = None) -> Progress:
        """Train to ``total_steps``; ``stop_at_step`` ends early at the first checkpoint after it,
        ``stop_after_phase`` after that many imitation phases (both to test resumption)."""
        from torch.utils.tensorboard import SummaryWriter

        cfg = self.cfg
        # with a pool the workers own the envs that play; this process only evaluates
        env = (
            None if self.pool else make_env(cfg, self.seed, self.head_enabled, **self.env_overrides)
        )
        writer = SummaryWriter(str(self.out / "tb"), purge_step=self.progress.step or None)
        started = self._started = time.perf_counter() - self.progress.wall_s
        bar = None
        try:
            if self.demos is not None and not self.progress.demos_done:
                self.collect_demos(env, checkpoint=True, stop_after_phase=stop_after_phase)
                if not self.progress.demos_done:  # stopped between phases (a resumption test)
                    return self.progress
                self._evaluate(writer)  # the cloned policy's line (step 0) in metrics.jsonl
                self.save()
            bar = self._bar(None, "train", total=cfg.total_steps, initial=self.progress.step)
            next_checkpoint = _next_multiple(self.progress.step, cfg.checkpoint_every)
            episodes = self.episodes(env, writer, bar)
            for _ in episodes:
                self.progress.wall_s = time.perf_counter() - started
                if self.progress.step >= next_checkpoint or self.progress.step >= cfg.total_steps:
                    self.save()
                    next_checkpoint = _next_multiple(self.progress.step, cfg.checkpoint_every)
                    if stop_at_step is not None and self.progress.step >= stop_at_step:
                        break
            episodes.close()  # with a pool: ends the rollout actors
        finally:
            if bar is not None:
                bar.close()
            writer.close()
            if env is not None:
                env.close()
            if self._eval_env is not None:
                self._eval_env.close()
                self._eval_env = None
        return self.progress

    def episodes(self, env, writer, bar):
        """The SAC phase, a generator yielding after each episode the learner took in: played
        in this process on ``env``, or by the pool's rollout actors (``actor_learner.py``)."""
        if self.pool is None:
            return self._serial_episodes(env, writer, bar)
        from .actor_learner import remote_episodes

        return remote_episodes(self, self.pool, writer, bar)

    def _serial_episodes(self, env, writer, bar):
        """The SAC phase in this process: one episode after the other, yielding after each."""
        while self.progress.step < self.cfg.total_steps:
            self._episode(env, writer, bar)
            yield

    def _episode(self, env, writer, bar) -> None:
        """One training episode (it ends early when ``total_steps`` is reached)."""
        cfg, p = self.cfg, self.progress
        obs, info = env.reset(seed=episode_seed(self.seed, p.episode))
        memory = memory_builder(self.cfg)
        packed = memory(obs, info, None)
        self.replay.add_reset(newest_frame(obs, cfg), obs["mask"], obs["head"], memory=packed)
        episode_return, done = 0.0, False
        action = np.zeros(5, np.float32)
        while not done and p.step < cfg.total_steps:
            if p.step < cfg.learning_starts:
                action = self.rng.uniform(-1, 1, 5).astype(np.float32)
            else:
                action = self.agent.act(network_obs(obs, cfg, packed, action), deterministic=False)
            obs, reward, terminated, truncated, info = env.step(action)
            packed = memory(obs, info, action)
            self.replay.add_step(action, reward, terminated, newest_frame(obs, cfg), obs["mask"],
                                 obs["head"], memory=packed)  # fmt: skip
            episode_return += float(reward)
            done = terminated or truncated
            self._after_step(writer, bar)
        self._episode_end(done, episode_return, bool(info.get("success", False)), writer, bar)

    def learn_episode(self, record, writer, bar) -> None:
        """An episode a rollout actor played (a ``Recorder``): each step into the replay, then
        what the serial loop does after a step; cut short at ``total_steps``."""
        cfg, p = self.cfg, self.progress
        self.replay.add_reset(*record.reset)
        taken = 0
        for step in record.steps:
            if p.step >= cfg.total_steps:
                break
            self.replay.add_step(**step)
            taken += 1
            self._after_step(writer, bar)
        self._episode_end(taken == len(record.steps), record.ret, record.success, writer, bar)

    def _after_step(self, writer, bar) -> None:
        """Count the step; the update, the losses' scalars and the evaluation that are due."""
        cfg, p = self.cfg, self.progress
        p.step += 1
        bar.update(1)
        if p.step >= cfg.learning_starts and p.step % cfg.update_every == 0:
            # the actor steps every second update: keep each loss's latest value for logging
            self._stats.update(self.agent.update(self.sample(), self.rng))
            if p.step % cfg.log_every == 0:
                for k, v in self._stats.items():
                    writer.add_scalar(f"train/{k}", v, p.step)
        if p.step % cfg.eval_every == 0:
            self._evaluate(writer)

    def _episode_end(self, done: bool, episode_return: float, success: bool, writer, bar) -> None:
        p = self.progress
        p.episode += 1
        if done:
            p.finished += 1
            p.successes += int(success)
            writer.add_scalar("episode/return", episode_return, p.step)
            writer.add_scalar("episode/success", float(success), p.step)
            bar.set_postfix(ep=p.episode, success=f"{p.successes / max(1, p.finished):.2f}")

    def _evaluate(self, writer) -> None:
        """Deterministic evaluation on fixed scenarios (1.65 m, no-cabinets); one metrics line."""
        from .evaluate import evaluate_env
        from .policy import LearnedPolicy

        if self._eval_env is None:  # kept for the whole run: building the homes is the slow part
            settings = dict(randomize_height=False, camera_height=1.65, height_noise=0.0,
                            placement="no-cabinets")  # fmt: skip
            self._eval_env = make_env(self.cfg, self.seed, self.head_enabled,
                                      **{**self.env_overrides, **settings})  # fmt: skip
        policy = LearnedPolicy(self._policy_payload(), device=str(self.agent.device))
        summary = evaluate_env(self._eval_env, policy, self.cfg.eval_episodes, seed=10_000,
                               progress=False)  # fmt: skip
        for k in ("success_rate", "spl", "mean_steps", "collisions_per_episode"):
            writer.add_scalar(f"eval/{k}", summary[k], self.progress.step)
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.out / "metrics.jsonl", "a") as f:
            f.write(json.dumps({"step": self.progress.step, **summary}) + "\n")

    def _bar(self, iterable, desc: str, **kwargs):
        from tqdm import tqdm

        return tqdm(
            iterable, desc=desc, disable=not self.progress_bar, dynamic_ncols=True, **kwargs
        )


def _next_multiple(step: int, every: int) -> int:
    return (step // every + 1) * every


def train(cfg: Config, out: str | Path, *, recipe: str = "custom", seed: int = 0,
          device: str = "cpu", resume: bool = False, head_enabled: bool = True,
          progress_bar: bool = True, env_overrides: dict | None = None,
          pool=None) -> Progress:  # fmt: skip
    """Train a policy into ``out`` (see the module docstring); ``resume`` continues a run.
    ``pool`` (a ``workers.Pool``): episodes played by Ray workers (actor_learner.py)."""
    trainer = Trainer(cfg, out, recipe=recipe, seed=seed, device=device, head_enabled=head_enabled,
                      progress_bar=progress_bar, env_overrides=env_overrides, pool=pool)  # fmt: skip
    if resume:
        if not (Path(out) / CHECKPOINT).is_file():
            raise FileNotFoundError(f"--resume: no {CHECKPOINT} in {out}; start without --resume")
        trainer.load()
    return trainer.run()
