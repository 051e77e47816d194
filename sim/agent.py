"""The paper's abstract agent: a cylinder body with a camera on a 2-DOF pan/tilt joint.

State ``[x, y, yaw, height, tilt, pan]`` (messages.STATE_COLUMNS); action ``[dx, dy, dyaw,
dtilt, dpan]`` normalised to [-1, 1], in the body frame (messages.ACTION_COLUMNS).

Transition (paper section 4.1): the action moves a *target configuration*; the body and the head
then track that target with a proportional position controller whose per-step travel is limited
by :attr:`AgentConfig.max_step`. With the default ``gain = 1`` the body reaches the target
within the step when nothing is in the way (a dead-beat controller: the abstract plan the
replanner reads is exactly what the agent does); a smaller gain adds the lag of a softer
controller, and the part of the target not reached carries over to the next step.

Collisions: the body is a vertical cylinder of ``body_radius``; a position is free when the
scene's footprint clearance (sim/occupancy.py, a 2 cm grid with a distance transform) exceeds
``body_radius + safety_margin``. A translation is checked at points no farther apart than
``check_spacing`` along the straight move; at the first blocked point the body stops at the last
free point found by bisection (to ``bisect_tolerance``), so it never passes through an obstacle,
and the step counts one collision. The body does not slide along the obstacle (a blocked step
simply ends short); the target is reset to where the body stopped, so a blocked command does
not wind up. Turning never collides (the body is round).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .dimensions import BODY_RADIUS

STATE_SIZE = 6
ACTION_SIZE = 5


class Clearance(Protocol):
    """What the agent needs of a free-space map (sim/occupancy.FreeSpace provides it)."""

    resolution: float

    def clearance(self, xy: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class AgentConfig:
    """The abstract agent's body, limits and controller (one abstract step is 0.15 s).

    Speeds are chosen so that 100 steps (about 15 s, the paper's episode) look like a person
    searching a home on foot: the numbers per step are the per-second figures times 0.15 s.
    """

    body_radius: float = BODY_RADIUS
    """Body cylinder radius (m; ``sim.dimensions.BODY_RADIUS``, which says why that size)."""

    max_step: tuple[float, float, float, float, float] = (0.2, 0.1, 0.5, 0.25, 0.25)
    """Per-step limit of each action dimension ``[dx, dy, dyaw, dtilt, dpan]`` (m, m, rad, rad,
    rad); an action of +-1 asks for this much. Forward 0.2 m = 1.33 m/s, a normal walking speed
    (1.2-1.4 m/s); backward the same. Lateral 0.1 m = 0.67 m/s, a side-step, about half the walking
    speed. Body yaw 0.5 rad = 190 deg/s, turning on the spot. Head 0.25 rad = 95 deg/s per axis,
    a comfortable scanning head turn (fast gaze shifts reach 300 deg/s; searching is slower)."""

    tilt_limits: tuple[float, float] = (-1.0, 0.6)
    """Head pitch range (rad, up positive): 57 deg down (neck flexion plus the eyes, enough to
    look into a low cabinet from a step away), 34 deg up (to the top of a wall cabinet)."""

    pan_limits: tuple[float, float] = (-1.4, 1.4)
    """Head yaw range relative to the body (rad, left positive): 80 deg each way, about the
    human neck's rotation range."""

    gain: float = 1.0
    """Proportional gain of the tracking controller in (0, 1]: the fraction of the remaining
    error to the target configuration covered per step (before the per-step limits). 1 reaches
    the target within the step."""

    safety_margin: float | None = None
    """Extra clearance (m) added to ``body_radius`` in collision checks; ``None`` = one cell of the
    free-space grid (with a one-cell margin the grid missed 1 collision in 20,000 cylinder
    queries against exact geometry, by 1.1 mm)."""

    check_spacing: float = 0.02
    """Spacing (m) of the collision checks along a translation (the grid resolution)."""

    bisect_tolerance: float = 0.005
    """How close (m) to the blocking point a stopped body ends up."""

    head_enabled: bool = True
    """False locks the camera to the body (the paper's section 6.2 ablation): the tilt and pan
    actions are ignored and the head stays at ``locked_head``."""

    locked_head: tuple[float, float] = field(default=(0.0, 0.0))
    """``(tilt, pan)`` of the locked head when ``head_enabled`` is False (rad)."""

    def __post_init__(self) -> None:
        if len(self.max_step) != ACTION_SIZE or min(self.max_step) < 0:
            raise ValueError(f"max_step needs {ACTION_SIZE} non-negative values: {self.max_step}")
        if not 0.0 < self.gain <= 1.0:
            raise ValueError(f"gain must be in (0, 1], got {self.gain}")
        if self.body_radius <= 0:
            raise ValueError(f"body_radius must be positive, got {self.body_radius}")
        for name in ("tilt_limits", "pan_limits"):
            lo, hi = getattr(self, name)
            if not lo <= 0.0 <= hi:
                raise ValueError(f"{name} must contain 0: got {(lo, hi)}")


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi): the project's one wrap (the env, learning and motion use it),
    so a heading compared across them is compared the same way."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


