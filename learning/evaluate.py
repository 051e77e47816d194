"""The paper's evaluation protocol (section 6.1) and its Table 1.

An episode is one random scenario: the agent starts at a random collision-free pose, the target
sits on a random surface (``no-cabinets`` or ``everywhere``), the camera is at a fixed height,
and the episode succeeds when the agent gets within 0.5 m of the target while seeing it, within
100 steps. The reported numbers per cell:

- ``success_rate``: the share of successful episodes;
- ``spl``: success weighted by path length (Anderson et al. 2018):
  ``mean(S_i * l_i / max(p_i, l_i))`` with ``l_i`` the geodesic shortest path
  (``info["shortest_path"]``) and ``p_i`` the path the agent walked (``info["path_length"]``);
- ``mean_steps``: the mean episode length; ``collisions_per_episode``: the mean collision count.

For evaluation the height is fixed (no per-episode randomisation, no vertical noise); scenarios
are seeded, so every policy meets the same ones.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

HEIGHTS = (0.45, 1.05, 1.65)
PLACEMENTS = ("no-cabinets", "everywhere")
HELD_OUT_SEED0 = 1000  # sim/home.py: home seeds 0-999 train, the others are held out


@dataclass
class EpisodeResult:
    success: bool
    steps: int
    spl: float
    collisions: int
    path_length: float
    shortest_path: float


def spl(success: bool, shortest: float, walked: float) -> float:
    """One episode's SPL term ``S * l / max(p, l)`` (0 for a failure)."""
    if not success or not np.isfinite(shortest):
        return 0.0
    return float(shortest / max(walked, shortest, 1e-9))


