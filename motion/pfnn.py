"""``pfnn``: the Phase-Functioned Neural Network (Holden, Komura, Saito 2017) following plans.

The network's weights are *not* part of egoseek (their licence allows academic and
non-commercial use only): the user names a directory holding the published files
(``--pfnn-weights DIR``, layout in ``WEIGHT_FILES`` and docs/motion.md). They load lazily, once
per process, into stacked float32 arrays (50 phases x 3 layers, about 118 MB), so a forward pass
is three matrix-vector products.

Each 1/60 s frame does what the authors' demo does, with the plan in place of the gamepad:

1. the future half of the 120-frame trajectory is blended toward the plan (positions by their
   frame-to-frame deltas, the plan's own drift-corrected path; facing toward the plan's yaw),
   and the gait weights go to ``stand`` when the plan stops and ``walk`` when it moves;
2. the input vector is assembled: 12 trajectory samples (positions, directions, gaits) in the
   root frame, the previous joint positions and velocities relative to the previous root,
   and flat-floor terrain heights (zeros);
3. the network runs at phase index ``floor(50 * phase / 2pi)`` (the "constant" mode);
4. the output moves the root (velocity, angular velocity, scaled by how much the character
   stands), replaces the future trajectory, gives the joints, and advances the phase by
   ``(stand * 0.9 + 0.1) * 2pi * Y[3]``.

PFNN's frame is Y up, Z forward, X left, in centimetres; ours is Z up, X forward, metres:
``world (X, Y, Z) = (z, x, y) / 100`` in the root's frame. No foot-locking IK is run, so feet
may slide a little (the demo's IK pass is not reproduced).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from egoseek.sim.agent import wrap_angle as wrap

from .base import FRAME_DT, FRAMES_PER_STEP, MotionChunk, MotionGenerator, PlanPath, check_plan

XDIM, YDIM, HDIM, PHASES, NJ = 342, 311, 512, 50, 31
W = 12  # trajectory samples in the input: every 10th of 120 frames, index 6 is "now"
LENGTH, NOW = 120, 60

# file -> shape (per phase where the name has {:03d})
WEIGHT_FILES = {
    "W0_{:03d}.bin": (HDIM, XDIM),
    "W1_{:03d}.bin": (HDIM, HDIM),
    "W2_{:03d}.bin": (YDIM, HDIM),
    "b0_{:03d}.bin": (HDIM,),
    "b1_{:03d}.bin": (HDIM,),
    "b2_{:03d}.bin": (YDIM,),
    "Xmean.bin": (XDIM,),
    "Xstd.bin": (XDIM,),
    "Ymean.bin": (YDIM,),
    "Ystd.bin": (YDIM,),
    "character_parents.bin": (NJ,),
}

# The 31 joints of the PFNN character (the CMU skeleton its data was retargeted to).
JOINT_NAMES = (
    "Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
    "RHipJoint", "RightUpLeg", "RightLeg", "RightFoot", "RightToeBase",
    "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head",
    "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb",
    "RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1", "RThumb",
)  # fmt: skip
HEAD = JOINT_NAMES.index("Head")
FEET = (JOINT_NAMES.index("LeftFoot"), JOINT_NAMES.index("RightFoot"))

# Offsets in the output vector Y
OUT_TRAJ = 8  # 6 future samples x (pos x, pos z, dir x, dir z), 6 values each block
OUT_POS = 8 + 4 * 6
OUT_VEL = OUT_POS + NJ * 3
# offsets in the input vector X
IN_GAIT = 4 * W
IN_JOINTS = 10 * W


class PFNNWeightsError(ValueError):
    """The weights directory is missing, incomplete or holds files of the wrong size."""


def _layout_help() -> str:
    return (
        "expected the PFNN demo's network folder: W0_000.bin..W0_049.bin (512x342), "
        "W1_*.bin (512x512), W2_*.bin (311x512), b0_*/b1_* (512), b2_* (311), "
        "Xmean/Xstd (342), Ymean/Ystd (311), character_parents.bin (31), raw little-endian "
        "float32 (see docs/motion.md)"
    )


def _read(directory: Path, name: str, shape: tuple[int, ...]) -> np.ndarray:
    path = directory / name
    expected = int(np.prod(shape)) * 4
    if not path.is_file():
        raise PFNNWeightsError(f"PFNN weights: {path} is missing; {_layout_help()}")
    size = path.stat().st_size
    if size != expected:
        raise PFNNWeightsError(
            f"PFNN weights: {path} has {size} bytes, expected {expected} "
            f"({'x'.join(map(str, shape))} float32); {_layout_help()}"
        )
    return np.fromfile(path, dtype="<f4").reshape(shape)


# The camera's height once the published model stands (m): its Head joint plus
# PFNNConfig.eye_above_head_joint, measured from the weights. What the graph reports for pfnn
# before (or without) loading them; the generator itself reads its height from the pose.
STANDING_CAMERA_HEIGHT = 1.48


@dataclass(frozen=True)
class PFNNWeights:
    """The network, stacked per phase: ``W0[50, 512, 342]`` and so on."""

    W0: np.ndarray
    W1: np.ndarray
    W2: np.ndarray
    b0: np.ndarray
    b1: np.ndarray
    b2: np.ndarray
    Xmean: np.ndarray
    Xstd: np.ndarray
    Ymean: np.ndarray
    Ystd: np.ndarray
    parents: np.ndarray

    def forward(self, x: np.ndarray, phase: float) -> np.ndarray:
        """``Y`` for input ``X[342]`` at ``phase`` (radians): constant mode, ELU, denormalised."""
        i = int(PHASES * (phase % (2 * math.pi)) / (2 * math.pi)) % PHASES
        h = _elu(self.W0[i] @ ((x - self.Xmean) / self.Xstd) + self.b0[i])
        h = _elu(self.W1[i] @ h + self.b1[i])
        return (self.W2[i] @ h + self.b2[i]) * self.Ystd + self.Ymean


def _elu(x: np.ndarray) -> np.ndarray:
    return np.where(x > 0, x, np.expm1(np.minimum(x, 0)))


_CACHE: dict[str, PFNNWeights] = {}


def load_weights(directory: str | os.PathLike) -> PFNNWeights:
    """Load (once per process) the PFNN weights from ``directory``; clear errors if not there."""
    directory = Path(directory).expanduser()
    if not directory.is_dir():
        raise PFNNWeightsError(
            f"PFNN weights: {directory} is not a directory; pass --pfnn-weights DIR; "
            f"{_layout_help()}"
        )
    key = str(directory.resolve())
    if key in _CACHE:
        return _CACHE[key]
    arrays = {}
    for pattern, shape in WEIGHT_FILES.items():
        name = pattern.split("_{")[0] if "{" in pattern else pattern.removesuffix(".bin")
        if "{" in pattern:
            arrays[name] = np.stack(
                [_read(directory, pattern.format(i), shape) for i in range(PHASES)]
            )
        else:
            arrays[name] = _read(directory, pattern, shape)
    parents = arrays.pop("character_parents").astype(np.int32)
    weights = PFNNWeights(parents=parents, **arrays)
    if weights.Xstd.min() <= 0 or weights.Ystd.min() <= 0:
        raise PFNNWeightsError(f"PFNN weights: Xstd/Ystd in {directory} hold zeros or negatives")
    _CACHE[key] = weights
    return weights


@dataclass
class PFNNConfig:
    """How the plan steers the network."""

    bias_pos: float = 2.0
    """How fast the future positions bend toward the plan (the demo's 'responsive' 2.0)."""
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
    correction_time: float = 1.0
    """Drift from the plan is removed from the desired future over this many seconds."""
    warmup_frames: int = 60
    """Frames run standing still after ``reset`` so the pose settles."""
    pan_limits: tuple[float, float] = (-1.4, 1.4)
    tilt_limits: tuple[float, float] = (-1.0, 0.9)
    footprint_radius: float = 0.25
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


class PFNNGenerator(MotionGenerator):
    """PFNN driven by abstract plans (see the module docstring)."""

    name = "pfnn"
    joint_names = JOINT_NAMES
    foot_names = ("LeftFoot", "RightFoot")

    def __init__(self, weights_dir: str | os.PathLike, **config):
        self.config = PFNNConfig(**config)
        self.net = load_weights(weights_dir)
        self.parents = self.net.parents
        self.footprint_radius = self.config.footprint_radius
        self.scale_pos = _scale(self.config.bias_pos)[:, None]
        self.scale_dir = _scale(self.config.bias_dir)
        self.reset(np.zeros(6))
        self.camera_height = float(self.root[3])

    # -- state ---------------------------------------------------------------------------------

    @property
    def root(self) -> np.ndarray:
        x, y = self.traj_pos[NOW]
        eye = self.joints[HEAD, 2] + self.config.eye_above_head_joint
        return np.array([x, y, self.traj_yaw[NOW], eye])

    def reset(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        self.traj_pos = np.tile(state[:2], (LENGTH, 1))  # world metres
        self.traj_yaw = np.full(LENGTH, float(wrap(state[2])))
        self.gait = np.zeros((LENGTH, 6))  # stand, walk, jog, crouch, jump, bump
        self.phase = 0.0
        self.head = self._clamp_head(state[4:6])
        y = self.net.Ymean
        self.joints = self._joints_world(y[OUT_POS : OUT_POS + NJ * 3], state[:2], state[2])
        self.joint_vel = np.zeros((NJ, 3))
        self.contacts = np.ones(2)
        still = np.tile(state, (2, 1))
        path = PlanPath(still)
        for _ in range(self.config.warmup_frames):
            self._frame(path, 0.0)

    def generate(self, states: np.ndarray, M: int, dense: bool = False) -> MotionChunk:
        states = check_plan(states, M)
        path = PlanPath(states)
        roots, joints, contacts = [], [], []
        for k in range(M * FRAMES_PER_STEP):
            t = (k + 1) * FRAME_DT
            self._frame(path, t)
            self.head = self._clamp_head(path.at(t)[4:6])
            roots.append(self.root)
            joints.append(self.joints.copy())
            contacts.append(self.contacts.copy())
        last = slice(FRAMES_PER_STEP - 1, None, FRAMES_PER_STEP)
        roots_a, joints_a = np.array(roots), np.array(joints)
        head = np.array([self._clamp_head(s[4:6]) for s in states[1 : M + 1]])
        return MotionChunk(
            roots_a[last],
            joints_a[last].astype(np.float32),
            np.array(contacts, dtype=np.float64)[last],
            head,
            roots_a if dense else None,
            joints_a.astype(np.float32) if dense else None,
            np.array(contacts, dtype=np.float64) if dense else None,
        )

    # -- one frame -----------------------------------------------------------------------------

    def _frame(self, path: PlanPath, t: float) -> None:
        """Steer the trajectory toward the plan at time ``t``, run the network, apply it."""
        self._steer(path, t)
        y = self.net.forward(self._input(), self.phase)
        self._apply(y)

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
        self.contacts = np.array([max(y[4], y[5]), max(y[6], y[7])]) > 0.5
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

    def _joints_world(self, local: np.ndarray, root_xy: np.ndarray, yaw: float) -> np.ndarray:
        """Y's joint positions (cm, root frame x left, y up, z forward) -> world metres."""
        p = np.asarray(local, dtype=np.float64).reshape(NJ, 3) / 100.0
        return np.column_stack([root_xy + _world(p[:, [0, 2]], yaw), p[:, 1]])

    def _clamp_head(self, tilt_pan: np.ndarray) -> np.ndarray:
        c = self.config
        return np.array(
            [np.clip(tilt_pan[0], *c.tilt_limits), np.clip(wrap(tilt_pan[1]), *c.pan_limits)]
        )
