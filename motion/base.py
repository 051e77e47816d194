"""The motion-generator interface shared by ``fetch``, ``biped`` and ``pfnn``.

A motion generator (the paper's "MG") turns an abstract plan ``states[T+1, 6]`` (rows
``[x, y, yaw, height, tilt, pan]``, one every ``STEP_DT`` seconds, ``states[0]`` = now) into the
first ``M`` steps of a full-body motion. It keeps its own state between calls (wheel odometry,
planted feet, gait phase), so consecutive chunks join without jumps; ``reset`` starts afresh.

Every generator runs internally at ``RATE_HZ`` (60 Hz, 9 frames per abstract step) and returns one
pose per abstract step (the last frame of each step) plus, on request, every frame for video.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from egoseek.sim.dimensions import BODY_RADIUS

STEP_DT = 0.15  # seconds per abstract step (docs/contracts.md)
RATE_HZ = 60.0  # internal frame rate of every generator
FRAMES_PER_STEP = round(STEP_DT * RATE_HZ)  # 9
FRAME_DT = STEP_DT / FRAMES_PER_STEP


@dataclass(frozen=True)
class MotionChunk:
    """The first M abstract steps of a generated motion.

    roots:    [M, 4] ``x, y, yaw, camera height`` of the body after each step.
    joints:   [M, J, 3] world joint positions (metres) after each step.
    contacts: [M, F] 1 where a foot (or wheel) touches the floor, else 0.
    head:     [M, 2] ``tilt, pan`` the generator's head holds after each step.
    frames_roots / frames_joints / frames_contacts: every internal frame
        (``[M * FRAMES_PER_STEP, ...]``) when the generator was asked for ``dense=True``, else
        None: for video, and for checks between the steps.
    """

    roots: np.ndarray
    joints: np.ndarray
    contacts: np.ndarray
    head: np.ndarray
    frames_roots: np.ndarray | None = None
    frames_joints: np.ndarray | None = None
    frames_contacts: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.roots)

    def truncated(self, k: int) -> MotionChunk:
        """The first ``k`` steps (dense frames cut to match)."""
        f = k * FRAMES_PER_STEP

        def cut(a: np.ndarray | None) -> np.ndarray | None:
            return None if a is None else a[:f]

        return MotionChunk(
            self.roots[:k],
            self.joints[:k],
            self.contacts[:k],
            self.head[:k],
            cut(self.frames_roots),
            cut(self.frames_joints),
            cut(self.frames_contacts),
        )

    def with_head(self, head: np.ndarray) -> MotionChunk:
        """The same motion with ``head`` [M, 2] in place of the generator's."""
        return dataclasses.replace(self, head=np.asarray(head, dtype=np.float64))


def check_plan(states: np.ndarray, M: int) -> np.ndarray:
    """Validate a plan and the step count; return the plan as float64 ``[T+1, 6]``."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 6 or len(states) < 2:
        raise ValueError(
            f"plan must be states[T+1, 6] with T >= 1 (rows x, y, yaw, height, tilt, pan); "
            f"got shape {states.shape}"
        )
    if not np.all(np.isfinite(states)):
        raise ValueError("plan contains NaN or infinite values")
    if not 1 <= M <= len(states) - 1:
        raise ValueError(f"M must be in [1, T] = [1, {len(states) - 1}]; got {M}")
    return states


class PlanPath:
    """A plan as a function of time: ``states[k]`` is reached at ``k * STEP_DT``.

    Linear interpolation between rows (yaw and pan unwrapped first, so a plan crossing +-pi
    does not spin the body); times past the end hold the last row.
    """

    def __init__(self, states: np.ndarray):
        s = np.array(states, dtype=np.float64)
        s[:, 2] = np.unwrap(s[:, 2])
        s[:, 5] = np.unwrap(s[:, 5])
        self.states = s
        self.duration = (len(s) - 1) * STEP_DT

    def at(self, t: np.ndarray | float) -> np.ndarray:
        """State row(s) at time(s) ``t`` seconds from ``states[0]`` (yaw not wrapped)."""
        u = np.clip(np.asarray(t, dtype=np.float64) / STEP_DT, 0.0, len(self.states) - 1)
        k = np.minimum(np.floor(u).astype(int), len(self.states) - 2)
        w = (u - k)[..., None]
        return self.states[k] * (1 - w) + self.states[k + 1] * w

    def velocity(self, t: float) -> np.ndarray:
        """World-frame ``[vx, vy, yaw_rate]`` of the plan segment containing ``t``."""
        k = int(min(max(t / STEP_DT, 0.0), len(self.states) - 2))
        if t >= self.duration:
            return np.zeros(3)
        d = self.states[k + 1] - self.states[k]
        return d[:3] / STEP_DT


def rot_z(yaw: float) -> np.ndarray:
    """2x2 rotation by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


class MotionGenerator(ABC):
    """Follows abstract plans with a full body. Subclasses set the class attributes below."""

    name: str = ""
    joint_names: tuple[str, ...] = ()
    parents: np.ndarray = np.zeros(0, dtype=np.int32)  # parent index per joint, -1 for the root
    body_radius: float = BODY_RADIUS  # m: the disc the body occupies (each generator sets its own)
    camera_height: float = 1.5  # nominal camera height above the floor
    foot_names: tuple[str, ...] = ()  # joints that touch the floor, the order of chunk.contacts
    plan_margin: float = 0.0  # m: how far the body strays from a plan (plans keep it clear too)
    holonomic: bool = True  # can step sideways; False: plans for it should not either
    wheeled: bool = False  # its contacts roll (wheels): foot skating does not apply
    uses_clearance: bool = False  # keeps its own footprint off furniture (``keep_free``)
    max_speed: float = math.inf  # m/s: the root's speed limit (abstract:body's forward step)

    @abstractmethod
    def reset(self, state: np.ndarray) -> None:
        """Start standing at abstract ``state[6]`` (the body's x, y, yaw; the head's tilt, pan)."""

    @abstractmethod
    def generate(self, states: np.ndarray, M: int, dense: bool = False) -> MotionChunk:
        """Follow ``states[T+1, 6]`` from the current body state; return its first ``M`` steps
        and keep the body where step ``M`` left it."""

    @property
    @abstractmethod
    def root(self) -> np.ndarray:
        """The current ``[x, y, yaw, camera height]``."""

    def keep_free(  # noqa: B027  (a no-op by default, not abstract: most generators ignore it)
        self, clearance: Callable[[np.ndarray], np.ndarray] | None
    ) -> None:
        """The scene's clearance (``xy[N, 2] -> [N]``, metres to the nearest furniture) for a
        generator that keeps its own footprint out of furniture (``uses_clearance``: pfnn);
        the others ignore it (they follow plans exactly, and plans are free)."""


def plan_radius(generator: MotionGenerator, abstract_radius: float = BODY_RADIUS) -> float:
    """The clearance plans for ``generator`` keep from furniture: its footprint plus how far it
    strays from a plan (``plan_margin``), and never less than the abstract agent's radius."""
    return max(abstract_radius, generator.body_radius + generator.plan_margin)
