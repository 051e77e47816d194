"""Foot locking for a learned character: planted feet stay where they landed.

A kinematic generator such as PFNN places the feet relative to its root, so a foot the network
says is on the floor still slides a little (the network's own error), and any correction of the
root toward a plan slides it further. The usual remedy, which the PFNN authors' demo also runs,
is to pin each planted foot and bend the leg to reach it, on the displayed pose only: the
network keeps reading its own joints.

Per leg (hip, knee, ankle, toe joints, with heel and toe contact flags), every frame:

- the **pivot** is the heel while it is planted, else the toe while it is planted;
- while there is a pivot, the foot (ankle and toe together) is shifted horizontally by an
  offset that keeps the pivot where it was when it became the pivot (so a heel-to-toe roll
  hands over without a jump);
- when the foot lifts, the offset fades to zero over ``release_frames`` (the swing takes the
  foot back to where the network puts it);
- the offset is shortened where the leg could not reach the shifted ankle (the foot then slides
  by what was cut: real skating, and it is measured);
- the knee comes from two-link IK from the hip to the shifted ankle, bending the way the
  network's knee bends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .biped import two_link_ik


@dataclass
class _Leg:
    hip: int
    knee: int
    ankle: int
    toe: int
    offset: np.ndarray
    anchor: np.ndarray
    pivot: int | None = None  # 0 heel (ankle), 1 toe, None in the air
    toe_anchor: np.ndarray | None = None  # where the toe is pinned while the foot is flat
    released: np.ndarray | None = None  # the offset when the foot lifted
    since: int = 0  # frames since the foot lifted


class FootLock:
    """Pins planted feet on the displayed pose (module docstring).

    Args:
        legs: per leg, the joint indices ``(hip, knee, ankle, toe)``.
        release_frames: frames over which a lifted foot's offset fades to zero.
        reach: fraction of the leg's length (thigh + shin) the shifted ankle may be from the hip.
    """

    def __init__(
        self, legs: tuple[tuple[int, int, int, int], ...], release_frames: int = 10, reach=0.995
    ):
        self.layout = legs
        self.release_frames = max(int(release_frames), 1)
        self.reach = float(reach)
        self.reset()

    def reset(self) -> None:
        """Forget every pin: the next frame shows the network's feet."""
        self.legs = [_Leg(*ids, np.zeros(2), np.zeros(2)) for ids in self.layout]

    def apply(self, joints: np.ndarray, contacts: np.ndarray) -> np.ndarray:
        """Displayed joints ``[J, 3]`` for the network's ``joints [J, 3]`` and ``contacts
        [2 * legs]`` (heel, toe per leg, in the order of ``legs``; true = planted)."""
        out = np.array(joints, dtype=np.float64)
        for i, leg in enumerate(self.legs):
            heel, toe = bool(contacts[2 * i]), bool(contacts[2 * i + 1])
            self._update_offset(leg, out, 0 if heel else 1 if toe else None)
            self._update_toe(leg, out, heel and toe)
            self._limit_reach(leg, out)
            self._pose_leg(leg, out)
        return out

    def _update_offset(self, leg: _Leg, joints: np.ndarray, pivot: int | None) -> None:
        points = joints[[leg.ankle, leg.toe], :2]
        if pivot is None:
            if leg.pivot is not None:
                leg.released, leg.since = leg.offset.copy(), 0
            leg.pivot = None
            if leg.released is not None:
                leg.since += 1
                leg.offset = leg.released * max(0.0, 1.0 - leg.since / self.release_frames)
            return
        if pivot != leg.pivot:
            leg.anchor = points[pivot] + leg.offset  # where the pivot is shown now
            leg.pivot = pivot
        leg.offset = leg.anchor - points[pivot]

    def _update_toe(self, leg: _Leg, joints: np.ndarray, flat: bool) -> None:
        """A flat foot (heel and toe planted) keeps its toe pinned too, not only its heel."""
        if not flat:
            leg.toe_anchor = None
        elif leg.toe_anchor is None:
            leg.toe_anchor = joints[leg.toe, :2] + leg.offset  # where the toe is shown now

    def _limit_reach(self, leg: _Leg, joints: np.ndarray) -> None:
        """Shorten the offset so the leg reaches the shifted ankle (the pin slides along)."""
        hip, knee, ankle = joints[leg.hip], joints[leg.knee], joints[leg.ankle]
        length = self.reach * (np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
        base = ankle - hip
        o = np.array([*leg.offset, 0.0])
        if np.linalg.norm(base + o) <= length:
            return
        # largest s in [0, 1] with |base + s o| = length (base itself is within reach)
        a, b, c = o @ o, 2 * base @ o, base @ base - length**2
        disc = b * b - 4 * a * c
        s = (-b + math.sqrt(disc)) / (2 * a) if a > 1e-12 and disc >= 0 else 0.0
        s = min(max(s, 0.0), 1.0)
        slide = leg.offset * (s - 1.0)
        leg.offset = leg.offset + slide
        if leg.pivot is not None:
            leg.anchor = leg.anchor + slide
        if leg.toe_anchor is not None:
            leg.toe_anchor = leg.toe_anchor + slide

    def _pose_leg(self, leg: _Leg, joints: np.ndarray) -> None:
        if not np.any(leg.offset):
            return
        hip, knee, ankle = joints[leg.hip], joints[leg.knee], joints[leg.ankle]
        shift = np.array([*leg.offset, 0.0])
        thigh, shin = np.linalg.norm(knee - hip), np.linalg.norm(ankle - knee)
        bend = knee - (hip + ankle) / 2  # the network's knee direction
        new_knee, new_ankle = two_link_ik(hip, ankle + shift, thigh, shin, bend)
        toe = joints[leg.toe] + (new_ankle - ankle)
        if leg.toe_anchor is not None:  # flat: the toe stays pinned, the foot keeps its length
            toe = _toward(new_ankle, np.array([*leg.toe_anchor, toe[2]]), np.linalg.norm(toe - new_ankle))
        joints[leg.toe] = toe
        joints[leg.knee], joints[leg.ankle] = new_knee, new_ankle


def _toward(start: np.ndarray, target: np.ndarray, length: float) -> np.ndarray:
    """The point ``length`` from ``start`` toward ``target``."""
    d = target - start
    return start + d * (length / max(float(np.linalg.norm(d)), 1e-9))
