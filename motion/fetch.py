"""``fetch``: a differential-drive robot with a telescoping torso and a pan-tilt head.

The base is a unicycle: it drives along its heading and turns on the spot, never sideways. Two
ways to follow a plan (``FetchConfig.mode``):

- ``direct`` (default, the paper's section 6.3): each plan step's body-frame forward motion and
  turn are applied as wheel commands; the sideways part, which a differential drive cannot do,
  is dropped. That mismatch is what the online replanner corrects.
- ``pursuit``: a turn-then-drive pursuit of the plan's position one step ahead, backing up when
  the point is behind; it ends closer to the plan's positions but with other headings.

Limits (``FetchConfig``): the speed and the turn rate are the defaults of Fetch's base controller
(``robot_controllers``' ``DiffDriveBaseController``: 1.0 m/s, 4.5 rad/s); the head's ranges and
the base size follow the robot's published figures (Wise et al. 2016: a 0.56 m round base, head
pan +-90 deg). Acceleration limits are not modelled. None was checked against a real robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from egoseek.sim.agent import wrap_angle as wrap

from .base import (
    FRAME_DT,
    FRAMES_PER_STEP,
    STEP_DT,
    MotionChunk,
    MotionGenerator,
    PlanPath,
    check_plan,
)


@dataclass
class FetchConfig:
    """Fetch's limits and controller settings."""

    max_speed: float = 1.0
    """Base speed limit, forward and backward (m/s)."""
    max_turn_rate: float = 4.5
    """Base turn-rate limit (rad/s)."""
    camera_height: float = 1.05
    """The torso telescopes to put the head camera this high (m); the paper's Fetch: 1.05 m."""
    pan_limits: tuple[float, float] = (-1.57, 1.57)
    """Head pan range (rad, + = left)."""
    tilt_limits: tuple[float, float] = (-1.45, 0.76)
    """Head tilt range (rad, + = up): 83 deg down to 43 deg up."""
    mode: str = "direct"
    """``direct`` (plan steps applied as wheel commands, sideways dropped) or ``pursuit``."""
    lookahead_steps: float = 1.0
    """``pursuit`` aims at the plan's position this many steps ahead."""
    body_radius: float = 0.28
    """Radius of the round base (m): wider than the abstract agent's cylinder, so plans for
    fetch keep this clearance (``motion.base.plan_radius``)."""


# Kinematic skeleton for drawing, in the body frame at torso height 0 (x forward, y left, z up).
JOINTS = (
    ("base", -1, (0.0, 0.0, 0.05)),
    ("base_top", 0, (0.0, 0.0, 0.30)),
    ("torso", 1, (-0.09, 0.0, 0.05)),  # raised by the torso lift
    ("shoulder", 2, (0.03, 0.0, 0.32)),
    ("elbow", 3, (0.15, 0.12, 0.05)),  # the arm folded in front of the torso
    ("wrist", 4, (0.12, -0.05, -0.15)),
    ("gripper", 5, (0.10, -0.10, -0.02)),
    ("head_pan", 2, (0.05, 0.0, 0.50)),
    ("camera", 7, (0.14, 0.0, 0.10)),
    ("wheel_left", 0, (0.0, 0.19, 0.0)),
    ("wheel_right", 0, (0.0, -0.19, 0.0)),
)
LIFTED = {"torso", "shoulder", "elbow", "wrist", "gripper", "head_pan", "camera"}


def _rest_positions() -> np.ndarray:
    """Joint positions in the body frame with the torso down, from the parent offsets."""
    pos = np.zeros((len(JOINTS), 3))
    for i, (_, parent, offset) in enumerate(JOINTS):
        pos[i] = (pos[parent] if parent >= 0 else 0.0) + np.asarray(offset)
    return pos


