"""``biped``: a procedural, phase-based walking humanoid of 1.65 m that needs no weights.

How it walks, every 1/60 s frame:

1. **Root.** The pelvis follows the plan's root path in time, rate-limited by ``max_speed`` and
   ``max_turn_rate`` (within the limits it is on the plan exactly).
2. **Footsteps.** A foot steps when it is away from where it should stand (``step_trigger``)
   relative to the root where the plan will be half a step after it lands; the target is that
   spot, ``step_width / 2`` to its side. Feet alternate; moving backward or turning gives
   backward and turning steps for free. A standing plan lets both feet settle and stop.
3. **Phase.** A step of duration ``step_time`` (shorter when fast) is a swing (the first
   ``swing_fraction``: the foot is in the air on a sine arc, smoothstep along the ground)
   followed by double support. A stance foot never moves: it is fixed on the floor until
   it lifts.
4. **Body.** The pelvis bobs ``bob`` metres with the swing phase (this is the camera-height
   noise the policy was trained for), drops further if a leg could not reach its foot, and
   the legs are solved with an analytic two-link IK (knees bend forward). Arms swing against
   the legs; the head takes the plan's pan and tilt within human neck limits.

Proportions follow Winter's anthropometric fractions of body height (Biomechanics and Motor
Control of Human Movement): hip 0.530 H, knee 0.285 H, ankle 0.039 H, shoulder 0.818 H, eyes
about 0.936 H, so the camera (the eyes) is at about 1.54 m for H = 1.65 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from egoseek.sim.agent import wrap_angle as wrap
from egoseek.sim.dimensions import BODY_RADIUS

from .base import FRAME_DT, FRAMES_PER_STEP, MotionChunk, MotionGenerator, PlanPath, check_plan


@dataclass
class BipedConfig:
    """Body size, gait and limits of the procedural walker."""

    height: float = 1.65
    """Standing height, top of the head (m)."""
    max_speed: float = 1.6
    """The root's speed limit (m/s): a brisk walk."""
    max_turn_rate: float = 3.0
    """The root's turn-rate limit (rad/s)."""
    step_time: float = 0.55
    """Duration of one step (half a gait cycle) at a standstill (s); shortens with speed."""
    min_step_time: float = 0.4
    """Shortest step (s), reached at 1.5 m/s."""
    swing_fraction: float = 0.75
    """Part of a step the swing foot is in the air; the rest is double support."""
    step_width: float = 0.18
    """Lateral distance between the feet (m)."""
    step_height: float = 0.08
    """Swing foot clearance at mid-swing (m)."""
    bob: float = 0.03
    """Pelvis bob while walking, peak to peak (m)."""
    step_trigger: float = 0.04
    """A foot steps when it is this far (m) from its target spot..."""
    step_trigger_yaw: float = 0.15
    """...or turned this much (rad) from the body."""
    pan_limits: tuple[float, float] = (-1.4, 1.4)
    """Neck yaw range (rad, + = left)."""
    tilt_limits: tuple[float, float] = (-1.0, 0.9)
    """Neck pitch range (rad, + = up)."""
    body_radius: float = BODY_RADIUS
    """The disc the body occupies on the floor (m): shoulders and swinging arms, the person the
    abstract agent's cylinder stands for (``sim.dimensions.BODY_RADIUS``)."""


JOINT_PARENTS = (
    ("pelvis", -1),
    ("chest", 0),
    ("neck", 1),
    ("head", 2),  # the eyes: the camera
    ("hip_l", 0),
    ("knee_l", 4),
    ("ankle_l", 5),
    ("toe_l", 6),
    ("hip_r", 0),
    ("knee_r", 8),
    ("ankle_r", 9),
    ("toe_r", 10),
    ("shoulder_l", 1),
    ("elbow_l", 12),
    ("wrist_l", 13),
    ("shoulder_r", 1),
    ("elbow_r", 15),
    ("wrist_r", 16),
)
ANKLES = (6, 10)
SIDE = (1.0, -1.0)  # left foot is at +y in the body frame


