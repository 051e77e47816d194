"""Input ablations: run a policy with some of its inputs zeroed (``egoseek eval --zero-input``).

A trained policy zeroes inputs *of its network*: the map and any memory are still built from
the real frames and odometry, only what the network is given is zeroed, so a row shows what the
network's decisions use. A policy without a network (``planner``, ``frontier``, ``random``) has
its observation zeroed before it acts: ``depth``, ``mask``, ``head`` (the observation's entries)
and ``odometry`` (``info["body"]`` says the body never moved).

``input_names(policy)`` lists what a policy can have zeroed; ``zero_inputs(policy, names)``
returns the policy to evaluate (the same object for a trained policy, a wrapper otherwise).
"""

from __future__ import annotations

import dataclasses

import numpy as np

OBSERVATION_INPUTS = ("depth", "mask", "head", "odometry")
"""What any searcher observes: SearchEnv's observation and the body's odometry."""


def input_names(policy) -> tuple[str, ...]:
    """The inputs ``zero_inputs`` can zero for ``policy``."""
    names = getattr(policy, "input_names", None)
    if names is not None:
        return tuple(names)
    inner = getattr(policy, "inner", None)  # noisy search: its trained policy's inputs
    if inner is not None and getattr(inner, "input_names", None) is not None:
        return tuple(inner.input_names)
    return OBSERVATION_INPUTS


def parse_names(text: str) -> tuple[str, ...]:
    """``"depth,map"`` -> ``("depth", "map")`` (empty entries dropped)."""
    return tuple(name.strip() for name in str(text).split(",") if name.strip())


def zero_inputs(policy, names: tuple[str, ...] | list[str]):
    """``policy`` with ``names`` zeroed; a ValueError naming the policy's inputs for an unknown
    name."""
    names = tuple(names)
    if not names:
        return policy
    known = input_names(policy)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(
            f"--zero-input {','.join(unknown)}: {getattr(policy, 'name', 'this policy')} has no "
            f"such input; its inputs are {', '.join(known)}"
        )
    target = policy if getattr(policy, "input_names", None) is not None else None
    if target is None and getattr(getattr(policy, "inner", None), "input_names", None) is not None:
        target = policy.inner
    if target is not None:
        target.zeroed = frozenset(names)
        return policy
    return ZeroedObservation(policy, names)


class ZeroedObservation:
    """A policy without a network, acting on an observation with ``names`` zeroed."""

    def __init__(self, policy, names: tuple[str, ...]):
        self.policy, self.names = policy, frozenset(names)
        self.name = getattr(policy, "name", "policy")
        self.head_enabled = getattr(policy, "head_enabled", True)

    def reset(self, info: dict | None = None) -> None:
        self.policy.reset(info)

    def reseed(self, episode_seed: int) -> None:
        """Passed on to the wrapped policy (``RandomPolicy.reseed``)."""
        reseed = getattr(self.policy, "reseed", None)
        if callable(reseed):
            reseed(episode_seed)

    def act(self, obs: dict, deterministic: bool = True, info: dict | None = None) -> np.ndarray:
        obs = {k: np.zeros_like(v) if k in self.names else v for k, v in obs.items()}
        if "odometry" in self.names and info is not None and "body" in info:
            body = dataclasses.replace(info["body"], odometry=np.zeros(3))
            info = {**info, "body": body}
        return self.policy.act(obs, deterministic=deterministic, info=info)