class FetchGenerator(MotionGenerator):
    """Differential-drive base following abstract plans (see the module docstring)."""

    name = "fetch"
    joint_names = tuple(j[0] for j in JOINTS)
    parents = np.array([j[1] for j in JOINTS], dtype=np.int32)
    foot_names = ("wheel_left", "wheel_right")
    holonomic = False  # a differential drive
    wheeled = True

    def __init__(self, **config):
        self.config = FetchConfig(**config)
        if self.config.mode not in ("direct", "pursuit"):
            raise ValueError(f"fetch mode must be 'direct' or 'pursuit'; got {self.config.mode!r}")
        self.body_radius = self.config.body_radius
        self.max_speed = self.config.max_speed
        self.camera_height = self.config.camera_height
        rest = _rest_positions()
        camera = self.joint_names.index("camera")
        self.torso_lift = self.config.camera_height - rest[camera, 2]
        if not 0.0 <= self.torso_lift <= 0.40:  # Fetch's torso travels about 0.4 m
            raise ValueError(
                f"fetch camera_height {self.config.camera_height} m needs a torso lift of "
                f"{self.torso_lift:.2f} m, outside [0, 0.40]"
            )
        lifted = np.array([n in LIFTED for n in self.joint_names])
        self.body_joints = rest + np.where(lifted[:, None], [0.0, 0.0, self.torso_lift], 0.0)
        self.pose = np.zeros(3)  # x, y, yaw
        self.head = np.zeros(2)

    @property
    def root(self) -> np.ndarray:
        return np.array([*self.pose, self.camera_height])

    def reset(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        self.pose = state[:3].copy()
        self.head = self._clamp_head(state[4:6])

    def generate(self, states: np.ndarray, M: int, dense: bool = False) -> MotionChunk:
        states = check_plan(states, M)
        path = PlanPath(states)
        frames = []
        for k in range(M):
            for f in range(FRAMES_PER_STEP):
                t = (k * FRAMES_PER_STEP + f) * FRAME_DT
                v, w = self._command(path, k, t)
                self._drive(v, w)
                frames.append(self.pose.copy())
            self.head = self._clamp_head(states[k + 1, 4:6])
        poses = np.array(frames)
        step_poses = poses[FRAMES_PER_STEP - 1 :: FRAMES_PER_STEP]
        roots = np.column_stack([step_poses, np.full(M, self.camera_height)])
        joints = np.stack([self._joints(p) for p in step_poses])
        chunk_dense = {}
        if dense:
            chunk_dense = dict(
                frames_roots=np.column_stack([poses, np.full(len(poses), self.camera_height)]),
                frames_joints=np.stack([self._joints(p) for p in poses]),
                frames_contacts=np.ones((len(poses), len(self.foot_names))),
            )
        head = np.array([self._clamp_head(s[4:6]) for s in states[1 : M + 1]])
        return MotionChunk(roots, joints, np.ones((M, len(self.foot_names))), head, **chunk_dense)

    # -- control -----------------------------------------------------------------------------

    def _command(self, path: PlanPath, k: int, t: float) -> tuple[float, float]:
        """Wheel command (forward speed, turn rate) for the frame starting at time ``t``."""
        if self.config.mode == "direct":
            a, b = path.states[k], path.states[k + 1]
            c, s = math.cos(a[2]), math.sin(a[2])
            forward = c * (b[0] - a[0]) + s * (b[1] - a[1])  # the plan's own body frame
            return self._limit(forward / STEP_DT, (b[2] - a[2]) / STEP_DT)
        return self._pursuit(path, t)

    def _pursuit(self, path: PlanPath, t: float) -> tuple[float, float]:
        """Turn toward the plan's point one step ahead, then drive; back up if it is behind."""
        lookahead = self.config.lookahead_steps * STEP_DT
        ref = path.at(t + lookahead)
        x, y, yaw = self.pose
        dx, dy = ref[0] - x, ref[1] - y
        ex = math.cos(yaw) * dx + math.sin(yaw) * dy
        ey = -math.sin(yaw) * dx + math.cos(yaw) * dy
        dist = math.hypot(ex, ey)
        if dist < 0.02:  # on the spot: turn to the plan's heading
            return self._limit(0.0, float(wrap(ref[2] - yaw)) / lookahead)
        bearing = math.atan2(ey, ex)
        direction = 1.0
        if abs(bearing) > math.pi / 2 and abs(wrap(ref[2] - yaw)) < math.pi / 2:
            direction, bearing = -1.0, float(wrap(bearing + math.pi))  # back up
        speed = direction * (dist / lookahead) * max(math.cos(bearing), 0.0) ** 2
        return self._limit(speed, bearing / lookahead)

    def _limit(self, v: float, w: float) -> tuple[float, float]:
        c = self.config
        return float(np.clip(v, -c.max_speed, c.max_speed)), float(
            np.clip(w, -c.max_turn_rate, c.max_turn_rate)
        )

    def _drive(self, v: float, w: float) -> None:
        """Integrate the unicycle exactly over one frame (an arc: no sideways slip)."""
        x, y, yaw = self.pose
        dtheta = w * FRAME_DT
        chord = v * FRAME_DT * (np.sinc(dtheta / (2 * math.pi)))  # 2 sin(d/2)/d * v dt
        mid = yaw + dtheta / 2
        self.pose = np.array([x + chord * math.cos(mid), y + chord * math.sin(mid), yaw + dtheta])
        self.pose[2] = float(wrap(self.pose[2]))

    def _clamp_head(self, tilt_pan: np.ndarray) -> np.ndarray:
        c = self.config
        return np.array(
            [np.clip(tilt_pan[0], *c.tilt_limits), np.clip(wrap(tilt_pan[1]), *c.pan_limits)]
        )

    def _joints(self, pose: np.ndarray) -> np.ndarray:
        """World joint positions of the robot at ``pose`` (head drawn facing forward)."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return self.body_joints @ rot.T + np.array([pose[0], pose[1], 0.0])
