"""The abstract body the searchers act with: its action, its limits, and what it senses of itself.

Every searcher (the baselines, the planner teacher, the learned policies, the executor) turns its
decisions into the abstract agent's normalised action ``[dx, dy, dyaw, dtilt, dpan]`` in
[-1, 1]; the per-step scale and the head's range come from ``sim.agent.AgentConfig``'s defaults,
so a searcher and the body it drives cannot disagree about them. The readers below turn
``info["body"]`` (a ``sim.body_sense.BodySense``) into the abstract state a searcher's map
integrates a frame at, and into the move its map should record.
"""

from __future__ import annotations

import math

import numpy as np

from egoseek.sim.agent import ACTION_SIZE, AgentConfig, wrap_angle
from egoseek.sim.body_sense import BodySense

from .checkpoint import PolicyError

_AGENT = AgentConfig()

ACTION_DIM = ACTION_SIZE
"""Length of an action: ``[dx, dy, dyaw, dtilt, dpan]``."""
MAX_STEP = np.array(_AGENT.max_step, np.float64)
"""What an action of +-1 asks for per step, each dimension (m, m, rad, rad, rad)."""
TILT_LIMITS = tuple(_AGENT.tilt_limits)
"""Head pitch range (rad, up positive)."""
PAN_LIMITS = tuple(_AGENT.pan_limits)
"""Head yaw range relative to the body (rad, left positive)."""


def sensed_state(
    obs: dict, info: dict | None, who: str = "this policy"
) -> tuple[BodySense, np.ndarray]:
    """``(BodySense, state)``: what ``info["body"]`` says of the body, and the abstract state
    ``[x, y, yaw, height, tilt, pan]`` a memory integrates this frame at (odometry, nominal
    camera height, the observation's head angles); a PolicyError when there is none."""
    body = None if info is None else info.get("body")
    if not isinstance(body, BodySense):
        raise PolicyError(
            f"{who} keeps a map and needs odometry: pass info={{'body': BodySense(odometry=[x, y, "
            "yaw], camera_height=h)}} to act() (SearchEnv's info has it)"
        )
    return body, body.state(obs["head"])


def read_body_info(memory, body: BodySense, state: np.ndarray, asked: np.ndarray) -> np.ndarray:
    """What a searcher keeping ``memory`` (an ``EgoMemory``) takes from ``body``
    (``LearnedPolicy.prepare`` says why): ``body_radius`` goes to the path hint, and the last
    move to record is what odometry says the body did since the memory's last state
    (``action_from_odometry``, unless ``blocked``), else the ``asked`` one."""
    if body.body_radius is not None:
        memory.body_radius = float(body.body_radius)
    from_odometry = body.action_from_odometry and not body.blocked
    if from_odometry and memory.last_state is not None:
        return executed_action(memory.last_state, state)
    return asked


def executed_action(previous: np.ndarray, state: np.ndarray) -> np.ndarray:
    """The normalised action ``[dx, dy, dyaw, dtilt, dpan]`` that moves the abstract body from
    state ``previous`` to ``state`` (``[x, y, yaw, height, tilt, pan]``), clipped to [-1, 1]."""
    previous, state = np.asarray(previous, np.float64), np.asarray(state, np.float64)
    dx, dy = state[:2] - previous[:2]
    c, s = math.cos(previous[2]), math.sin(previous[2])
    dyaw = wrap_angle(state[2] - previous[2])
    delta = np.array([c * dx + s * dy, -s * dx + c * dy, dyaw, *(state[4:6] - previous[4:6])])
    return np.clip(delta / MAX_STEP, -1.0, 1.0).astype(np.float32)
