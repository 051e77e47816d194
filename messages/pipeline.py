"""The search pipeline's topics (docs/architecture.md, Nodes and topics).

Conventions: metres and radians; world frame Z up, floor at z = 0; ``yaw`` is the body's heading
about +Z (0 = +X); head ``pan`` is yaw relative to the body (+ = left), ``tilt`` is pitch
(+ = up). An abstract state is the row ``[x, y, yaw, height, tilt, pan]`` (STATE_COLUMNS) where
``height`` is the camera's height above the floor.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from .core import Message, NDArray, message, ndarray

STATE_COLUMNS = ("x", "y", "yaw", "height", "tilt", "pan")
ACTION_COLUMNS = ("dx", "dy", "dyaw", "dtilt", "dpan")


@message("egoseek/DepthImage")
class DepthImage(Message):
    """One egocentric frame: depth normalised to [0, 1] (1 = max range or nothing) and target mask."""

    QUEUE: ClassVar[str] = "latest"  # a subscriber acts on the newest frame, never a backlog
    stamp: float
    depth: NDArray = ndarray("float32", (None, None))
    mask: NDArray = ndarray("uint8", (None, None))
    camera_pose: NDArray = ndarray("float64", (4, 4), default=np.eye(4))  # world_from_camera
    pan: float = 0.0  # the head angles the frame was rendered from
    tilt: float = 0.0
    episode: int = 0
    step: int = 0


@message("egoseek/HeadCommand")
class HeadCommand(Message):
    """Goal angles for the pan-tilt head; ``speed`` in rad/s, 0 means the driver's default."""

    stamp: float
    pan: float
    tilt: float
    speed: float = 0.0


@message("egoseek/HeadState")
class HeadState(Message):
    """Measured head angles. ``stale`` is true when the reading could not be refreshed;
    ``clamped`` when the last command was outside the limits; ``error`` says what went wrong."""

    QUEUE: ClassVar[int] = 5  # sensor data: a few of the newest readings (ROS 2's sensor depth)
    stamp: float
    pan: float
    tilt: float
    pan_velocity: float = 0.0
    tilt_velocity: float = 0.0
    stale: bool = False
    clamped: bool = False
    hardware_error: int = 0
    error: str = ""


@message("egoseek/BodyPose")
class BodyPose(Message):
    """Where the body is: position on the floor, heading, and the camera's height."""

    stamp: float
    x: float
    y: float
    yaw: float
    height: float = 1.65
    episode: int = 0
    step: int = 0


@message("egoseek/Action")
class Action(Message):
    """The policy's action ``[dx, dy, dyaw, dtilt, dpan]`` (body frame; ACTION_COLUMNS)."""

    stamp: float
    values: NDArray = ndarray("float32", (5,))
    episode: int = 0
    step: int = 0


@message("egoseek/Plan")
class Plan(Message):
    """An abstract state trajectory ``states[T+1, 6]`` (STATE_COLUMNS) and its ``actions[T, 5]``."""

    stamp: float
    states: NDArray = ndarray("float64", (None, 6))
    actions: NDArray = ndarray("float32", (None, 5))
    plan_id: int = 0
    execute_steps: int = 1  # M: how many of the plan's steps the motion generator should execute
    episode: int = 0
    step: int = 0


@message("egoseek/CharacterPose")
class CharacterPose(Message):
    """A full-body pose: world joint positions ``joints[J, 3]`` with names and parents."""

    stamp: float
    character: str
    joints: NDArray = ndarray("float32", (None, 3))
    joint_names: list[str] = ()
    parents: NDArray = ndarray("int32", (None,), default=[])
    root: NDArray = ndarray("float64", (4,), default=[0, 0, 0, 0])  # x, y, yaw, camera height
    pan: float = 0.0
    tilt: float = 0.0
    # 1 = in contact, per contact point in the generator's foot_names order: two for fetch and
    # the biped, four for pfnn (heel and toe of each foot)
    contacts: NDArray = ndarray("float32", (None,), default=[])
    episode: int = 0
    step: int = 0


@message("egoseek/EpisodeStatus")
class EpisodeStatus(Message):
    """The camera node's episode book-keeping. ``state``: running, success, timeout, stopped.
    ``scene`` is the scene's name; ``scene_seed`` (a procedural home, -1 otherwise) or
    ``scene_path`` (the mesh file, absolute) say how to build it again (the Foxglove export)."""

    stamp: float
    episode: int
    step: int
    state: str = "running"
    success: bool = False
    collisions: int = 0
    distance_to_target: float = float("nan")
    path_length: float = 0.0
    shortest_path: float = float("nan")
    target: NDArray = ndarray("float64", (3,), default=[0, 0, 0])
    target_name: str = ""
    scene: str = ""
    scene_seed: int = -1
    scene_path: str = ""
