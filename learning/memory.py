"""The CPU recipe's memory: an egocentric top-down map of what the agent's own depth camera saw.

A policy that sees only its last 5 frames cannot remember which rooms it has searched; the
``frontier`` searcher can, because it keeps a map. ``EgoMemory`` gives a learned policy the same
memory, built from nothing but its depth frames, its mask features and its odometry (the state
``[x, y, yaw, height, tilt, pan]`` that ``info["state"]`` carries in SearchEnv and that the
camera pose carries in the graph): it never reads the scene or the target.

Each step ``observe`` integrates the newest frame into a world grid and returns the map around
the agent, rotated into the body frame (forward is up, the agent at the centre), as one uint8 per
cell with a bit per layer (``LAYERS``). ``unpack`` turns a batch of them into float channels for
the network. ``vector`` holds what a map shows poorly (``VECTOR``): where the target was last
seen, relative to the body, and whether the last move was blocked (odometry moved much less than
the last action asked: what a bumper would say; the blocked cell also becomes an obstacle).
With ``planner=True`` the vector also carries where the shortest path over a finer grid of the
same frames leads (``PLANNER``, ``shortest_path``): to the target once located, to the best
frontier before. Packed maps cost ``size * size`` bytes a step, so a replay of 100k steps at
64x64 holds 410 MB of them.
"""

from __future__ import annotations

import math

import numpy as np

from egoseek.sim.agent import wrap_angle
from egoseek.sim.dimensions import BODY_RADIUS

from .mapping import (
    CORE_SHARE,
    PLAN_CELL,
    GridConfig,
    OccupancyMap,
    bumped,
    depth_points,
    shortest_path,
    sight_target,
    target_visible,
)

LAYERS = ("free", "obstacle", "visited", "target")
"""Bit ``i`` of a packed cell is layer ``i``: floor the rays crossed, a depth point 5 cm-1.9 m
high, a cell the body stood on, the back-projected target seen in the mask."""

VECTOR = ("target_known", "target_forward", "target_left", "target_up", "blocked")
"""``EgoMemory.vector``: 1 once the target was located; its last estimate in the body frame
(metres / 5, height above the camera / 2); 1 when the last move was blocked."""

PLANNER = ("path_forward", "path_left", "path_length", "path_found")
"""With ``planner=True`` appended to ``vector``: where the shortest path over the agent's own map
leads (``shortest_path`` on a ``PLAN_CELL`` grid of the same frames). Its goal is the target's
last estimate once located, before that the best frontier. The body-frame unit direction of the
path's point ``PATH_LOOKAHEAD`` metres ahead, the path's length in metres / 10, and 1 when a path
exists. A reactive network cannot plan around a counter between it and a target it sees; this
tells it which way round is open (docs/learning.md, *Imitation with a planner*)."""

PATH_LOOKAHEAD = 0.2
"""Metres along the path to the point whose direction ``PLANNER`` gives."""


