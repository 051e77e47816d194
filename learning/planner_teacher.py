"""A searcher that acts from the CPU recipe's own memory: a teacher whose labels a student can copy.

``frontier`` plans on a 10 cm map of its own and sweeps its head on a schedule of its own, so a
student that sees only the 30 cm ``EgoMemory`` learns its turns approximately. ``PlannerTeacher``
keeps the same ``EgoMemory`` (with the planner) that such a student keeps, built from the same
frames and the same executed actions, and acts from its vector alone:

- before the target is located it walks along ``memory.PLANNER``'s path to the best frontier,
  scanning its head from side to side (a triangle wave driven by the pan, not a clock), and turns
  on the spot when no frontier is left;
- once located it walks along the path to the target's estimate, slowing as the path ends, and
  aims its head at the estimate.

Its action is a function of the memory's vector, the head angles and the last action, i.e. of
what the student sees. It never reads the scene or the target (only odometry, ``info["body"]``).
In the full-body loop it reads the body's facts as the learned policy does
(``LearnedPolicy.prepare``): ``action_from_odometry``, ``blocked`` and ``body_radius``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from egoseek.sim.agent import wrap_angle

from .baselines import scan_pan
from .body import ACTION_DIM, MAX_STEP, PAN_LIMITS, TILT_LIMITS, read_body_info, sensed_state
from .memory import EgoMemory


@dataclass
class PlannerTeacherConfig:
    """Knobs of the planner teacher (metres and radians)."""

    memory_size: int = 64
    """The memory's egocentric side in cells (``sac_config.cpu()``'s)."""
    memory_cell: float = 0.3
    """The memory's cell size (``sac_config.cpu()``'s)."""
    walk_pan: float = 0.9
    """Amplitude of the head's side-to-side scan while exploring."""
    walk_tilt: float = -0.35
    """Head pitch while exploring: down enough to see tables and counters from 1.65 m."""
    stride: float = 0.6
    """How far ahead along the path each step aims (a full step when the path is longer)."""
    approach_distance: float = 0.2
    """Stop this far (horizontally) from the target's estimate."""
    lateral: bool = True
    """Side-step towards the path (False: only turn and walk forward, as a differential-drive
    base like fetch must)."""


class PlannerTeacher:
    """Walk the memory's planned path; scan while exploring, look at the target once located."""

    def __init__(self, config: PlannerTeacherConfig | None = None):
        self.cfg = config or PlannerTeacherConfig()
        self.name = "planner" if self.cfg.lateral else "planner-forward"
        self.memory = EgoMemory(self.cfg.memory_size, self.cfg.memory_cell, planner=True)
        self.reset()

    def reset(self, info: dict | None = None) -> None:
        self.memory.reset()
        self.last_action = np.zeros(ACTION_DIM, np.float32)
        """What was executed last: the trainer sets it when a student drove (as for the student),
        so that both memories mark the same blocked moves."""
        self.scan_direction = 1.0

    def act(self, obs: dict, deterministic: bool = True, info: dict | None = None) -> np.ndarray:
        body, state = sensed_state(obs, info, "the planner searcher")
        memory = self.memory
        self.last_action = read_body_info(memory, body, state, self.last_action)
        memory.observe(obs["depth"][0], obs["mask"], state, self.last_action)
        known, t_fwd, t_left, t_up, blocked, p_fwd, p_left, p_len, found = memory.vector
        path = (p_fwd, p_left, p_len * 10.0) if found else None
        if known:
            action = self._approach(state, t_fwd * 5.0, t_left * 5.0, t_up * 2.0, path,
                                    blocked=bool(blocked))  # fmt: skip
        else:
            action = self._explore(state, path)
        self.last_action = action.copy()
        return action

    def _explore(self, state: np.ndarray, path) -> np.ndarray:
        if path is None:  # nothing left to explore from here: turn on the spot and look
            return self._command(state, None, tilt=self.cfg.walk_tilt, pan=0.0, turn=1.0)
        step = min(path[2], self.cfg.stride)
        return self._command(state, (path[0] * step, path[1] * step), tilt=self.cfg.walk_tilt,
                             pan=self._scan(state))  # fmt: skip

    def _approach(self, state: np.ndarray, forward: float, left: float, up: float, path,
                  blocked: bool = False):  # fmt: skip
        distance = math.hypot(forward, left)
        move = None
        if path is not None and path[2] > 0:
            step = min(path[2], self.cfg.stride, max(distance - self.cfg.approach_distance, 0.0))
            move = (path[0] * step, path[1] * step) if step > 0.02 else None
        elif distance > self.cfg.approach_distance and not blocked:
            # on the path's last cell: straight at it, unless pressed against something there
            step = min(self.cfg.stride, distance - self.cfg.approach_distance)
            move = (forward / distance * step, left / distance * step)
        bearing = math.atan2(left, forward)
        tilt = math.atan2(up, max(distance, 1e-3))
        return self._command(state, move, tilt=tilt, pan=bearing, face=bearing, pan_is_body=True)

    def _scan(self, state: np.ndarray) -> float:
        goal, self.scan_direction = scan_pan(state[5], self.scan_direction, self.cfg.walk_pan)
        return float(goal)

    def _command(self, state, move, tilt, pan, turn=0.0, face=None, pan_is_body=False):
        """Normalised action stepping by ``move`` (body-frame metres) and putting the head at
        (tilt, pan); ``pan_is_body``: ``pan`` is a bearing from the body now, kept on the same
        world direction while the body turns. Without a move, turn to ``face`` (or by ``turn``)."""
        action = np.zeros(ACTION_DIM)
        if move is not None:
            heading = math.atan2(move[1], move[0])
            action[2] = heading / MAX_STEP[2]
            if abs(heading) < 0.8:  # walk forward once roughly facing the way
                action[0] = move[0] / MAX_STEP[0]
            action[1] = move[1] / MAX_STEP[1] if self.cfg.lateral else 0.0
        elif face is not None:
            action[2] = face / MAX_STEP[2]
        else:
            action[2] = turn
        dyaw = float(np.clip(action[2], -1, 1)) * MAX_STEP[2]
        pan_goal = wrap_angle(pan - dyaw) if pan_is_body else pan
        action[3] = (float(np.clip(tilt, *TILT_LIMITS)) - state[4]) / MAX_STEP[3]
        action[4] = (float(np.clip(pan_goal, *PAN_LIMITS)) - state[5]) / MAX_STEP[4]
        return np.clip(action, -1.0, 1.0).astype(np.float32)
