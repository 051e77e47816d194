"""Policies behind one interface, and the checkpoint format of a trained one.

```python
policy = load_policy("search" | "path/to/policy.pt" | "random" | "noisy" | "frontier")
policy.reset(info)                       # info from env.reset (only ``frontier`` needs it)
action = policy.act(obs, deterministic=True, info=info)   # float32 [5] in [-1, 1]
```

A trained policy file (``policy.pt``, written by ``egoseek train`` next to its checkpoint) is a
``torch.save`` dict: ``format`` (``egoseek-policy/1``), ``config`` (the recipe, ``Config.to_dict``),
``actor`` (the actor's state dict, conv layers included), ``head_enabled``, ``recipe``, ``steps``,
``seed`` and ``wall_s``. Depth of any square size is accepted: it is resized to the recipe's
``image_size`` (which keeps the 90 degree field of view), pooled, quantised to uint8 as in the
replay buffer, and centre-cropped.

A recipe with ``memory_size`` keeps an egocentric map (memory.py) across the calls of one episode:
it needs ``info["body"]`` (a ``sim.body_sense.BodySense``: odometry, camera height) at every
``act`` and forgets at ``reset``. ``fork()`` gives
a copy with the same weights and its own copy of the memory (the replanner imagines with it).
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from .baselines import NoisyPolicy, RandomPolicy
from .body import read_body_info, sensed_state
from .checkpoint import PolicyError, UnsafeCheckpointError, load_checkpoint
from .replay import center_crop, resize_depth, to_uint8
from .teachers import TEACHERS, make_teacher

POLICY_FORMAT = "egoseek-policy/1"
POLICIES = Path(__file__).parent / "policies"
DEFAULT_POLICY = POLICIES / "search.pt"
"""The shipped policy: the learned searcher (policies/search.md), ``search``; ``default`` is
another name for it."""
SHIPPED = ("search-nohead", "planner-clone")
"""The other policies shipped beside it, ``POLICIES / NAME.pt``: the searcher's head-locked
ablation, and the behaviour-cloned ``planner`` that was the default before it
(policies/planner-clone.md)."""
BASELINES = ("random", "noisy", *TEACHERS)


def preprocess_depth(depth: np.ndarray, image_size: int, pool: int) -> np.ndarray:
    """float depth ``[K, S, S]`` in [0, 1] -> uint8 ``[K, image_size // pool, ...]``."""
    depth = np.asarray(depth, np.float32)
    if depth.ndim != 3 or depth.shape[1] != depth.shape[2]:
        raise PolicyError(f"depth must be [K, S, S] (square frames), got shape {depth.shape}")
    depth = resize_depth(depth, image_size)
    if pool > 1:
        k, s, _ = depth.shape
        f = s // pool
        depth = depth[:, : f * pool, : f * pool].reshape(k, f, pool, f, pool).mean(axis=(2, 4))
    return to_uint8(depth)


class LearnedPolicy:
    """A trained SAC(+CURL) actor; deterministic ``act`` uses the mean action."""

    name = "learned"

    def __init__(self, payload: dict, device: str = "cpu", source: str = ""):
        import torch

        from .sac_config import Config
        from .sac_curl import Actor, Encoder

        self.config = Config.from_dict(payload["config"])
        self.meta = {k: v for k, v in payload.items() if k not in ("actor", "config")}
        self.source = source
        self.head_enabled = bool(payload.get("head_enabled", True))
        self.device = torch.device(device)
        encoder = Encoder(self.config)
        convs = (encoder.convs, encoder.memory_convs)
        self.actor = Actor(self.config, convs).to(self.device).eval()
        self.actor.load_state_dict(payload["actor"])
        self.generator = torch.Generator(device=self.device).manual_seed(
            int(payload.get("seed", 0))
        )
        self.memory = None
        if self.config.memory_size:
            from .memory import EgoMemory

            self.memory = EgoMemory.for_config(self.config)
        self.last_action = np.zeros(5, np.float32)  # what was executed last (the trainer sets it)
        self.zeroed: frozenset[str] = frozenset()  # network inputs zeroed (learning/ablation.py)

    @property
    def input_names(self) -> tuple[str, ...]:
        """The network's inputs, by the names ``egoseek eval --zero-input`` takes."""
        return network_input_names(self.config)

    @property
    def needs_state(self) -> bool:
        """True when ``act`` needs ``info["body"]`` (a recipe with memory)."""
        return self.memory is not None

    def fork(self) -> LearnedPolicy:
        """A copy sharing the weights, with its own copy of the memory and last action."""
        twin = copy.copy(self)
        twin.memory = copy.deepcopy(self.memory)
        twin.last_action = self.last_action.copy()
        twin.generator = torch_generator_copy(self.generator)
        return twin

    @property
    def image_size(self) -> int:
        """The frame size the recipe was trained on (evaluate renders at this size)."""
        return self.config.image_size

    @classmethod
    def load(cls, path: str | Path, device: str = "cpu") -> LearnedPolicy:
        path = Path(path)
        if not path.is_file():
            raise PolicyError(f"policy file {path} does not exist")
        try:
            payload = load_checkpoint(path, map_location=device)
        except UnsafeCheckpointError as exc:
            raise PolicyError(str(exc)) from None
        except Exception as exc:  # noqa: BLE001 - any unreadable file gets the same advice
            raise PolicyError(
                f"{path} is not a torch file ({exc}); pass a policy.pt from `egoseek train`"
            ) from exc
        if isinstance(payload, dict) and "policy" in payload and "format" not in payload:
            payload = payload["policy"]  # a training checkpoint holds the policy too
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        from .goal_policy import GOAL_POLICY_FORMAT, load_goal_policy

        if found == GOAL_POLICY_FORMAT:
            return load_goal_policy(payload, str(path), device=device)
        if found != POLICY_FORMAT:
            raise PolicyError(
                f"{path} is not an egoseek policy (expected format {GOAL_POLICY_FORMAT!r} or "
                f"{POLICY_FORMAT!r}, found {found!r}); pass the policy.pt that `egoseek train` "
                "writes"
            )
        return cls(payload, device=device, source=str(path))

    def reset(self, info: dict | None = None) -> None:
        if self.memory is not None:
            self.memory.reset()
        self.last_action = np.zeros(5, np.float32)

    def prepare(self, obs: dict, info: dict | None = None) -> dict[str, np.ndarray]:
        """The network's observation (``network_obs``), the memory updated with this frame.

        ``info["body"]`` (a ``BodySense``) gives the odometry the map is built with. Its
        ``action_from_odometry`` (a body that is not the abstract agent: a character in
        the full-body loop, a robot): take the last action to be what the body did between the
        last two calls' states, not what was asked. Fetch cannot side-step and a gait lags its
        plan, so comparing the asked move with odometry would report blocked moves that were
        not, and map obstacles where there are none. ``blocked`` (the replanner's
        bumper: the body has not moved for a few cycles although asked to) keeps the asked move
        instead, so the memory marks the obstacle ahead as the abstract agent's would.
        ``body_radius`` (metres; a body wider than the abstract agent's ``BODY_RADIUS``, such
        as fetch's base, ``FetchConfig.body_radius``): the memory's path hint keeps that body's
        clearance, so it does not lead into gaps only the abstract agent fits through."""
        memory = None
        if self.memory is not None:
            body, state = sensed_state(obs, info, self.source or "(in memory)")
            self.last_action = read_body_info(self.memory, body, state, self.last_action)
            packed = self.memory.observe(obs["depth"][0], obs["mask"], state, self.last_action)
            memory = (packed, self.memory.vector.copy())
        prepared = network_obs(obs, self.config, memory, self.last_action)
        return zero_network_inputs(prepared, self.zeroed) if self.zeroed else prepared

    def act(self, obs: dict, deterministic: bool = True, info: dict | None = None) -> np.ndarray:
        import torch

        from .sac_curl import obs_tensors

        o = obs_tensors(self.prepare(obs, info), self.device)
        with torch.no_grad():
            if deterministic:
                action = self.actor.mean_action(o)
            else:
                action = self.actor(o, self.generator)[1]
        self.last_action = action[0].cpu().numpy().astype(np.float32)
        return self.last_action.copy()


def network_obs(obs: dict, cfg, memory: tuple[np.ndarray, np.ndarray] | None = None,
                last_action: np.ndarray | None = None) -> dict[str, np.ndarray]:  # fmt: skip
    """What the networks take for one env observation under recipe ``cfg``: the cropped uint8
    depth stack, mask features, head, and (recipes with them) the packed map and its vector
    (``memory``) and the last action."""
    depth = preprocess_depth(obs["depth"], cfg.image_size, cfg.pool)
    if depth.shape[0] != cfg.history:
        raise PolicyError(f"depth history must have {cfg.history} frames, got {depth.shape[0]}")
    prepared = {
        "depth": center_crop(depth, cfg.crop_size),
        "mask": np.asarray(obs["mask"], np.float32),
        "head": np.asarray(obs["head"], np.float32),
    }
    if memory is not None:
        prepared["memory"], prepared["memory_vector"] = memory
    if cfg.previous_action:
        prepared["prev_action"] = last_action
    return prepared


VECTOR_PARTS = {"target": slice(0, 4), "blocked": slice(4, 5), "hint": slice(5, 9)}
"""Where each named part of the memory's vector sits (memory.VECTOR, then memory.PLANNER)."""


def network_input_names(cfg) -> tuple[str, ...]:
    """The names of the inputs a recipe's network has (``--zero-input``)."""
    names = ["depth", "mask", "head"]
    if cfg.memory_size:
        names += ["map", "target", "blocked"] + (["hint"] if cfg.memory_planner else [])
    if cfg.previous_action:
        names.append("prev_action")
    return tuple(names)


def zero_network_inputs(prepared: dict[str, np.ndarray], names) -> dict[str, np.ndarray]:
    """``network_obs``'s output with the named inputs zeroed."""
    out = dict(prepared)
    keys = {"depth": "depth", "mask": "mask", "head": "head", "map": "memory",
            "prev_action": "prev_action"}  # fmt: skip
    for name in names:
        if name in VECTOR_PARTS:
            vector = out["memory_vector"].copy()
            vector[VECTOR_PARTS[name]] = 0.0
            out["memory_vector"] = vector
        else:
            out[keys[name]] = np.zeros_like(out[keys[name]])
    return out


def policy_payload(
    agent, *, recipe: str, steps: int, seed: int, head_enabled: bool, wall_s: float
) -> dict:
    """What ``policy.pt`` holds (see the module docstring)."""
    return {
        "format": POLICY_FORMAT,
        "config": agent.cfg.to_dict(),
        "actor": {k: v.detach().cpu().clone() for k, v in agent.actor.state_dict().items()},
        "recipe": recipe,
        "steps": int(steps),
        "seed": int(seed),
        "head_enabled": bool(head_enabled),
        "wall_s": float(wall_s),
    }


def no_default_message() -> str:
    return (
        f"no shipped policy at {DEFAULT_POLICY}: train one with "
        "`egoseek train --recipe search --out runs/search`, then pass "
        f"`--policy runs/search/policy.pt` (or copy it to {DEFAULT_POLICY} with a model card "
        "beside it)"
    )


def load_policy(name: str | Path, device: str = "cpu", seed: int | None = None):
    """``search`` (the shipped policy: the learned searcher, goal_policy.py; ``default`` is
    another name for it), ``search-nohead`` (its head-locked ablation), ``planner-clone`` (the
    CPU recipe's behaviour-cloned ``planner``, the default before ``search``), a path to a
    ``policy.pt``, or a baseline: ``random``, ``noisy``, ``frontier``
    (``frontier-simple``: no head scan while walking, no side-steps), ``planner`` (the CPU
    recipe's teacher, planner_teacher.py; ``planner-forward``: it without side-steps).

    ``noisy`` wraps the shipped policy; ``noisy:PATH`` wraps the policy at PATH (or named PATH).
    """
    name = str(name)
    if name == "random":
        return RandomPolicy(seed)
    if name in TEACHERS:
        return make_teacher(name)
    if name == "noisy" or name.startswith("noisy:"):
        inner = name.partition(":")[2] or "search"
        return NoisyPolicy(load_policy(inner, device=device), seed)
    if name in ("search", "default"):
        if not DEFAULT_POLICY.is_file():
            raise PolicyError(no_default_message())
        return LearnedPolicy.load(DEFAULT_POLICY, device=device)
    if name in SHIPPED:
        path = POLICIES / f"{name}.pt"
        if not path.is_file():
            recipe = "search --no-head" if name == "search-nohead" else "cpu"
            raise PolicyError(f"no shipped {name} at {path}: train one with "
                              f"`egoseek train --recipe {recipe} --out runs/{name}`")  # fmt: skip
        return LearnedPolicy.load(path, device=device)
    path = Path(name)
    if not path.exists():
        raise PolicyError(
            f"unknown policy {name!r}: use search (or default), search-nohead, planner-clone, "
            "random, noisy, frontier, planner or a path to a policy.pt"
        )
    if path.is_dir():
        path = path / "policy.pt"
    return LearnedPolicy.load(path, device=device)


def torch_generator_copy(generator):
    """A torch Generator in the same state as ``generator``."""
    import torch

    twin = torch.Generator(device=generator.device)
    twin.set_state(generator.get_state())
    return twin