class EgoMemory:
    """A world grid of ``cell`` metres around the episode's start; ``observe`` returns the
    ``size x size`` egocentric view of it. ``body_radius``: the clearance the path hint keeps
    (the abstract agent's, ``BODY_RADIUS``; a policy driving a wider body sets its own). The map's
    own marks (the footprint cleared where the body stands, the obstacle a blocked move leaves)
    keep the abstract agent's ``BODY_RADIUS`` whatever the body: the policy learnt its maps with
    them."""

    def __init__(self, size: int = 48, cell: float = 0.2, extent: float = 30.0,
                 planner: bool = False, body_radius: float = BODY_RADIUS):  # fmt: skip
        self.size, self.cell, self.planner = int(size), float(cell), bool(planner)
        self.grid_cfg = GridConfig(cell=cell, extent=extent)
        self.plan_cfg = GridConfig(cell=PLAN_CELL, extent=extent)
        self.body_radius = float(body_radius)
        # body-frame offsets of the egocentric cells: row 0 is furthest ahead, the agent's own
        # position is sampled by cell (size // 2, size // 2)
        offsets = (self.size // 2 - np.arange(self.size)) * self.cell
        self._forward, self._left = np.meshgrid(offsets, offsets, indexing="ij")
        self.reset()

    @classmethod
    def for_config(cls, cfg) -> EgoMemory:
        """The memory a recipe (``sac_config.Config``) uses."""
        return cls(cfg.memory_size, cfg.memory_cell, planner=cfg.memory_planner)

    @property
    def width(self) -> int:
        """Length of ``vector``."""
        return len(VECTOR) + len(PLANNER) * self.planner

    def _grids(self) -> list[OccupancyMap]:
        """The maps every frame goes into: the network's, and the planner's finer one."""
        return [self.map, self.plan_map] if self.planner else [self.map]

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self.map: OccupancyMap | None = None
        self.visited: np.ndarray | None = None
        self.plan_map: OccupancyMap | None = None  # the planner's finer grid of the same frames
        self.plan_visited: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self.target_xyz: np.ndarray | None = None
        self.target_guessed = False  # target_xyz is a BEYOND_DEPTH_GUESS, not a measurement
        self.plan_goal: tuple[int, int] | None = None  # the last path's goal, a plan_map cell
        self.last_state: np.ndarray | None = None
        self.vector = np.zeros(self.width, np.float32)

    def observe(self, depth: np.ndarray, mask: np.ndarray, state: np.ndarray,
                last_action: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """Integrate the newest depth frame ``[S, S]`` (normalised) and mask features ``[29]``
        seen from ``state``, reached by ``last_action`` (None at an episode's start); the packed
        egocentric map ``[size, size]`` uint8 (and ``self.vector`` updated)."""
        state = np.asarray(state, np.float64)
        if state.shape != (6,) or not np.isfinite(state).all():
            raise ValueError(f"EgoMemory needs a finite state [x, y, yaw, height, tilt, pan], got "
                             f"{state!r}")  # fmt: skip
        depth = np.asarray(depth, np.float32)
        if self.map is None:
            self.map = OccupancyMap(self.grid_cfg, state[:2])
            self.visited = np.zeros((self.map.n, self.map.n), bool)
            self.target = np.zeros((self.map.n, self.map.n), bool)
            if self.planner:
                self.plan_map = OccupancyMap(self.plan_cfg, state[:2])
                self.plan_visited = np.zeros((self.plan_map.n, self.plan_map.n), bool)
        camera, points, hit = depth_points(depth, state, stride=3)
        for grid in self._grids():
            grid.integrate(camera, points, hit)
        self.visited[self.map.cells(state[:2])] = True
        if self.planner:
            self.plan_visited[self.plan_map.cells(state[:2])] = True
        if target_visible({"mask": mask}):
            self._locate(depth, np.asarray(mask), state)
        blocked = self._blocked(state, last_action)
        for grid in self._grids():
            grid.clear_footprint(state[:2], CORE_SHARE * BODY_RADIUS)
        self.last_state = state.copy()
        self.vector = self._vector(state, blocked)
        if self.planner:
            self.vector = np.concatenate([self.vector, self._path_hint(state)])
        return self.egocentric(state)

    def _locate(self, depth: np.ndarray, mask: np.ndarray, state: np.ndarray) -> None:
        """Update the target's estimate from a frame whose mask shows it."""
        self.target_xyz, self.target_guessed, seen = sight_target(
            depth, mask, state, self.target_xyz, self.target_guessed
        )
        if seen is not None:
            self.target[self.map.cells(seen[:2])] = True

    def _blocked(self, state: np.ndarray, last_action: np.ndarray | None) -> bool:
        """The last move got less than half of the translation asked for; if so, mark the cell
        just beyond the body in the asked direction as an obstacle."""
        direction = bumped(self.last_state, state, last_action)
        if direction is None:
            return False
        ahead = state[:2] + direction * (BODY_RADIUS + 0.5 * self.cell)
        for grid in self._grids():
            grid.obstacle_hits[grid.cells(ahead)] += 1
        return True

    def _vector(self, state: np.ndarray, blocked: bool) -> np.ndarray:
        """The ``VECTOR`` entries."""
        vector = np.zeros(len(VECTOR), np.float32)
        vector[4] = float(blocked)
        if self.target_xyz is not None:
            offset = self.target_xyz[:2] - state[:2]
            c, s = math.cos(state[2]), math.sin(state[2])
            vector[:4] = (1.0, (c * offset[0] + s * offset[1]) / 5.0,
                          (-s * offset[0] + c * offset[1]) / 5.0,
                          (self.target_xyz[2] - state[3]) / 2.0)  # fmt: skip
        return vector

    def _path_hint(self, state: np.ndarray) -> np.ndarray:
        """The ``PLANNER`` entries for the body at ``state``, planned on the fine grid cropped
        to what was seen (a home, not the 30 m square: a few ms a step)."""
        grid = self.plan_map.grid()
        rows, cols = np.nonzero(grid != OccupancyMap.UNKNOWN)
        here = self.plan_map.cells(state[:2])
        r0, c0 = max(0, min(rows.min(), here[0]) - 2), max(0, min(cols.min(), here[1]) - 2)
        r1, c1 = max(rows.max(), here[0]) + 3, max(cols.max(), here[1]) + 3
        target = None
        if self.target_xyz is not None:
            tr, tc = self.plan_map.cells(self.target_xyz[:2])
            target = (int(np.clip(tr, r0, r1 - 1)) - r0, int(np.clip(tc, c0, c1 - 1)) - c0)
        previous = None
        if self.plan_goal is not None:
            previous = (self.plan_goal[0] - r0, self.plan_goal[1] - c0)
            if not (0 <= previous[0] < r1 - r0 and 0 <= previous[1] < c1 - c0):
                previous = None
        path = shortest_path(grid[r0:r1, c0:c1], self.plan_visited[r0:r1, c0:c1],
                             (here[0] - r0, here[1] - c0), target, PLAN_CELL,
                             body_radius=self.body_radius, previous=previous)  # fmt: skip
        self.plan_goal = (int(path[-1][0]) + r0, int(path[-1][1]) + c0) if len(path) else None
        if len(path) == 0:
            return np.zeros(len(PLANNER), np.float32)
        if len(path) == 1:  # standing on the goal cell: the target's own entries say the rest
            return np.array([0.0, 0.0, 0.0, 1.0], np.float32)
        path = path + (r0, c0)
        length = float(np.hypot(*np.diff(path, axis=0).T).sum()) * PLAN_CELL
        ahead = path[min(int(round(PATH_LOOKAHEAD / PLAN_CELL)), len(path) - 1)]
        offset = self.plan_map.centre(*ahead) - state[:2]
        c, s = math.cos(state[2]), math.sin(state[2])
        forward, left = c * offset[0] + s * offset[1], -s * offset[0] + c * offset[1]
        norm = max(math.hypot(forward, left), 1e-6)
        return np.array([forward / norm, left / norm, min(length / 10.0, 1.0), 1.0], np.float32)

    def egocentric(self, state: np.ndarray) -> np.ndarray:
        """The packed map around ``state``, forward up (nearest cell; off the grid: nothing)."""
        x, y, yaw = float(state[0]), float(state[1]), float(state[2])
        c, s = math.cos(yaw), math.sin(yaw)
        wx = x + c * self._forward - s * self._left
        wy = y + s * self._forward + c * self._left
        ij = np.floor((np.stack([wx, wy], -1) - self.map.origin) / self.cell).astype(np.int64)
        inside = ((ij >= 0) & (ij < self.map.n)).all(-1)
        rows, cols = np.clip(ij[..., 1], 0, self.map.n - 1), np.clip(ij[..., 0], 0, self.map.n - 1)
        layers = (
            self.map.free_hits[rows, cols] > 0,
            self.map.obstacle_hits[rows, cols] > 0,
            self.visited[rows, cols],
            self.target[rows, cols],
        )
        packed = np.zeros((self.size, self.size), np.uint8)
        for bit, layer in enumerate(layers):
            packed |= (layer & inside).astype(np.uint8) << bit
        return packed


def vector_width(cfg) -> int:
    """Length of the memory's vector under recipe ``cfg`` (0 without a memory)."""
    return len(VECTOR) + len(PLANNER) * cfg.memory_planner if cfg.memory_size else 0


def unpack(packed: np.ndarray) -> np.ndarray:
    """``[..., M, M]`` uint8 -> ``[..., len(LAYERS), M, M]`` float32 of 0/1."""
    bits = np.arange(len(LAYERS), dtype=np.uint8)
    return ((packed[..., None, :, :] >> bits[:, None, None]) & 1).astype(np.float32)


def state_from_camera_pose(world_from_camera: np.ndarray, tilt: float, pan: float) -> np.ndarray:
    """The abstract state ``[x, y, yaw, height, tilt, pan]`` of a camera pose (the inverse of
    ``sim.render.camera_pose_from_state``): what the policy node gives its memory."""
    pose = np.asarray(world_from_camera, np.float64)
    if pose.shape != (4, 4) or not np.isfinite(pose).all():
        raise ValueError(f"camera_pose must be a finite 4x4 matrix, got shape {pose.shape}")
    heading = math.atan2(pose[1, 1], pose[0, 1]) - math.pi / 2  # the camera's +Y is its left
    yaw = wrap_angle(heading - pan)
    return np.array([pose[0, 3], pose[1, 3], yaw, pose[2, 3], tilt, pan])
