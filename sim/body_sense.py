"""What a body senses of itself, besides its camera: odometry of its own motion, and a few facts.

The paper's agent has no global position (section 4.1). A searcher here gets, beside its frames
and head angles, only :class:`BodySense`: the odometry of the motion its body executed, relative
to where the episode started (dead reckoning, with noise where the body's sensors have it), its
nominal camera height, and what the loop that drives the body knows of it (a bumper's
``blocked``, the radius its plans keep, whether its last move must be read off odometry).

:class:`Odometry` is the noise model: each step in which the body moved, the executed motion
(forward, left, turn, in the body frame) gets zero-mean Gaussian noise of ``xy`` metres per
translation axis and ``yaw`` radians, and is integrated from ``[0, 0, 0]`` at the start. The
same model serves evaluation (``egoseek eval --odometry-noise XY,YAW``) and training (domain
randomisation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from egoseek.sim.agent import wrap_angle

MOVING = 1e-6
"""A step whose translation (m) and turn (rad) are both below this did not move the body: no
noise accumulates while it stands still."""


def relative_pose(origin: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """``pose`` ``[x, y, yaw]`` expressed in the frame of ``origin`` ``[x, y, yaw]``."""
    dx, dy = float(pose[0] - origin[0]), float(pose[1] - origin[1])
    c, s = math.cos(origin[2]), math.sin(origin[2])
    return np.array([c * dx + s * dy, -s * dx + c * dy, wrap_angle(pose[2] - origin[2])])


@dataclass(frozen=True)
class OdometryNoise:
    """Zero-mean Gaussian noise per moving step: ``xy`` metres (standard deviation, on each of
    the forward and left components of the step) and ``yaw`` radians."""

    xy: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("xy", "yaw"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 1.0):
                raise ValueError(f"odometry noise {name} must be in [0, 1], got {value!r}")

    @property
    def enabled(self) -> bool:
        return self.xy > 0 or self.yaw > 0

    @classmethod
    def parse(cls, text: str) -> OdometryNoise:
        """``"XY,YAW"`` (metres, radians per moving step), e.g. ``"0.02,0.02"``."""
        parts = str(text).split(",")
        try:
            if len(parts) != 2:
                raise ValueError
            xy, yaw = (float(p) for p in parts)
        except ValueError:
            raise ValueError(
                f"odometry noise must be XY,YAW (metres, radians per moving step), e.g. "
                f"0.02,0.02; got {text!r}"
            ) from None
        return cls(xy, yaw)


class Odometry:
    """Dead reckoning of a body's executed motion from the start pose, with ``noise``.

    >>> odometry = Odometry(OdometryNoise(0.02, 0.02), rng)
    >>> odometry.reset(true_pose)          # -> [0, 0, 0]
    >>> odometry.update(next_true_pose)    # -> the noisy pose, start frame
    """

    def __init__(self, noise: OdometryNoise | None = None, rng: np.random.Generator | None = None):
        self.noise = noise or OdometryNoise()
        self.rng = rng or np.random.default_rng(0)
        self.pose = np.zeros(3)
        self._true = np.zeros(3)

    def reset(self, true_pose: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """Start counting at ``true_pose`` ``[x, y, yaw]``; ``rng`` replaces the noise's generator."""
        if rng is not None:
            self.rng = rng
        self._true = np.asarray(true_pose, np.float64)[:3].copy()
        self.pose = np.zeros(3)
        return self.pose.copy()

    def update(self, true_pose: np.ndarray) -> np.ndarray:
        """Integrate the motion from the last true pose to ``true_pose``; the odometry pose."""
        true_pose = np.asarray(true_pose, np.float64)[:3]
        forward, left, turn = relative_pose(self._true, true_pose)
        self._true = true_pose.copy()
        if math.hypot(forward, left) < MOVING and abs(turn) < MOVING:
            return self.pose.copy()
        if self.noise.enabled:
            forward, left = (forward, left) + self.rng.normal(0.0, self.noise.xy, 2)
            turn += float(self.rng.normal(0.0, self.noise.yaw))
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        self.pose = np.array([
            self.pose[0] + c * forward - s * left,
            self.pose[1] + s * forward + c * left,
            wrap_angle(self.pose[2] + turn),
        ])  # fmt: skip
        return self.pose.copy()


@dataclass(frozen=True, eq=False)
class BodySense:
    """What a searcher knows of its body, beside its frames and head angles (``obs["head"]``).

    odometry: ``[x, y, yaw]`` of the executed motion, from the episode's start (any fixed frame
        will do: a searcher's memory re-bases it on its first reading).
    camera_height: the body's nominal camera height (m), without its gait's bobbing.
    blocked: the loop's bumper: the body was asked to move and stayed put.
    action_from_odometry: the body is not the abstract agent (a character, a robot): take the
        last move from odometry, not from the action asked (fetch cannot side-step; a gait lags).
    body_radius: the clearance (m) the driven body's plans keep, when wider than the abstract
        agent's; None: the abstract agent's.
    sidesteps: the body can step sideways; False for one that cannot (fetch's differential
        drive: a move's sideways part is dropped), so a searcher turns and walks forward.
    """

    odometry: np.ndarray
    camera_height: float
    blocked: bool = False
    action_from_odometry: bool = False
    body_radius: float | None = None
    sidesteps: bool = True

    def __post_init__(self) -> None:
        odometry = np.asarray(self.odometry, np.float64).reshape(-1)
        if odometry.shape != (3,) or not np.isfinite(odometry).all():
            raise ValueError(
                f"BodySense.odometry must be a finite [x, y, yaw], got {self.odometry!r}"
            )
        object.__setattr__(self, "odometry", odometry)
        if not (math.isfinite(self.camera_height) and 0.0 < self.camera_height < 3.0):
            raise ValueError(
                f"BodySense.camera_height must be a camera height in metres (0 to 3), got "
                f"{self.camera_height!r}"
            )
        if self.body_radius is not None and not (
            isinstance(self.body_radius, (int, float)) and 0.0 < self.body_radius < 2.0
        ):
            raise ValueError(
                f"body_radius must be a body's radius in metres (0 to 2), got {self.body_radius!r}"
            )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, BodySense):
            return NotImplemented
        return bool(np.array_equal(self.odometry, other.odometry)) and all(
            getattr(self, f.name) == getattr(other, f.name)
            for f in fields(self)
            if f.name != "odometry"
        )

    __hash__ = None

    @classmethod
    def of_state(
        cls,
        state: np.ndarray,
        *,
        blocked: bool = False,
        action_from_odometry: bool = False,
        body_radius: float | None = None,
        sidesteps: bool = True,
    ) -> BodySense:
        """The sense of a body whose odometry and nominal camera height are ``state``'s
        ``[x, y, yaw, height, ...]``: the one way every loop (SearchEnv, the replanner, the
        policy server) tells a searcher of its body, so the facts it passes are named once."""
        state = np.asarray(state, np.float64)
        return cls(
            odometry=state[:3],
            camera_height=float(state[3]),
            blocked=bool(blocked),
            action_from_odometry=bool(action_from_odometry),
            body_radius=body_radius,
            sidesteps=bool(sidesteps),
        )

    def state(self, head: np.ndarray) -> np.ndarray:
        """The abstract state a memory integrates a frame at: ``[x, y, yaw, height, tilt, pan]``
        from this odometry, the nominal camera height and ``head`` ``[tilt, pan]``."""
        head = np.asarray(head, np.float64).reshape(-1)
        return np.array([*self.odometry, self.camera_height, head[0], head[1]])
