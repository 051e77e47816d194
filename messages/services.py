"""Request/reply pairs for the replanner's services: render, act, generate."""

from __future__ import annotations

import numpy as np

from .core import Message, NDArray, message, ndarray


@message("egoseek/RenderRequest")
class RenderRequest(Message):
    """Render the camera at an abstract state (see pipeline.STATE_COLUMNS)."""

    x: float
    y: float
    yaw: float
    height: float
    tilt: float = 0.0
    pan: float = 0.0


@message("egoseek/RenderReply")
class RenderReply(Message):
    depth: NDArray = ndarray("float32", (None, None))
    mask: NDArray = ndarray("uint8", (None, None))
    camera_pose: NDArray = ndarray("float64", (4, 4))


@message("egoseek/ActRequest")
class ActRequest(Message):
    """A policy observation: depth history ``[K, H, W]`` (newest first), mask features, head.

    For a policy with memory (a map of where it has looked), also the odometry ``state``
    ``[x, y, yaw, height, tilt, pan]`` the newest frame was seen from (empty: none), the
    ``episode`` (a new number starts a new memory) and ``imagine``: ``""`` for a real
    observation (it enters the memory), ``"start"`` for the first step of an imagined rollout (a
    copy of the memory is taken) and ``"continue"`` for the rollout's next steps (the copy
    goes on; the real memory never sees imagined frames). ``blocked``: the body has not moved for
    a few cycles although its plan asked it to (the replanner's bumper,
    ``ReplannerConfig.stuck_cycles``): the memory marks an obstacle ahead. ``body_radius``: the
    radius (m) of the body being driven, when wider than the abstract agent's (fetch's base):
    the memory's path hint keeps its clearance; 0 = the policy's own. ``sidesteps``: the body
    can step sideways (False: fetch's base; the plans drop sideways moves, so the policy plans
    turns and forward steps).
    """

    depth: NDArray = ndarray("float32", (None, None, None))
    mask_features: NDArray = ndarray("float32", (None,))
    tilt: float = 0.0
    pan: float = 0.0
    deterministic: bool = True
    state: NDArray = ndarray("float64", (None,), default=np.zeros(0))
    episode: int = 0
    imagine: str = ""
    blocked: bool = False
    body_radius: float = 0.0
    sidesteps: bool = True


@message("egoseek/ActReply")
class ActReply(Message):
    action: NDArray = ndarray("float32", (5,))


@message("egoseek/GenerateRequest")
class GenerateRequest(Message):
    """Ask the motion generator to follow ``states[T+1, 6]`` and return its first ``M`` poses."""

    states: NDArray = ndarray("float64", (None, 6))
    M: int = 1
    reset: bool = False  # start the character afresh at states[0]


@message("egoseek/GenerateReply")
class GenerateReply(Message):
    """``roots[M, 4]`` (x, y, yaw, camera height), ``joints[M, J, 3]`` world positions."""

    roots: NDArray = ndarray("float64", (None, 4))
    joints: NDArray = ndarray("float32", (None, None, 3))
    contacts: NDArray = ndarray("float32", (None, None))
    joint_names: list[str] = ()
