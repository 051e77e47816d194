"""The full-body evaluation's driver (section 6.4): every character x method x seed.

``egoseek eval-fullbody`` parses its arguments into a :class:`FullBodyRun`, builds the generators
and policies, and calls :func:`run_fullbody`; the episodes themselves are
:func:`~egoseek.motion.evaluate.run_episode` (a character with online replanning) and
:func:`~egoseek.motion.evaluate.run_abstract_episode` (the abstract model alone). It lives in the
library, not in the CLI, so that a script or a test runs the same evaluation the command does.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from .base import MotionGenerator
from .evaluate import (
    FullBodyResult,
    abstract_body,
    body_limits,
    run_abstract_episode,
    run_episode,
)
from .replanner import ReplannerConfig


@dataclass(frozen=True)
class FullBodyRun:
    """What one evaluation runs: the jobs (characters x methods), the seeds and the scenario.

    ``specs`` maps each method string to ``parse_method``'s ``(policy kind, config)``; a config
    of None is the abstract model. ``scene`` is SearchEnv's (seeds or a mesh file).
    """

    characters: tuple[str, ...]
    methods: tuple[str, ...]
    specs: Mapping[str, tuple[str, ReplannerConfig | None]]
    seeds: range
    scene: object
    placement: str
    max_steps: int
    sidesteps: bool | None = None  # None: unless the character cannot (fetch)
    imagine_with_copies: bool = False

    @property
    def episodes(self) -> int:
        """How many episodes :func:`run_fullbody` runs in all."""
        return len(self.characters) * len(self.methods) * len(self.seeds)


def run_fullbody(
    run: FullBodyRun,
    generators: Mapping[str, MotionGenerator],
    policies: Mapping[str, object],
    on_episode: Callable[[str], None] | None = None,
    pool=None,
) -> list[FullBodyResult]:
    """Run every episode of ``run``; ``on_episode(label)`` is called after each one (in this
    process; with ``pool``, a ``learning.workers.Pool``, every episode is a Ray task and a
    progress bar counts them instead).

    Every method meets the same scenarios (SearchEnv's scene, target and start per seed, at a
    fixed height with no vertical noise) at the character's camera height, so the methods differ
    only in how the body gets there.
    """
    from egoseek.learning.evaluate import report_rerun
    from egoseek.learning.workers import Batch, run_batches

    batches = [
        Batch(JobSetup(run, c, m, generators[c], policies[run.specs[m][0]]), play_job, run.seeds)
        for c in run.characters
        for m in run.methods
    ]
    if pool is not None:
        outcome = run_batches(batches, pool, desc="eval-fullbody")
        if outcome.rerun:
            report_rerun(outcome.rerun)
        return [r for results in outcome.results for r in results]
    results = []
    for batch in batches:
        job = batch.setup()
        for seed in batch.jobs:
            results.append(play_job(job, seed))
            if on_episode is not None:
                on_episode(f"{job.character} {job.method} seed {seed}")
    return results


@dataclass(frozen=True)
class Job:
    """One character x method, built: its env, generator, policy and replanner config."""

    character: str
    method: str
    env: object
    generator: MotionGenerator
    policy: object
    config: ReplannerConfig | None
    run: FullBodyRun

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class JobSetup:
    """Builds a :class:`Job` (picklable: a Ray worker builds it once for all its seeds)."""

    run: FullBodyRun
    character: str
    method: str
    generator: MotionGenerator
    policy: object

    def __call__(self) -> Job:
        body = None  # abstract:LIMITS: the abstract model given the character's body (limits)
        if self.method.startswith("abstract:"):
            limits = body_limits(self.method.partition(":")[2])
            body = abstract_body(self.generator, limits=limits)
        env = _search_env(self.run, body)
        env.camera_height = self.generator.camera_height  # every method at the character's height
        config = self.run.specs[self.method][1]
        return Job(self.character, self.method, env, self.generator, self.policy, config, self.run)


def play_job(job: Job, seed: int) -> FullBodyResult:
    """One episode of ``job`` from its scenario seed (the policy's own randomness, the noisy
    baseline's, reseeded from it): the same whichever episodes ran before it, and where."""
    reseed = getattr(job.policy, "reseed", None)
    if callable(reseed):
        reseed(seed)
    run = job.run
    if job.config is None:
        result = run_abstract_episode(job.env, job.policy, seed, run.max_steps, job.method)
        result.character = job.character
        return result
    return run_episode(
        job.env, job.policy, job.generator, job.config, seed, job.method, run.max_steps,
        run.imagine_with_copies, run.sidesteps,
    )  # fmt: skip


def _search_env(run: FullBodyRun, agent_config=None):
    from egoseek.sim.task import SearchEnv

    return SearchEnv(
        scene=run.scene,
        placement=run.placement,
        randomize_height=False,
        height_noise=0.0,
        max_steps=run.max_steps,
        agent_config=agent_config,
    )
