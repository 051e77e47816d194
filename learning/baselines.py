"""Baseline searchers with the policy interface: ``reset(info)``, ``act(obs, deterministic, info)``.

- ``RandomPolicy``: uniform random actions.
- ``NoisyPolicy``: the paper's noisy search (section 6.2's comparison): a trained policy once the
  target is visible, uniform random actions before.
- ``FrontierPolicy``: the classical searcher a robotics user would otherwise pick. It builds a
  2-D occupancy map (``mapping.py``) from the depth frames and its own odometry (``info["body"]``,
  what wheel or visual odometry gives a robot; it never reads the scene or the target), drives to
  the nearest frontier between seen floor and unknown space, sweeps its head across the room at
  each stop, and walks to the target as soon as the mask shows it, keeping it centred in view.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from egoseek.sim.agent import wrap_angle
from egoseek.sim.dimensions import BODY_RADIUS

from .body import ACTION_DIM, MAX_STEP, PAN_LIMITS, TILT_LIMITS, sensed_state
from .mapping import (
    CORE_SHARE,
    GridConfig,
    OccupancyMap,
    depth_points,
    grid_distances,
    locate_target,
    target_visible,
)


def scan_pan(pan: float, direction: float, amplitude: float) -> tuple[float, float]:
    """The walking head scan: the next pan goal and direction, side to side at full speed
    between +-``amplitude``, turning back at the ends. It depends only on the pan and the last
    pan direction (what the previous action shows), so a policy can learn it, unlike a clock."""
    goal = pan + direction * MAX_STEP[4]
    if abs(goal) >= amplitude:
        return math.copysign(amplitude, goal), -direction
    return goal, direction


class RandomPolicy:
    """Uniform random actions in [-1, 1]^5."""

    name = "random"

    def __init__(self, seed: int | None = None):
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reseed(self, episode_seed: int) -> None:
        """Draw this episode's actions from (seed, episode seed): the same actions whichever
        episodes ran before it (evaluation over Ray workers), also for an unseeded policy."""
        tail = () if self.seed is None else (self.seed,)
        self.rng = np.random.default_rng([episode_seed, *tail])

    def reset(self, info: dict | None = None) -> None:
        pass

    def act(self, obs: dict, deterministic: bool = True, info: dict | None = None) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, ACTION_DIM).astype(np.float32)


class NoisyPolicy:
    """Random actions until the target is first seen, then ``inner`` (a trained policy)."""

    name = "noisy"

    def __init__(self, inner, seed: int | None = None):
        self.inner = inner
        self.random = RandomPolicy(seed)
        self.seen = False

    def reseed(self, episode_seed: int) -> None:
        """The random actions of this episode from its seed (``RandomPolicy.reseed``), and
        those of a random ``inner`` (``noisy:random``)."""
        self.random.reseed(episode_seed)
        reseed = getattr(self.inner, "reseed", None)
        if callable(reseed):
            reseed(episode_seed)

    def reset(self, info: dict | None = None) -> None:
        self.seen = False
        self.inner.reset(info)

    def act(self, obs: dict, deterministic: bool = True, info: dict | None = None) -> np.ndarray:
        self.seen = self.seen or target_visible(obs)
        if self.seen:
            return self.inner.act(obs, deterministic=deterministic, info=info)
        if getattr(self.inner, "needs_state", False):  # a policy with a map sees every frame
            self.inner.act(obs, deterministic=deterministic, info=info)
        action = self.random.act(obs)
        if hasattr(self.inner, "last_action"):
            self.inner.last_action = action.copy()  # what was executed
        return action


# -- the frontier searcher -------------------------------------------------------------------


@dataclass
class FrontierConfig:
    """Knobs of the frontier searcher (metres and radians)."""

    cell: float = 0.1
    """Occupancy grid cell size."""
    extent: float = 30.0
    """Side of the square map, centred on the start."""
    body_radius: float = BODY_RADIUS
    """The body's cylinder radius (m; the abstract agent's, ``sim.dimensions.BODY_RADIUS``)."""
    inflate: float = 0.1
    """Extra clearance kept from mapped obstacles when planning."""
    obstacle_z: tuple[float, float] = (0.05, 1.9)
    """Heights of a depth point that block the body (the simulator's footprint band)."""
    pixel_stride: int = 3
    """Use every n-th pixel of each row and column for mapping."""
    sweep_tilt: float = -0.35
    """Head pitch while sweeping: down enough to see tables and counters from 1.65 m."""
    sweep_steps: int = 7
    """Head positions visited in the gaze sweep at each stop (from left to right)."""
    walk_pan: float = 0.9
    """Amplitude of the head's side-to-side scan while walking (0: look where the body goes)."""
    lateral: bool = True
    """Side-step towards waypoints (False: only turn and walk forward)."""
    reach: float = 0.3
    """A frontier goal is reached within this distance."""
    approach_distance: float = 0.2
    """Stop this far (horizontally) from the estimated target."""
    replan_every: int = 4
    """Steps between re-plans of the path to the current goal."""
    unknown_cost: float = 3.0
    """Cost per cell of crossing unknown space on the way to a seen target (seen floor: 1)."""
    smooth: bool = False
    """Walk forward at a speed that falls with the heading error (cos^2) instead of only when
    within 0.8 rad of the waypoint: a teacher whose actions change smoothly with the state is
    easier to clone (an average of "walk" and "stop" walks into furniture)."""

    @property
    def grid(self) -> GridConfig:
        """The cells of the searcher's occupancy map."""
        return GridConfig(self.cell, self.extent, self.obstacle_z)


class FrontierPolicy:
    """Frontier exploration with gaze sweeps, then a direct approach once the target is seen."""

    name = "frontier"

    def __init__(self, config: FrontierConfig | None = None):
        self.cfg = config or FrontierConfig()
        self.map: OccupancyMap | None = None

    def reset(self, info: dict | None = None) -> None:
        self.map = None
        self.goal: np.ndarray | None = None
        self.path: list[np.ndarray] = []
        self.target_xyz: np.ndarray | None = None
        self.sweep: list[float] = []  # pan angles still to visit at this stop
        self.steps = 0
        self.visited_goals: list[np.ndarray] = []
        self.collisions = 0
        self.last_move = np.zeros(2)  # the last commanded translation, world frame
        self.scan_direction = 1.0  # the walking head scan's pan direction (+1: to the left)

    # -- perception --------------------------------------------------------------------------

    def _camera_points(self, depth: np.ndarray, state: np.ndarray):
        return depth_points(depth, state, self.cfg.pixel_stride)

    def _locate_target(self, obs: dict, state: np.ndarray) -> np.ndarray | None:
        return locate_target(np.asarray(obs["depth"][0]), np.asarray(obs["mask"]), state)

    # -- planning ----------------------------------------------------------------------------

    def _cost(self, unknown_ok: bool) -> np.ndarray:
        """Per-cell travel cost: 1 on seen floor away from mapped obstacles; with ``unknown_ok``
        also unknown cells inside the seen area's bounding box, at ``unknown_cost``; else inf."""
        grid = self.map.grid()
        blocked = grid == OccupancyMap.OBSTACLE
        clearance = ndimage.distance_transform_edt(~blocked) * self.cfg.cell
        clear = clearance > self.cfg.body_radius
        # closer than body_radius + inflate is allowed but dear: a body that touched an obstacle
        # stands inside that margin, and a hard one would leave it no way out
        margin = clearance <= self.cfg.body_radius + self.cfg.inflate
        cost = np.where((grid == OccupancyMap.FREE) & clear, 1.0 + 4.0 * margin, np.inf)
        if unknown_ok:
            rows, cols = np.nonzero(grid != OccupancyMap.UNKNOWN)
            box = np.zeros_like(clear)
            box[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1] = True
            cost[(grid == OccupancyMap.UNKNOWN) & clear & box] = self.cfg.unknown_cost
        return cost

    def _plan(self, state: np.ndarray, goal_xy: np.ndarray | None) -> list[np.ndarray]:
        """Waypoints to ``goal_xy`` (or to the best frontier when None). Exploration plans over
        seen floor only; the approach to a seen target may cross unknown space (optimistic)."""
        cost = self._cost(unknown_ok=goal_xy is not None)
        start = self.map.cells(state[:2])
        cost[start] = 1.0
        dist, pred = grid_distances(cost, start)
        if goal_xy is None:
            goal = self._best_frontier(dist)
        else:
            gr, gc = self.map.cells(goal_xy)
            reachable = np.argwhere(np.isfinite(dist))
            if len(reachable) == 0:
                return []
            d2 = (reachable[:, 0] - gr) ** 2 + (reachable[:, 1] - gc) ** 2
            goal = tuple(reachable[int(np.argmin(d2 + 0.1 * dist[tuple(reachable.T)]))])
        if goal is None:
            return []
        cells, node, n_cols = [], goal[0] * dist.shape[1] + goal[1], dist.shape[1]
        while node >= 0 and len(cells) < 10_000:
            cells.append(divmod(int(node), n_cols))
            node = pred[node]
        return [self.map.centre(r, c) for r, c in reversed(cells)][1:]

    def _best_frontier(self, dist: np.ndarray) -> tuple[int, int] | None:
        """The nearest reachable free cell next to unknown space, not too close to old goals."""
        grid = self.map.grid()
        unknown = grid == OccupancyMap.UNKNOWN
        near_unknown = ndimage.binary_dilation(unknown, iterations=1)
        frontier = near_unknown & np.isfinite(dist) & (grid == OccupancyMap.FREE)
        # prefer frontiers with more unknown space around them
        gain = ndimage.uniform_filter(unknown.astype(np.float32), size=9)
        cost = dist + 1.0 - 25.0 * gain  # cells; a rich frontier is worth a small detour
        cost[~frontier] = np.inf
        cost[dist < 0.8 / self.cfg.cell] = np.inf  # do not stop where we already stand
        for g in self.visited_goals:
            r, c = self.map.cells(g)
            cost[max(0, r - 5) : r + 6, max(0, c - 5) : c + 6] = np.inf
        if not np.isfinite(cost).any():
            return None
        return tuple(int(v) for v in np.unravel_index(np.argmin(cost), cost.shape))

    # -- acting ------------------------------------------------------------------------------

    def act(self, obs: dict, deterministic: bool = True, info: dict | None = None) -> np.ndarray:
        _, state = sensed_state(obs, info, "the frontier searcher")
        if self.map is None:
            self.reset()
            self.map = OccupancyMap(self.cfg.grid, state[:2])
        camera, points, hit = self._camera_points(np.asarray(obs["depth"][0]), state)
        self.map.integrate(camera, points, hit)
        self.map.clear_footprint(state[:2], CORE_SHARE * self.cfg.body_radius)
        self.steps += 1
        collisions = int(info.get("collisions", 0))
        if collisions > self.collisions:  # the last move was blocked: map what stopped it
            self._mark_blocked(state)
            self.path = []
        self.collisions = collisions

        if target_visible(obs):
            located = self._locate_target(obs, state)
            if located is not None:
                self.target_xyz = located
        if self.target_xyz is not None:
            return self._approach(obs, state)
        return self._explore(state)

    def _explore(self, state: np.ndarray) -> np.ndarray:
        if self.sweep:  # at a stop: turn the head through the sweep, body still, tilt zig-zag
            pan = self.sweep.pop(0)
            tilt = self.cfg.sweep_tilt + (0.35 if len(self.sweep) % 2 else -0.2)
            return self._command(state, move=None, tilt=tilt, pan=pan)
        reached = self.goal is not None and np.hypot(*(self.goal - state[:2])) < self.cfg.reach
        if reached or self.goal is None or not self.path or self.steps % self.cfg.replan_every == 0:
            if reached:
                self.visited_goals.append(self.goal)
                self.sweep = list(
                    np.linspace(PAN_LIMITS[0], PAN_LIMITS[1], self.cfg.sweep_steps)[::-1]
                )
                self.goal = None
                return self._explore(state)
            self.path = self._plan(state, None)
            self.goal = self.path[-1] if self.path else None
        if not self.path:  # nothing left to explore from here: turn on the spot and look
            return self._command(state, move=None, tilt=self.cfg.sweep_tilt, pan=0.0, turn=1.0)
        return self._command(
            state, move=self._next_waypoint(state), tilt=self.cfg.sweep_tilt, pan=self._scan(state)
        )

    def _scan(self, state: np.ndarray) -> float:
        """The head's pan goal while walking (``scan_pan``; 0 without a scan)."""
        if self.cfg.walk_pan <= 0:
            return 0.0
        goal, self.scan_direction = scan_pan(state[5], self.scan_direction, self.cfg.walk_pan)
        return float(goal)

    def _approach(self, obs: dict, state: np.ndarray) -> np.ndarray:
        """Walk towards the estimated target and keep the head on it."""
        target = self.target_xyz
        offset = target[:2] - state[:2]
        distance = float(np.hypot(*offset))
        if self.steps % self.cfg.replan_every == 0 or not self.path:
            self.path = self._plan(state, target[:2])
        move = None
        if distance > self.cfg.approach_distance:
            move = self._next_waypoint(state) if self.path else target[:2]
        # aim the head at the target: pan relative to the body, tilt from the height difference
        bearing = math.atan2(offset[1], offset[0])
        pan = wrap_angle(bearing - state[2])
        tilt = math.atan2(target[2] - state[3], max(distance, 1e-3))
        return self._command(state, move=move, tilt=tilt, pan=pan, face=bearing)

    def _mark_blocked(self, state: np.ndarray) -> None:
        """An obstacle just beyond the body, in the direction it last tried to move."""
        norm = float(np.hypot(*self.last_move))
        if norm < 1e-6:
            return
        ahead = state[:2] + self.last_move / norm * (self.cfg.body_radius + 0.5 * self.cfg.cell)
        r, c = self.map.cells(ahead)
        self.map.obstacle_hits[r, c] += 1

    def _next_waypoint(self, state: np.ndarray) -> np.ndarray:
        while len(self.path) > 1 and np.hypot(*(self.path[0] - state[:2])) < 0.15:
            self.path.pop(0)
        return self.path[0]

    def _command(self, state, move, tilt, pan, turn=0.0, face=None) -> np.ndarray:
        """Normalised action that moves towards ``move`` (xy) and puts the head at (tilt, pan)."""
        action = np.zeros(ACTION_DIM)
        yaw = state[2]
        if move is not None:
            offset = np.asarray(move) - state[:2]
            c, s = math.cos(yaw), math.sin(yaw)
            forward, lateral = c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]
            heading = math.atan2(offset[1], offset[0])
            action[2] = wrap_angle(heading - yaw) / MAX_STEP[2]
            if self.cfg.smooth:
                error = wrap_angle(heading - yaw)
                speed = math.cos(error) ** 2 if abs(error) < math.pi / 2 else 0.0
                action[0] = speed * math.hypot(forward, lateral) / MAX_STEP[0]
            elif abs(wrap_angle(heading - yaw)) < 0.8:  # walk forward once roughly facing the goal
                action[0] = forward / MAX_STEP[0]
            action[1] = lateral / MAX_STEP[1] if self.cfg.lateral else 0.0
            step = np.clip(action[:2], -1, 1) * MAX_STEP[:2]
            self.last_move = np.array([c * step[0] - s * step[1], s * step[0] + c * step[1]])
        else:
            self.last_move = np.zeros(2)
        if move is None and face is not None:
            action[2] = wrap_angle(face - yaw) / MAX_STEP[2]
        elif move is None:
            action[2] = turn
        # the head's goal is absolute; the action is the change, relative to the body turning
        dyaw = float(np.clip(action[2], -1, 1)) * MAX_STEP[2]
        pan_goal = float(np.clip(pan - dyaw if face is not None else pan, *PAN_LIMITS))
        action[3] = (float(np.clip(tilt, *TILT_LIMITS)) - state[4]) / MAX_STEP[3]
        action[4] = (pan_goal - state[5]) / MAX_STEP[4]
        return np.clip(action, -1.0, 1.0).astype(np.float32)