class AbstractAgent:
    """The abstract model's transition function ``s_{t+1} = T(s_t, a)``.

    >>> agent = AbstractAgent(scene.free_space, AgentConfig())
    >>> agent.reset([x, y, yaw, 1.65, 0.0, 0.0])
    >>> state, blocked = agent.step(action)      # action float[5] in [-1, 1]
    """

    def __init__(self, free_space: Clearance, config: AgentConfig | None = None) -> None:
        self.free_space = free_space
        self.config = config or AgentConfig()
        margin = self.config.safety_margin
        self.margin = float(free_space.resolution if margin is None else margin)
        self.max_step = np.asarray(self.config.max_step, dtype=np.float64)
        self.state = np.zeros(STATE_SIZE)
        self.target = np.zeros(STATE_SIZE)
        self.collisions = 0
        self.path_length = 0.0

    # ------------------------------------------------------------------ queries

    def is_free(self, xy: np.ndarray) -> np.ndarray:
        """``bool[N]``: the body fits at each point (radius plus the safety margin)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        return self.free_space.clearance(xy) > self.config.body_radius + self.margin

    def clamp_head(self, tilt: float, pan: float) -> tuple[float, float]:
        """Head angles clipped to the joint limits (or the locked head)."""
        if not self.config.head_enabled:
            return self.config.locked_head
        lo, hi = self.config.tilt_limits
        plo, phi = self.config.pan_limits
        return min(max(tilt, lo), hi), min(max(pan, plo), phi)

    # ------------------------------------------------------------------ transition

    def reset(self, state: np.ndarray) -> np.ndarray:
        """Start at ``state`` (the head is clamped to its limits); raises if the body collides."""
        state = np.asarray(state, dtype=np.float64).reshape(-1)
        if state.shape != (STATE_SIZE,) or not np.all(np.isfinite(state)):
            raise ValueError(
                f"state must be 6 finite numbers [x, y, yaw, height, tilt, pan]: {state}"
            )
        if not self.is_free(state[:2])[0]:
            raise ValueError(
                f"start ({state[0]:.3f}, {state[1]:.3f}) collides: a body of radius "
                f"{self.config.body_radius} m does not fit there"
            )
        self.state = state.copy()
        self.state[2] = wrap_angle(self.state[2])
        self.state[4], self.state[5] = self.clamp_head(state[4], state[5])
        self.target = self.state.copy()
        self.collisions = 0
        self.path_length = 0.0
        return self.state.copy()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Apply a normalised action; return the new state and whether the move was blocked."""
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (ACTION_SIZE,) or not np.all(np.isfinite(action)):
            raise ValueError(
                f"action must be 5 finite numbers [dx, dy, dyaw, dtilt, dpan]: {action}"
            )
        delta = np.clip(action, -1.0, 1.0) * self.max_step
        self._move_target(delta)
        blocked = self._track()
        return self.state.copy(), blocked

    def _move_target(self, delta: np.ndarray) -> None:
        """The action moves the target configuration, relative to the body's frame."""
        yaw = self.state[2]
        c, s = math.cos(yaw), math.sin(yaw)
        self.target[0] += c * delta[0] - s * delta[1]
        self.target[1] += s * delta[0] + c * delta[1]
        self.target[2] += delta[2]
        self.target[4], self.target[5] = self.clamp_head(
            self.target[4] + delta[3], self.target[5] + delta[4]
        )

    def _track(self) -> bool:
        """One step of the limited P-controller towards the target; True if blocked."""
        cfg, state = self.config, self.state
        # translation: limit the travel in the body frame per axis, as the action does
        error_xy = self.target[:2] - state[:2]
        c, s = math.cos(state[2]), math.sin(state[2])
        forward = cfg.gain * (c * error_xy[0] + s * error_xy[1])
        lateral = cfg.gain * (-s * error_xy[0] + c * error_xy[1])
        forward = min(max(forward, -self.max_step[0]), self.max_step[0])
        lateral = min(max(lateral, -self.max_step[1]), self.max_step[1])
        move = np.array([c * forward - s * lateral, s * forward + c * lateral])
        reached, blocked = self._sweep(state[:2], move)
        self.path_length += float(np.hypot(*(reached - state[:2])))
        state[:2] = reached
        # rotation and head: limited P-control, never blocked
        for i, limit in ((2, self.max_step[2]), (4, self.max_step[3]), (5, self.max_step[4])):
            step = cfg.gain * (self.target[i] - state[i])
            state[i] += min(max(step, -limit), limit)
        state[4], state[5] = self.clamp_head(state[4], state[5])
        # keep yaw wrapped, and the target next to it (no 2*pi jumps)
        wrapped = wrap_angle(state[2])
        self.target[2] += wrapped - state[2]
        state[2] = wrapped
        if blocked:
            self.collisions += 1
            self.target[:2] = state[:2]  # no wind-up against the obstacle
        return blocked

    def _sweep(self, start: np.ndarray, move: np.ndarray) -> tuple[np.ndarray, bool]:
        """Move from ``start`` by ``move``; stop before the first blocked point."""
        length = float(np.hypot(*move))
        if length < 1e-12:
            return start.copy(), False
        n = max(1, math.ceil(length / self.config.check_spacing))
        fractions = np.arange(1, n + 1) / n
        free = self.is_free(start + fractions[:, None] * move)
        if free.all():
            return start + move, False
        first = int(np.argmin(free))
        lo = fractions[first - 1] if first > 0 else 0.0
        hi = fractions[first]
        while (hi - lo) * length > self.config.bisect_tolerance:
            mid = 0.5 * (lo + hi)
            if self.is_free(start + mid * move)[0]:
                lo = mid
            else:
                hi = mid
        return start + lo * move, True
