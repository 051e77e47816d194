"""The training env and what an episode of training writes: shared by the serial loop
(``train.py``) and the Ray workers (``actor_learner.py``)."""

from __future__ import annotations

import numpy as np

from .policy import preprocess_depth
from .sac_config import Config

TRAIN_PLACEMENT = "everywhere"  # section 6.1: targets on any surface, cabinets included


def episode_seed(seed: int, episode: int, stream: int = 0) -> int:
    """The reset seed of training episode ``episode`` (independent of interruptions);
    ``stream`` 1 numbers the demonstration episodes, 2 the actor-learner's (actor_learner.py)."""
    return int(np.random.SeedSequence([seed, stream, episode]).generate_state(1)[0])


def make_env(cfg: Config, seed: int, head_enabled: bool = True, **overrides):
    """A SearchEnv at the recipe's frame size with the paper's training randomisation."""
    from egoseek.sim import SearchEnv

    kwargs = dict(
        scene=list(range(cfg.train_homes)),
        scene_cache=cfg.train_homes,
        image_size=cfg.image_size,
        history=cfg.history,
        placement=TRAIN_PLACEMENT,
        randomize_height=True,
        head_enabled=head_enabled,
        seed=seed,
        max_steps=cfg.max_steps,
    )
    kwargs.update(overrides)
    return SearchEnv(**kwargs)


def newest_frame(obs: dict, cfg: Config) -> np.ndarray:
    """The uint8 frame the replay stores for an observation (its newest depth frame)."""
    return preprocess_depth(np.asarray(obs["depth"][:1]), cfg.image_size, cfg.pool)[0]


def memory_builder(cfg: Config):
    """A fresh per-episode memory for a replay: ``(obs, info, last action) -> (packed map,
    vector)``, or ``-> None`` when the recipe has no memory."""
    if not cfg.memory_size:
        return lambda obs, info, last_action: None
    from .memory import EgoMemory

    builder = EgoMemory.for_config(cfg)

    def observe(obs, info, last_action):
        state = info["body"].state(obs["head"])
        packed = builder.observe(obs["depth"][0], obs["mask"], state, last_action)
        return packed, builder.vector.copy()

    return observe