@dataclass
class _Step:
    """One footstep in progress: which foot, when, from where to where."""

    foot: int
    start: float
    duration: float
    lift_xy: np.ndarray
    lift_yaw: float
    target_xy: np.ndarray
    target_yaw: float


def smoothstep(s: float) -> float:
    return s * s * (3 - 2 * s)


def two_link_ik(hip: np.ndarray, ankle: np.ndarray, l1: float, l2: float, forward: np.ndarray):
    """Knee position for a leg from ``hip`` to ``ankle`` with the knee bending toward
    ``forward``; returns (knee, reached ankle). The ankle is pulled in if out of reach."""
    d = ankle - hip
    dist = float(np.linalg.norm(d))
    axis = d / max(dist, 1e-9)
    dist = min(max(dist, abs(l1 - l2) + 1e-6), l1 + l2 - 1e-9)
    along = (l1 * l1 - l2 * l2 + dist * dist) / (2 * dist)
    out = math.sqrt(max(l1 * l1 - along * along, 0.0))
    bend = forward - axis * float(forward @ axis)
    bend /= max(float(np.linalg.norm(bend)), 1e-9)
    return hip + axis * along + bend * out, hip + axis * dist


class BipedGenerator(MotionGenerator):
    """A procedural walking humanoid (see the module docstring)."""

    name = "biped"
    joint_names = tuple(j[0] for j in JOINT_PARENTS)
    parents = np.array([j[1] for j in JOINT_PARENTS], dtype=np.int32)
    foot_names = ("ankle_l", "ankle_r")

    def __init__(self, **config):
        c = self.config = BipedConfig(**config)
        h = c.height
        self.body_radius = c.body_radius
        self.max_speed = c.max_speed
        self.hip_height = 0.530 * h
        self.thigh = (0.530 - 0.285) * h
        self.shin = (0.285 - 0.039) * h
        self.ankle_height = 0.039 * h
        self.foot_length = 0.152 * h
        self.chest_up = (0.720 - 0.530) * h
        self.neck_up = (0.870 - 0.720) * h
        self.eye_offset = np.array([0.06 * h, 0.0, (0.936 - 0.870) * h])  # neck -> eyes
        self.shoulder_up = (0.818 - 0.720) * h
        self.shoulder_half = 0.110 * h
        self.hip_half = 0.055 * h
        self.upper_arm, self.forearm = 0.186 * h, 0.146 * h
        self.camera_height = 0.870 * h + self.eye_offset[2] - 0.005
        self.reset(np.array([0.0, 0.0, 0.0, self.camera_height, 0.0, 0.0]))

    # -- state -------------------------------------------------------------------------------

    @property
    def root(self) -> np.ndarray:
        return np.array([*self.pose, self.joints[3, 2]])

    def reset(self, state: np.ndarray) -> None:
        state = np.asarray(state, dtype=np.float64)
        self.pose = state[:3].copy()
        self.head = self._clamp_head(state[4:6])
        self.clock = 0.0
        self.step: _Step | None = None
        self.next_foot = 0
        self.feet_xy = np.stack([self._home(self.pose, f) for f in (0, 1)])
        self.feet_yaw = np.full(2, self.pose[2])
        self.joints = self._pose_joints(swing_height=np.zeros(2), progress=1.0)

    def generate(self, states: np.ndarray, M: int, dense: bool = False) -> MotionChunk:
        states = check_plan(states, M)
        path = PlanPath(states)
        t0 = self.clock
        frames_roots, frames_joints, contacts = [], [], []
        for k in range(M * FRAMES_PER_STEP):
            t = k * FRAME_DT
            self._follow_root(path.at(t + FRAME_DT))
            self.head = self._clamp_head(path.at(t + FRAME_DT)[4:6])
            self.clock = t0 + t + FRAME_DT
            contact = self._update_feet(path, t + FRAME_DT)
            frames_roots.append(self.root)
            frames_joints.append(self.joints)
            contacts.append(contact)
        last = slice(FRAMES_PER_STEP - 1, None, FRAMES_PER_STEP)
        roots, joints = np.array(frames_roots), np.array(frames_joints)
        head = np.array([self._clamp_head(s[4:6]) for s in states[1 : M + 1]])
        return MotionChunk(
            roots[last],
            joints[last],
            np.array(contacts)[last],
            head,
            roots if dense else None,
            joints if dense else None,
            np.array(contacts) if dense else None,
        )

    # -- root and footsteps --------------------------------------------------------------------

    def _follow_root(self, ref: np.ndarray) -> None:
        """Move the root toward the plan's state, within the speed and turn-rate limits."""
        c = self.config
        d = ref[:2] - self.pose[:2]
        dist = float(np.linalg.norm(d))
        if dist > c.max_speed * FRAME_DT:
            d *= c.max_speed * FRAME_DT / dist
        dyaw = float(
            np.clip(wrap(ref[2] - self.pose[2]), *(np.array([-1, 1]) * c.max_turn_rate * FRAME_DT))
        )
        self.pose = np.array(
            [self.pose[0] + d[0], self.pose[1] + d[1], float(wrap(self.pose[2] + dyaw))]
        )

    def _home(self, pose: np.ndarray, foot: int) -> np.ndarray:
        """Where ``foot`` stands under a body at ``pose``."""
        half = SIDE[foot] * self.config.step_width / 2
        return pose[:2] + half * np.array([-math.sin(pose[2]), math.cos(pose[2])])

    def _step_time(self, speed: float) -> float:
        c = self.config
        u = min(speed / 1.5, 1.0)
        return c.step_time + (c.min_step_time - c.step_time) * u

    def _foot_error(self, pose: np.ndarray, foot: int) -> tuple[float, float]:
        dist = float(np.linalg.norm(self.feet_xy[foot] - self._home(pose, foot)))
        return dist, abs(float(wrap(self.feet_yaw[foot] - pose[2])))

    def _start_step(self, path: PlanPath, t: float) -> None:
        """Begin a step if a foot is away from its spot where the body is about to be."""
        c = self.config
        speed = float(np.linalg.norm(path.velocity(t)[:2]))
        duration = self._step_time(speed)
        land = t + c.swing_fraction * duration
        ahead = path.at(land + duration / 2)[:3]
        ahead[2] = float(wrap(ahead[2]))
        errors = [self._foot_error(ahead, f) for f in (0, 1)]
        needs = [e[0] > c.step_trigger or e[1] > c.step_trigger_yaw for e in errors]
        foot = self.next_foot
        if not needs[foot]:
            if not needs[1 - foot]:
                return
            foot = 1 - foot
        self.step = _Step(
            foot,
            self.clock,
            duration,
            self.feet_xy[foot].copy(),
            float(self.feet_yaw[foot]),
            self._home(ahead, foot),
            float(ahead[2]),
        )
        self.next_foot = 1 - foot

    def _update_feet(self, path: PlanPath, t: float) -> np.ndarray:
        """Advance the footstep phase; set the joints; return the feet's contact flags."""
        if self.step is not None and self.clock >= self.step.start + self.step.duration - 1e-9:
            self.step = None
        if self.step is None:
            self._start_step(path, t)
        swing_height = np.zeros(2)
        contact = np.ones(2)
        progress = 1.0
        if self.step is not None:
            st = self.step
            progress = min(
                (self.clock - st.start) / (self.config.swing_fraction * st.duration), 1.0
            )
            s = smoothstep(progress)
            f = st.foot
            self.feet_xy[f] = st.lift_xy + (st.target_xy - st.lift_xy) * s
            self.feet_yaw[f] = st.lift_yaw + float(wrap(st.target_yaw - st.lift_yaw)) * s
            if progress < 1.0:
                length = float(np.linalg.norm(st.target_xy - st.lift_xy))
                clearance = min(self.config.step_height, 0.02 + 0.5 * length)
                swing_height[f] = clearance * math.sin(math.pi * progress)
                contact[f] = 0.0
        self.joints = self._pose_joints(swing_height, progress if self.step else 1.0)
        return contact

    # -- skeleton ------------------------------------------------------------------------------

    def _pose_joints(self, swing_height: np.ndarray, progress: float) -> np.ndarray:
        """All joint positions from the root, the feet and the head angles."""
        c = self.config
        x, y, yaw = self.pose
        fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
        left = np.array([-math.sin(yaw), math.cos(yaw), 0.0])
        walking = self.step is not None
        ankles = np.array([[*self.feet_xy[f], self.ankle_height + swing_height[f]] for f in (0, 1)])
        # pelvis height: the bob while walking, lowered further if a leg cannot reach
        z = self.hip_height - 0.01
        if walking:
            z -= c.bob * (1.0 - math.sin(math.pi * progress))
        reach = self.thigh + self.shin - 1e-4
        for f in (0, 1):
            hip_xy = np.array([x, y]) + SIDE[f] * self.hip_half * left[:2]
            horiz = float(np.linalg.norm(ankles[f, :2] - hip_xy))
            z = min(z, ankles[f, 2] + math.sqrt(max(reach**2 - horiz**2, 0.0)))
        pelvis = np.array([x, y, z])
        chest = pelvis + np.array([0, 0, self.chest_up])
        neck = chest + np.array([0, 0, self.neck_up])
        joints = np.zeros((len(self.joint_names), 3))
        joints[0], joints[1], joints[2] = pelvis, chest, neck
        joints[3] = neck + self._head_offset(yaw)
        for f, (hip_i, knee_i, ankle_i, toe_i) in enumerate(((4, 5, 6, 7), (8, 9, 10, 11))):
            hip = pelvis + SIDE[f] * self.hip_half * left
            knee, ankle = two_link_ik(hip, ankles[f], self.thigh, self.shin, fwd)
            fy = self.feet_yaw[f]
            toe = ankle + np.array(
                [
                    0.75 * self.foot_length * math.cos(fy),
                    0.75 * self.foot_length * math.sin(fy),
                    -self.ankle_height,
                ]
            )
            joints[hip_i], joints[knee_i], joints[ankle_i], joints[toe_i] = hip, knee, ankle, toe
        for f, (sh_i, el_i, wr_i) in enumerate(((12, 13, 14), (15, 16, 17))):
            shoulder = (
                chest + np.array([0, 0, self.shoulder_up]) + SIDE[f] * self.shoulder_half * left
            )
            # the arm swings with the opposite foot's lead over the pelvis
            lead = float((ankles[1 - f, :2] - pelvis[:2]) @ fwd[:2])
            swing = float(np.clip(0.8 * lead, -0.5, 0.5))
            down = np.array([0, 0, -1.0])
            elbow = shoulder + self.upper_arm * (math.cos(swing) * down + math.sin(swing) * fwd)
            bend = swing + 0.3
            wrist = elbow + self.forearm * (math.cos(bend) * down + math.sin(bend) * fwd)
            joints[sh_i], joints[el_i], joints[wr_i] = shoulder, elbow, wrist
        return joints

    def _head_offset(self, yaw: float) -> np.ndarray:
        """Neck-to-eyes vector for the body heading and the head's tilt and pan."""
        tilt, pan = self.head
        ox, _, oz = self.eye_offset
        # pitch up by ``tilt`` about the neck, then yaw by body yaw + pan
        fx = ox * math.cos(tilt) - oz * math.sin(tilt)
        fz = ox * math.sin(tilt) + oz * math.cos(tilt)
        heading = yaw + pan
        return np.array([fx * math.cos(heading), fx * math.sin(heading), fz])

    def _clamp_head(self, tilt_pan: np.ndarray) -> np.ndarray:
        c = self.config
        return np.array(
            [np.clip(tilt_pan[0], *c.tilt_limits), np.clip(wrap(tilt_pan[1]), *c.pan_limits)]
        )