def run_episode(env, policy, seed: int, deterministic: bool = True, record=None, frame_fn=None,
                max_steps: int = 10_000) -> EpisodeResult:  # fmt: skip
    """Run one episode; with ``record`` (a FrameReplay) every step is stored as a transition."""
    obs, info = env.reset(seed=seed)
    shortest = float(info.get("shortest_path", np.nan))
    policy.reset(info)
    if record is not None:
        record.add_reset(frame_fn(obs), obs["mask"], obs["head"])
    steps, done = 0, False
    while not done and steps < max_steps:
        action = np.asarray(policy.act(obs, deterministic=deterministic, info=info), np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        if record is not None:
            record.add_step(action, reward, terminated, frame_fn(obs), obs["mask"], obs["head"])
        steps += 1
        done = terminated or truncated
    success = bool(info.get("success", False))
    walked = float(info.get("path_length", np.nan))
    return EpisodeResult(success, steps, spl(success, shortest, walked), int(info.get("collisions", 0)),
                         walked, shortest)  # fmt: skip


def summarise(results: list[EpisodeResult]) -> dict:
    """The ``eval --json`` numbers for a list of episodes."""
    n = len(results)
    if n == 0:
        raise ValueError("no episodes to summarise")
    return {
        "success_rate": float(np.mean([r.success for r in results])),
        "spl": float(np.mean([r.spl for r in results])),
        "mean_steps": float(np.mean([r.steps for r in results])),
        "collisions_per_episode": float(np.mean([r.collisions for r in results])),
        "episodes": n,
    }


def play_episode(env, policy, seed: int) -> EpisodeResult:
    """One evaluation episode from its scenario seed alone: the policy's own randomness (the
    ``random`` and ``noisy`` baselines) is reseeded from it too, so an episode's result does not
    depend on which episodes came before it, in this process or in a Ray worker."""
    reseed = getattr(policy, "reseed", None)
    if callable(reseed):
        reseed(seed)
    return run_episode(env, policy, seed=seed)


def scenario_seeds(episodes: int, seed: int = 0) -> list[int]:
    """The scenario seeds of ``episodes`` episodes of the protocol with seed ``seed``."""
    return [int(s) for s in np.random.SeedSequence(seed).generate_state(episodes)]


@dataclass(frozen=True)
class Cell:
    """What one cell's episodes need: built once per process (a Ray worker keeps it)."""

    env: object
    policy: object

    def close(self) -> None:
        self.env.close()


@dataclass(frozen=True)
class CellSetup:
    """Builds a :class:`Cell`: the policy and ``eval_env``'s keywords (picklable, for Ray)."""

    policy: object
    env_kwargs: dict

    def __call__(self) -> Cell:
        return Cell(eval_env(self.policy, **self.env_kwargs), self.policy)


def play_cell_episode(cell: Cell, seed: int) -> EpisodeResult:
    """``workers.Batch.play`` for a cell: the one episode function of both paths."""
    return play_episode(cell.env, cell.policy, seed)


def cell_batch(policy, episodes: int, **env_kwargs):
    """A ``workers.Batch`` of one cell's episodes (``env_kwargs``: ``eval_env``'s)."""
    from .workers import Batch

    seeds = scenario_seeds(episodes, env_kwargs.get("seed", 0))
    return Batch(CellSetup(policy, env_kwargs), play_cell_episode, seeds)


def evaluate_env(env, policy, episodes: int, seed: int = 0, progress: bool = True,
                 desc: str = "eval", episodes_out: list | None = None) -> dict:  # fmt: skip
    """``episodes`` seeded scenarios of ``env`` with ``policy``; the summary dict."""
    from tqdm import tqdm

    results = []
    for s in tqdm(scenario_seeds(episodes, seed), desc=desc, disable=not progress,
                  dynamic_ncols=True, leave=False):  # fmt: skip
        results.append(play_episode(env, policy, s))
    if episodes_out is not None:
        episodes_out.extend(asdict(r) for r in results)
    return summarise(results)


def eval_env(policy, *, camera_height: float, placement: str, split: str = "train", scene=None,
             homes: int = 50, seed: int = 0, odometry_noise=None):  # fmt: skip
    """The evaluation SearchEnv for one cell: fixed height, no vertical noise; the body's
    odometry noisy by ``odometry_noise`` (``sim.body_sense.OdometryNoise`` or ``(xy, yaw)``).

    ``split`` picks the homes: ``train`` (seeds ``0..homes-1``, the CPU and paper recipes train
    in these) or ``held-out`` (seeds ``1000..1000+homes-1``, never trained on); ``scene`` (a mesh
    path or a Scene) overrides it.
    """
    from egoseek.sim import SearchEnv

    if scene is not None:
        scenes = scene  # SearchEnv loads a mesh path itself
    elif split == "train":
        scenes = list(range(homes))
    elif split == "held-out":
        scenes = list(range(HELD_OUT_SEED0, HELD_OUT_SEED0 + homes))
    else:
        raise ValueError(f"split must be 'train' or 'held-out', got {split!r}")
    from egoseek.sim import AgentConfig

    head_enabled = bool(getattr(policy, "head_enabled", True))
    locked = tuple(getattr(policy, "locked_head", (0.0, 0.0)))  # where a head-locked policy looks
    agent = AgentConfig(head_enabled=head_enabled, locked_head=locked)
    return SearchEnv(scene=scenes, camera_height=camera_height, placement=placement,
                     image_size=int(getattr(policy, "image_size", 84)), history=5,
                     randomize_height=False, height_noise=0.0, head_enabled=head_enabled,
                     seed=seed, scene_cache=homes, odometry_noise=odometry_noise,
                     agent_config=agent)  # fmt: skip


def evaluate(policy, *, episodes: int = 100, camera_height: float = 1.65,
             placement: str = "no-cabinets", split: str = "train", scene=None, seed: int = 0,
             homes: int = 50, progress: bool = True, episodes_out: list | None = None,
             odometry_noise=None, pool=None) -> dict:  # fmt: skip
    """One cell of the protocol; returns the ``eval --json`` dict. With ``pool`` (a
    ``workers.Pool``) the episodes are Ray tasks; the results are the same."""
    from .workers import run_batches

    batch = cell_batch(policy, episodes, camera_height=camera_height, placement=placement,
                       split=split, scene=scene, homes=homes, seed=seed,
                       odometry_noise=odometry_noise)  # fmt: skip
    outcome = run_batches([batch], pool, progress=progress, desc=f"{placement} {camera_height} m")
    if outcome.rerun:
        report_rerun(outcome.rerun)
    if episodes_out is not None:
        episodes_out.extend(asdict(r) for r in outcome.results[0])
    return summarise(outcome.results[0])


def report_rerun(count: int) -> None:
    """Say on stderr how many episodes were played again after their worker died."""
    import sys

    plural = "episode" if count == 1 else "episodes"
    print(f"egoseek: a Ray worker died; re-ran {count} {plural} elsewhere (results unchanged)",
          file=sys.stderr)  # fmt: skip
