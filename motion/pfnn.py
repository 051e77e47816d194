"""``pfnn``: the Phase-Functioned Neural Network (Holden, Komura, Saito 2017) following plans.

The weights are the user's (``--pfnn-weights DIR``; loading and checks in ``pfnn_weights``).
Each 1/60 s frame does what the authors' demo does, with the plan in place of the gamepad, and
then keeps the character on the plan:

1. **Trajectory from the plan.** The future half of the 120-frame trajectory is blended toward
   the plan (positions by their frame-to-frame deltas along the plan's path, with the drift from
   the plan removed over ``correction_time``; facing toward the plan's yaw), and the gait
   weights go to ``stand`` when the plan stops and ``walk`` when it moves or turns.
2. The input vector is assembled: 12 trajectory samples (positions, directions, gaits) in the
   root frame, the previous joint positions and velocities relative to the previous root, and
   flat-floor terrain heights (zeros); the network runs at phase index ``floor(50 phase / 2pi)``.
3. The output moves the root (velocity, angular velocity, scaled by how much the character
   stands), replaces the future trajectory, gives the joints and advances the phase by
   ``(stand * 0.9 + 0.1) * 2pi * Y[3]``.
4. **Bounded root correction** (``root_correction``): the network follows its trajectory input
   only roughly (it ends a 3.6 s line 0.15 m off), so the root, with the whole body, is moved a
   part of the way to where the plan is now, by at most ``correction_ratio`` of the network's own
   speed plus ``correction_floor`` (the same for turning). What it costs in foot sliding is
   taken up by 5.
5. **Foot locking** (``foot_lock``, :mod:`egoseek.motion.footlock`): planted feet are pinned on
   the displayed pose and the legs bent to reach them; the network reads its own joints.

PFNN's frame is Y up, Z forward, X left, in centimetres; ours is Z up, X forward, metres:
``world (X, Y, Z) = (z, x, y) / 100`` in the root's frame.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from egoseek.sim.agent import wrap_angle as wrap
from egoseek.sim.dimensions import BODY_RADIUS

from .base import FRAME_DT, FRAMES_PER_STEP, MotionChunk, MotionGenerator, PlanPath, check_plan
from .footlock import FootLock
from .pfnn_weights import (  # noqa: F401  (re-exported: the loader's names)
    JOINT_NAMES,
    NJ,
    OUT_POS,
    WEIGHT_FILES,
    XDIM,
    PFNNWeights,
    PFNNWeightsError,
    load_weights,
)

W = 12  # trajectory samples in the input: every 10th of 120 frames, index 6 is "now"
LENGTH, NOW = 120, 60
HEAD = JOINT_NAMES.index("Head")
LEGS = tuple(
    tuple(JOINT_NAMES.index(side + part) for part in ("UpLeg", "Leg", "Foot", "ToeBase"))
    for side in ("Left", "Right")
)
PROBE = 0.04  # m: the span of the central differences that find the way out of furniture
CONTACT_POINTS = ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")  # Y[4:8]: heel, toe

# Offsets in the output vector Y
OUT_CONTACTS = 4
OUT_TRAJ = 8  # 6 future samples x (pos x, pos z, dir x, dir z), 6 values each block
OUT_VEL = OUT_POS + NJ * 3
# offsets in the input vector X
IN_GAIT = 4 * W
IN_JOINTS = 10 * W


# The camera's height once the published model stands (m): its Head joint plus
# PFNNConfig.eye_above_head_joint, measured from the weights. What the graph reports for pfnn
# before (or without) loading them; the generator itself reads its height from the pose.
STANDING_CAMERA_HEIGHT = 1.48

# The farthest PFNN's root strays from a plan's path (m), rounded up: ``sway_m`` of pfnn in
# ``egoseek bench motion --pfnn-weights DIR --json`` (0.0605 m, on the side-step). Plans keep this
# beyond the footprint clear; tests/test_motion_pfnn.py measures it again and fails when the
# generator sways farther, or more than 1 cm less (then this is stale and too cautious).
MEASURED_SWAY = 0.061


@dataclass
class PFNNConfig:
    """How the plan steers the network, and how the character is kept on it."""

    bias_pos: float = 4.0
    """How fast the future positions bend toward the plan (the demo's 'responsive' is 2.0)."""
    bias_dir: float = 5.0
    """How fast the future facing turns toward the plan's yaw (the demo's 'responsive' 5.0)."""
    gait_smooth: float = 0.1
    """Per-frame blend of the gait weights toward stand/walk (the demo's 0.1)."""
    joint_smooth: float = 0.5
    """Blend of predicted joint positions with previous positions plus velocities (demo: 0.5)."""
    stand_speed: float = 0.06
    """Below this plan speed (m/s; the demo's 0.1 cm a frame)..."""
    stand_turn_rate: float = 0.3
    """...and turns slower than this (rad/s); faster turns on the spot use the walk gait."""
    correction_time: float = 0.5
    """Drift from the plan is removed from the desired future over this many seconds."""
    root_correction: bool = True
    """Move the root toward the plan after each frame, within the bounds below."""
    correction_rate: float = 10.0
    """Part of the root's distance (and heading error) from the plan removed per second."""
    correction_ratio: float = 0.5
    """The correction's speed is at most this fraction of the network's own root speed..."""
    correction_floor: float = 0.05
    """...plus this (m/s), so a standing character is only nudged."""
    turn_correction_floor: float = 0.1
    """The same bound for the heading: ``correction_ratio`` of the turn rate plus this (rad/s)."""
    foot_lock: bool = True
    """Pin planted feet on the displayed pose (:class:`~egoseek.motion.footlock.FootLock`)."""
    release_frames: int = 10
    """Frames over which a lifted foot returns to where the network puts it."""
    contact_threshold: float = 0.5
    """A heel or toe is planted when its contact output exceeds this."""
    warmup_frames: int = 60
    """Frames run standing still after ``reset`` so the pose settles."""
    pan_limits: tuple[float, float] = (-1.4, 1.4)
    tilt_limits: tuple[float, float] = (-1.0, 0.9)
    body_radius: float = BODY_RADIUS
    """The disc the body occupies on the floor (m): shoulders and swinging arms, the person the
    abstract agent's cylinder stands for (``sim.dimensions.BODY_RADIUS``)."""
    push_speed: float = 0.2
    """With the scene's clearance (``keep_free``), a root whose footprint overlaps furniture
    stops moving into it and is pushed out at up to this speed (m/s)."""
    sway: float = MEASURED_SWAY
    """How far the root strays from the plan (m): the measured ``MEASURED_SWAY``; plans for
    PFNN keep ``body_radius + sway`` clear."""
    eye_above_head_joint: float = 0.08
    """The camera (eyes) sits this far above PFNN's Head joint (m)."""


def _scale(bias: float) -> np.ndarray:
    """Blend weight per future frame 61..119: ``1 - (1 - i/60) ** bias``."""
    u = np.arange(1, LENGTH - NOW) / NOW
    return 1.0 - (1.0 - u) ** bias


def _local(vectors: np.ndarray, yaw: float) -> np.ndarray:
    """World xy vectors -> PFNN root-frame (x = left, z = forward), same units."""
    c, s = math.cos(yaw), math.sin(yaw)
    fwd = vectors[..., 0] * c + vectors[..., 1] * s
    left = -vectors[..., 0] * s + vectors[..., 1] * c
    return np.stack([left, fwd], axis=-1)


def _world(local_xz: np.ndarray, yaw: float) -> np.ndarray:
    """PFNN root-frame (x = left, z = forward) -> world xy vectors."""
    c, s = math.cos(yaw), math.sin(yaw)
    left, fwd = local_xz[..., 0], local_xz[..., 1]
    return np.stack([fwd * c - left * s, fwd * s + left * c], axis=-1)


def _turn(xy: np.ndarray, yaw: float) -> np.ndarray:
    """World xy vectors rotated by ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)


@dataclass
class _Rest:
    """The settled standing state after ``warmup_frames``, at the origin facing +x."""

    traj_pos: np.ndarray
    traj_yaw: np.ndarray
    gait: np.ndarray
    phase: float
    joints: np.ndarray
    joint_vel: np.ndarray
    contacts: np.ndarray


class PFNNGenerator(MotionGenerator):
    """PFNN driven by abstract plans (see the module docstring)."""

    name = "pfnn"
    joint_names = JOINT_NAMES
    foot_names = CONTACT_POINTS
    uses_clearance = True

    def __init__(self, weights_dir: str | os.PathLike, **config):
        self.config = PFNNConfig(**config)
        self.net = load_weights(weights_dir)
        self.parents = self.net.parents
        self.body_radius = self.config.body_radius
        self.plan_margin = self.config.sway
        self.scale_pos = _scale(self.config.bias_pos)[:, None]
        self.scale_dir = _scale(self.config.bias_dir)
        self.lock = FootLock(LEGS, self.config.release_frames)
        self.clearance: Callable[[np.ndarray], np.ndarray] | None = None
        self._rest = self._settle()
        self.reset(np.zeros(6))
        self.camera_height = float(self.root[3])

    # -- state ---------------------------------------------------------------------------------

    @property
    def root(self) -> np.ndarray:
        x, y = self.traj_pos[NOW]
        eye = self.joints[HEAD, 2] + self.config.eye_above_head_joint
        return np.array([x, y, self.traj_yaw[NOW], eye])

    def keep_free(self, clearance: Callable[[np.ndarray], np.ndarray] | None) -> None:
        self.clearance = clearance

    def reset(self, state: np.ndarray) -> None:
        """Stand at ``state``: the settled standing pose, moved there (no network run)."""
        state = np.asarray(state, dtype=np.float64)
        xy, yaw, rest = state[:2], float(wrap(state[2])), self._rest
        self.traj_pos = xy + _turn(rest.traj_pos, yaw)
        self.traj_yaw = wrap(rest.traj_yaw + yaw)
        self.gait, self.phase = rest.gait.copy(), rest.phase
        self.joints = np.column_stack([xy + _turn(rest.joints[:, :2], yaw), rest.joints[:, 2]])
        self.joint_vel = np.column_stack([_turn(rest.joint_vel[:, :2], yaw), rest.joint_vel[:, 2]])
        self.contacts = rest.contacts.copy()
        self.head = self._clamp_head(state[4:6])
        self.lock.reset()
        self.shown = self._display()

    def _settle(self) -> _Rest:
        """Run the network standing still at the origin until the pose settles."""
        self.traj_pos = np.zeros((LENGTH, 2))
        self.traj_yaw = np.zeros(LENGTH)
        self.gait = np.zeros((LENGTH, 6))  # stand, walk, jog, crouch, jump, bump
        self.phase = 0.0
        self.joints = self._joints_world(self.net.Ymean[OUT_POS : OUT_POS + NJ * 3], np.zeros(2), 0)
        self.joint_vel = np.zeros((NJ, 3))
        self.contacts = np.ones(4, bool)
        path = PlanPath(np.zeros((2, 6)))
        for _ in range(self.config.warmup_frames):
            self._frame(path, 0.0)
        return _Rest(
            self.traj_pos.copy(), self.traj_yaw.copy(), self.gait.copy(), self.phase,
            self.joints.copy(), self.joint_vel.copy(), self.contacts.copy(),
        )  # fmt: skip

    def generate(self, states: np.ndarray, M: int, dense: bool = False) -> MotionChunk:
        states = check_plan(states, M)
        path = PlanPath(states)
        roots, joints, contacts = [], [], []
        for k in range(M * FRAMES_PER_STEP):
            t = (k + 1) * FRAME_DT
            self._frame(path, t)
            self.shown = self._display()
            self.head = self._clamp_head(path.at(t)[4:6])
            roots.append(self.root)
            joints.append(self.shown)
            contacts.append(self.contacts)
        last = slice(FRAMES_PER_STEP - 1, None, FRAMES_PER_STEP)
        roots_a, joints_a = np.array(roots), np.array(joints, np.float32)
        contacts_a = np.array(contacts, np.float64)
        head = np.array([self._clamp_head(s[4:6]) for s in states[1 : M + 1]])
        return MotionChunk(
            roots_a[last], joints_a[last], contacts_a[last], head,
            roots_a if dense else None, joints_a if dense else None, contacts_a if dense else None,
        )  # fmt: skip

    def _display(self) -> np.ndarray:
        """The pose shown (and returned): the network's joints with planted feet pinned."""
        if not self.config.foot_lock:
            return self.joints.copy()
        return self.lock.apply(self.joints, self.contacts)

    # -- one frame -----------------------------------------------------------------------------

    def _frame(self, path: PlanPath, t: float) -> None:
        """Steer the trajectory toward the plan at time ``t``, run the network, apply it, and
        correct the root toward the plan."""
        before = self.traj_pos[NOW].copy(), float(self.traj_yaw[NOW])
        self._steer(path, t)
        y = self.net.forward(self._input(), self.phase)
        self._apply(y)
        if self.config.root_correction:
            self._correct(path.at(t), *before)
        if self.clearance is not None:
            self._keep_out(before[0])

    def _steer(self, path: PlanPath, t: float) -> None:
        """Blend the future trajectory and the gait toward the plan (the demo's joystick part)."""
        c = self.config
        ahead = t + np.arange(0, LENGTH - NOW) * FRAME_DT
        plan = path.at(ahead)  # [60, 6] plan states at now, now + 1 frame, ...
        drift = self.traj_pos[NOW] - plan[0, :2]
        fade = np.clip(1.0 - (ahead - t) / c.correction_time, 0.0, 1.0)[:, None]
        desired = plan[:, :2] + drift * fade
        own_delta = np.diff(self.traj_pos[NOW:], axis=0)
        want_delta = np.diff(desired, axis=0)
        delta = own_delta + (want_delta - own_delta) * self.scale_pos
        self.traj_pos[NOW + 1 :] = self.traj_pos[NOW] + np.cumsum(delta, axis=0)
        turn = wrap(plan[1:, 2] - self.traj_yaw[NOW + 1 :])
        self.traj_yaw[NOW + 1 :] = wrap(self.traj_yaw[NOW + 1 :] + turn * self.scale_dir)
        velocity = path.velocity(t)
        speed = float(np.linalg.norm(velocity[:2]))
        stand = 1.0 - min(max(speed / c.stand_speed, abs(velocity[2]) / c.stand_turn_rate), 1.0)
        target = np.array([stand, 1.0 - stand, 0, 0, 0, 0])
        self.gait[NOW] += (target - self.gait[NOW]) * c.gait_smooth
        self.gait[NOW + 1 :] = self.gait[NOW]

    def _input(self) -> np.ndarray:
        """Assemble X[342] (README: trajectory, gaits, joints in the root frame, terrain 0)."""
        x = np.zeros(XDIM, dtype=np.float32)
        root, yaw = self.traj_pos[NOW], self.traj_yaw[NOW]
        samples = slice(0, LENGTH, 10)
        pos = _local(self.traj_pos[samples] - root, yaw) * 100.0
        dirs = self.traj_yaw[samples] - yaw
        x[0:W], x[W : 2 * W] = pos[:, 0], pos[:, 1]
        x[2 * W : 3 * W], x[3 * W : 4 * W] = np.sin(dirs), np.cos(dirs)  # x = left, z = forward
        x[IN_GAIT : IN_GAIT + 6 * W] = self.gait[samples].T.reshape(-1)
        x[IN_GAIT + 5 * W : IN_GAIT + 6 * W] = 0.0  # the unused gait slot
        prev, prev_yaw = self.traj_pos[NOW - 1], self.traj_yaw[NOW - 1]
        rel = self.joints - np.array([*prev, 0.0])
        jp = np.column_stack([_local(rel[:, :2], prev_yaw), rel[:, 2]]) * 100.0
        jv = (
            np.column_stack([_local(self.joint_vel[:, :2], prev_yaw), self.joint_vel[:, 2]]) * 100.0
        )
        # PFNN joint vectors are (x = left, y = up, z = forward)
        x[IN_JOINTS : IN_JOINTS + NJ * 3] = jp[:, [0, 2, 1]].reshape(-1)
        x[IN_JOINTS + NJ * 3 : IN_JOINTS + NJ * 6] = jv[:, [0, 2, 1]].reshape(-1)
        return x  # terrain heights (last 3 * W) stay 0: flat floor

    def _apply(self, y: np.ndarray) -> None:
        """Joints from Y, then move the root, rewrite the future and advance the phase."""
        root, yaw = self.traj_pos[NOW].copy(), float(self.traj_yaw[NOW])
        c = self.config
        predicted = self._joints_world(y[OUT_POS : OUT_POS + NJ * 3], root, yaw)
        vel = y[OUT_VEL : OUT_VEL + NJ * 3].reshape(NJ, 3) / 100.0
        vel_world = np.column_stack([_world(vel[:, [0, 2]], yaw), vel[:, 1]])
        self.joints = (self.joints + vel_world) * (1 - c.joint_smooth) + predicted * c.joint_smooth
        self.joint_vel = vel_world
        self.contacts = y[OUT_CONTACTS : OUT_CONTACTS + 4] > c.contact_threshold
        # the past slides by one frame
        self.traj_pos[:NOW] = self.traj_pos[1 : NOW + 1]
        self.traj_yaw[:NOW] = self.traj_yaw[1 : NOW + 1]
        self.gait[:NOW] = self.gait[1 : NOW + 1]
        moving = (1.0 - self.gait[NOW, 0]) ** 0.25
        self.traj_pos[NOW] = root + moving * _world(np.array([y[0], y[1]]) / 100.0, yaw)
        self.traj_yaw[NOW] = float(wrap(yaw - moving * y[2]))
        self._future_from_output(y)
        self.phase = (self.phase + (moving * 0.9 + 0.1) * 2 * math.pi * y[3]) % (2 * math.pi)

    def _future_from_output(self, y: np.ndarray) -> None:
        """Frames 61..119 from the 6 predicted samples (frames 60, 70, ..., 110), linearly
        interpolated and extrapolated past the last one."""
        samples = y[OUT_TRAJ : OUT_TRAJ + 24].reshape(4, 6)  # pos x, pos z, dir x, dir z
        i = np.arange(NOW + 1, LENGTH) - NOW
        k = np.minimum(i // 10, 4)
        m = (i - 10 * k) / 10.0
        lerp = samples[:, k] * (1 - m) + samples[:, k + 1] * m
        yaw, root = float(self.traj_yaw[NOW]), self.traj_pos[NOW]
        self.traj_pos[NOW + 1 :] = root + _world(lerp[:2].T / 100.0, yaw)
        self.traj_yaw[NOW + 1 :] = wrap(yaw + np.arctan2(lerp[2], lerp[3]))

    # -- keeping to the plan -------------------------------------------------------------------

    def _correct(self, ref: np.ndarray, before_xy: np.ndarray, before_yaw: float) -> None:
        """Move the body part of the way to the plan's ``ref`` row, bounded by the network's
        own speed and turn rate this frame (``PFNNConfig.correction_*``)."""
        c = self.config
        gain = min(c.correction_rate * FRAME_DT, 1.0)
        root, yaw = self.traj_pos[NOW], float(self.traj_yaw[NOW])
        speed = float(np.linalg.norm(root - before_xy)) / FRAME_DT
        step = (ref[:2] - root) * gain
        bound = (c.correction_ratio * speed + c.correction_floor) * FRAME_DT
        length = float(np.linalg.norm(step))
        if length > bound:
            step *= bound / length
        rate = abs(float(wrap(yaw - before_yaw))) / FRAME_DT
        turn_bound = (c.correction_ratio * rate + c.turn_correction_floor) * FRAME_DT
        turn = float(np.clip(float(wrap(ref[2] - yaw)) * gain, -turn_bound, turn_bound))
        self._move_body(step, turn)

    def _move_body(self, step: np.ndarray, turn: float) -> None:
        """Turn the body by ``turn`` about the root, then move it by ``step``: the root, the
        future trajectory and the joints (the past stays where it was walked)."""
        root = self.traj_pos[NOW].copy()
        self.traj_pos[NOW + 1 :] = root + _turn(self.traj_pos[NOW + 1 :] - root, turn)
        self.traj_pos[NOW:] += step
        self.traj_yaw[NOW:] = wrap(self.traj_yaw[NOW:] + turn)
        self.joints[:, :2] = root + step + _turn(self.joints[:, :2] - root, turn)
        self.joint_vel[:, :2] = _turn(self.joint_vel[:, :2], turn)

    def _keep_out(self, before_xy: np.ndarray) -> None:
        """Where the footprint overlaps furniture, cancel this frame's move into it and push
        out by at most ``push_speed``: the root never goes deeper (the demo's wall collision)."""
        c, root = self.config, self.traj_pos[NOW]
        h = 0.5 * PROBE
        probe = root + np.array([[0, 0], [h, 0], [-h, 0], [0, h], [0, -h]])
        d = self.clearance(probe)
        depth = self.body_radius - d[0]
        if depth <= 0:
            return
        grad = np.array([d[1] - d[2], d[3] - d[4]])
        norm = float(np.linalg.norm(grad))
        if norm < 1e-9:
            return
        out = grad / norm
        inward = min(float((root - before_xy) @ out), 0.0)
        self._move_body(out * (min(depth, c.push_speed * FRAME_DT) - inward), 0.0)

    # -- helpers -------------------------------------------------------------------------------

    def _joints_world(self, local: np.ndarray, root_xy: np.ndarray, yaw: float) -> np.ndarray:
        """Y's joint positions (cm, root frame x left, y up, z forward) -> world metres."""
        p = np.asarray(local, dtype=np.float64).reshape(NJ, 3) / 100.0
        return np.column_stack([root_xy + _world(p[:, [0, 2]], yaw), p[:, 1]])

    def _clamp_head(self, tilt_pan: np.ndarray) -> np.ndarray:
        c = self.config
        return np.array(
            [np.clip(tilt_pan[0], *c.tilt_limits), np.clip(wrap(tilt_pan[1]), *c.pan_limits)]
        )
