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
) -> list[FullBodyResult]:
    """Run every episode of ``run``; ``on_episode(label)`` is called after each one.

    Every method meets the same scenarios (SearchEnv's scene, target and start per seed, at a
    fixed height with no vertical noise) at the character's camera height, so the methods differ
    only in how the body gets there.
    """
    env = _search_env(run)
    body_envs = {  # abstract:LIMITS: the abstract model given each character's body (limits)
        (c, m): _search_env(run, abstract_body(generators[c], limits=body_limits(m.partition(":")[2])))
        for c in run.characters for m in run.methods if m.startswith("abstract:")
    }  # fmt: skip
    results = []
    for character in run.characters:
        for method in run.methods:
            kind, config = run.specs[method]
            for seed in run.seeds:
                gen = generators[character]
                on = body_envs.get((character, method), env)
                on.camera_height = gen.camera_height  # every method at the character's height
                if config is None:
                    result = run_abstract_episode(on, policies[kind], seed, run.max_steps, method)
                    result.character = character
                else:
                    result = run_episode(
                        on, policies[kind], gen, config, seed, method, run.max_steps,
                        run.imagine_with_copies, run.sidesteps,
                    )  # fmt: skip
                results.append(result)
                if on_episode is not None:
                    on_episode(f"{character} {method} seed {seed}")
    return results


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
