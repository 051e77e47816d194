"""The learned searcher's memory: a top-down map of what its own camera saw, built with odometry.

``SearchMap`` integrates each depth frame, at the pose its (noisy) odometry gives, into two world
grids of one fixed frame (the first pose's: the map never learns where the body is in the home):

- a coarse grid (``cell``, 0.3 m) that the network sees around the body: floor the rays crossed,
  obstacles (depth points 5 cm-1.9 m high), the highest point seen in each cell (a table top, a
  shelf), cells the body stood on, and the target where the mask showed it;
- a fine grid (``PLAN_CELL``, 0.1 m) of the same frames, over which the executor finds the way to
  the cell the network chose (``learning/executor.py``); the network never sees it.

``egocentric(state)`` returns the coarse layers in the body frame (forward up, the body at the
centre) as ``[len(LAYERS), size, size]`` float32, plus the mask-derived target estimate as
``vector`` (``VECTOR``). Nothing here reads the scene or the target: only frames, the mask
features and odometry.
"""

from __future__ import annotations

import math

import numpy as np

from egoseek.sim.agent import wrap_angle
from egoseek.sim.body_sense import relative_pose
from egoseek.sim.dimensions import BODY_RADIUS

from .mapping import (
    CORE_SHARE,
    PLAN_CELL,
    GridConfig,
    OccupancyMap,
    bumped,
    depth_points,
    sight_target,
    target_visible,
)
from .scan_match import MatchConfig, likelihood_field, match

LAYERS = ("free", "obstacle", "height", "visited", "target", "goal")
"""The network's map channels: floor seen, an obstacle seen, the highest point seen (m / 2),
cells the body stood on, the target's sightings, the goal the network chose last step."""

VECTOR = ("target_known", "target_forward", "target_left", "target_up", "blocked", "sighted")
"""1 once the target was located; its last estimate in the body frame (m / 5, height above the
camera / 2); 1 when the last move was blocked (a bumper); 1 when the mask shows it now."""

DEFAULT_MATCH = MatchConfig()
HEIGHT_SCALE = 2.0
"""Metres per unit of the ``height`` layer."""


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pose ``b`` ``[x, y, yaw]`` given in the frame of pose ``a``, in ``a``'s parent frame."""
    c, s = math.cos(a[2]), math.sin(a[2])
    yaw = wrap_angle(a[2] + b[2])
    return np.array([a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], yaw])


def invert(a: np.ndarray) -> np.ndarray:
    """The pose ``b`` with ``compose(a, b) == [0, 0, 0]``."""
    c, s = math.cos(a[2]), math.sin(a[2])
    return np.array([-(c * a[0] + s * a[1]), s * a[0] - c * a[1], -a[2]])


def rebase(origin: np.ndarray, state: np.ndarray) -> np.ndarray:
    """``state`` ``[x, y, yaw, ...]`` in the frame of the pose ``origin`` ``[x, y, yaw]``."""
    out = np.array(state, np.float64)
    out[:3] = relative_pose(origin, out[:3])
    return out


class SearchMap:
    """The coarse map the network sees and the fine grid the executor walks on (module doc)."""

    def __init__(self, size: int = 64, cell: float = 0.3, extent: float = 30.0,
                 body_radius: float = BODY_RADIUS, scan_match: MatchConfig | None = DEFAULT_MATCH):  # fmt: skip
        self.size, self.cell, self.extent = int(size), float(cell), float(extent)
        self.body_radius = float(body_radius)
        self.match_config = scan_match  # None: integrate at the odometry's pose
        self.coarse_cfg = GridConfig(cell=cell, extent=extent)
        self.fine_cfg = GridConfig(cell=PLAN_CELL, extent=extent)
        offsets = (self.size // 2 - np.arange(self.size)) * self.cell
        self._forward, self._left = np.meshgrid(offsets, offsets, indexing="ij")
        self.reset()

    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self.origin: np.ndarray | None = None  # the first odometry pose: the map's frame
        self.correction = np.zeros(3)  # map-frame pose of the odometry frame (scan matching)
        self.coarse: OccupancyMap | None = None
        self.fine: OccupancyMap | None = None
        self.height: np.ndarray | None = None
        self.visited: np.ndarray | None = None
        self.fine_visited: np.ndarray | None = None
        self.sightings: np.ndarray | None = None
        self.goal: np.ndarray | None = None  # the last goal, map-frame xy
        self.target_xyz: np.ndarray | None = None
        self.target_guessed = False
        self.last_state: np.ndarray | None = None
        self.blocked = False
        self.bump: np.ndarray | None = None  # map-frame unit of the last move blocked
        self.bumps = 0  # moves blocked in a row
        self.sighted = False

    def to_map(self, state: np.ndarray) -> np.ndarray:
        """An odometry state in the map's frame (the first observed pose is the origin), with
        the scan matcher's correction so far."""
        if self.origin is None:
            self.origin = np.asarray(state, np.float64)[:3].copy()
        out = rebase(self.origin, state)
        out[:3] = compose(self.correction, out[:3])
        return out

    def observe(self, depth: np.ndarray, mask: np.ndarray, state: np.ndarray,
                last_action: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """Integrate the newest frame ``[S, S]`` and mask features seen from odometry ``state``
        ``[x, y, yaw, height, tilt, pan]``, reached by ``last_action``; the state in the map's
        frame."""
        state = np.asarray(state, np.float64)
        if state.shape != (6,) or not np.isfinite(state).all():
            raise ValueError(f"SearchMap needs a finite state [x, y, yaw, height, tilt, pan], got "
                             f"{state!r}")  # fmt: skip
        odometry = state
        state = self.to_map(state)
        depth = np.asarray(depth, np.float32)
        if self.coarse is None:
            self.coarse = OccupancyMap(self.coarse_cfg, np.zeros(2))
            self.fine = OccupancyMap(self.fine_cfg, np.zeros(2))
            n = self.coarse.n
            self.height = np.zeros((n, n), np.float32)
            self.visited = np.zeros((n, n), bool)
            self.sightings = np.zeros((n, n), bool)
            self.fine_visited = np.zeros((self.fine.n, self.fine.n), bool)
        body = np.r_[0.0, 0.0, 0.0, state[3:]]
        camera, points, hit = depth_points(depth, body, stride=3)  # in the body frame
        state = self._matched(state, points, hit)
        self.correction = compose(state[:3], invert(rebase(self.origin, odometry)[:3]))
        c, s = math.cos(state[2]), math.sin(state[2])
        rotate = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        camera = rotate @ camera + np.r_[state[:2], 0.0]
        points = points @ rotate.T + np.r_[state[:2], 0.0]
        self.coarse.integrate(camera, points, hit)
        self.fine.integrate(camera, points, hit)
        lo, hi = self.coarse_cfg.obstacle_z
        tall = hit & (points[:, 2] > lo) & (points[:, 2] < hi)
        r, c = self.coarse.cells(points[tall, :2])
        np.maximum.at(self.height, (r, c), points[tall, 2].astype(np.float32))
        self.visited[self.coarse.cells(state[:2])] = True
        self.fine_visited[self.fine.cells(state[:2])] = True
        self.sighted = target_visible({"mask": mask})
        if self.sighted:
            self._locate(depth, np.asarray(mask), state)
        self.blocked = self._blocked(state, last_action)
        for grid in (self.coarse, self.fine):
            grid.clear_footprint(state[:2], CORE_SHARE * BODY_RADIUS)  # the map's own mark
        self.last_state = state.copy()
        return state

    def _matched(self, state: np.ndarray, points: np.ndarray, hit: np.ndarray) -> np.ndarray:
        """``state`` moved to where the frame's obstacle points (body frame) fit the fine map."""
        cfg = self.match_config
        if cfg is None:
            return state
        lo, hi = self.fine_cfg.obstacle_z
        solid = points[hit & (points[:, 2] > lo) & (points[:, 2] < hi), :2]
        if len(solid) < cfg.min_points:
            return state
        fine = self.fine
        k = int(cfg.crop / fine.cfg.cell)
        r, c = fine.cells(state[:2])
        r0, c0 = max(0, r - k), max(0, c - k)
        obstacle = fine.obstacle_hits[r0 : r + k + 1, c0 : c + k + 1] > 0
        if obstacle.sum() < cfg.min_mapped:
            return state
        field = likelihood_field(obstacle, fine.cfg.cell, cfg.sigma)
        origin = fine.origin + np.array([c0, r0]) * fine.cfg.cell
        pose, _ = match(field, origin, fine.cfg.cell, solid[:: max(1, len(solid) // 300)],
                        state[:3], cfg)  # fmt: skip
        return np.r_[pose, state[3:]]

    def _locate(self, depth: np.ndarray, mask: np.ndarray, state: np.ndarray) -> None:
        self.target_xyz, self.target_guessed, seen = sight_target(
            depth, mask, state, self.target_xyz, self.target_guessed
        )
        if seen is not None:
            self.sightings[self.coarse.cells(seen[:2])] = True

    def _blocked(self, state: np.ndarray, last_action: np.ndarray | None) -> bool:
        """The last move got less than half the translation asked for: a bumper; what lies just
        beyond the body in the asked direction becomes an obstacle."""
        unit = self.bump = bumped(self.last_state, state, last_action)
        self.bumps = 0 if unit is None else self.bumps + 1
        if unit is None:
            return False
        ahead = state[:2] + unit * (self.body_radius + 0.5 * self.cell)
        self.coarse.obstacle_hits[self.coarse.cells(ahead)] += 1
        # On the fine grid the bump is as wide as the body: whatever stopped it (a table edge
        # below the camera's view) spans at least the body's front, and a one-cell mark would
        # send the next step a few cm aside, into the same edge.
        side = np.array([-unit[1], unit[0]])
        front = state[:2] + unit * (self.body_radius + PLAN_CELL)
        offsets = np.linspace(-self.body_radius, self.body_radius, 7)
        self.fine.obstacle_hits[self.fine.cells(front + offsets[:, None] * side)] += 1
        return True

    # -- what the network sees ---------------------------------------------------------------

    def window(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map-frame xy ``[size, size, 2]`` of the egocentric cells around map-frame ``state``,
        and which of them lie on the grid."""
        x, y, yaw = float(state[0]), float(state[1]), float(state[2])
        c, s = math.cos(yaw), math.sin(yaw)
        xy = np.stack([x + c * self._forward - s * self._left,
                       y + s * self._forward + c * self._left], -1)  # fmt: skip
        ij = np.floor((xy - self.coarse.origin) / self.cell).astype(np.int64)
        inside = ((ij >= 0) & (ij < self.coarse.n)).all(-1)
        return xy, inside

    def egocentric(self, state: np.ndarray) -> np.ndarray:
        """The ``LAYERS`` around map-frame ``state``, forward up: ``[C, size, size]`` float32."""
        xy, inside = self.window(state)
        ij = np.floor((xy - self.coarse.origin) / self.cell).astype(np.int64)
        rows = np.clip(ij[..., 1], 0, self.coarse.n - 1)
        cols = np.clip(ij[..., 0], 0, self.coarse.n - 1)
        goal = np.zeros(inside.shape, bool)
        if self.goal is not None:
            g = self.cell_of(state, self.goal)
            if g is not None:
                goal[g] = True
        layers = np.stack([
            self.coarse.free_hits[rows, cols] > 0,
            self.coarse.obstacle_hits[rows, cols] > 0,
            self.height[rows, cols] / HEIGHT_SCALE,
            self.visited[rows, cols],
            self.sightings[rows, cols],
            goal,
        ]).astype(np.float32)  # fmt: skip
        layers[:5] *= inside
        return layers

    def vector(self, state: np.ndarray) -> np.ndarray:
        """The ``VECTOR`` entries at map-frame ``state``."""
        vector = np.zeros(len(VECTOR), np.float32)
        vector[4], vector[5] = float(self.blocked), float(self.sighted)
        if self.target_xyz is not None:
            forward, left = self.body_frame(state, self.target_xyz[:2])
            vector[:4] = (1.0, forward / 5.0, left / 5.0, (self.target_xyz[2] - state[3]) / 2.0)
        return vector

    # -- cells and points --------------------------------------------------------------------

    @staticmethod
    def body_frame(state: np.ndarray, xy: np.ndarray) -> tuple[float, float]:
        """Map-frame point ``xy`` as (forward, left) metres from the body at ``state``."""
        dx, dy = float(xy[0] - state[0]), float(xy[1] - state[1])
        c, s = math.cos(state[2]), math.sin(state[2])
        return c * dx + s * dy, -s * dx + c * dy

    def point_of(self, state: np.ndarray, index: int) -> np.ndarray:
        """Map-frame xy of egocentric cell ``index`` (row-major in ``size x size``)."""
        row, col = divmod(int(index), self.size)
        forward, left = self._forward[row, col], self._left[row, col]
        c, s = math.cos(state[2]), math.sin(state[2])
        return np.array([state[0] + c * forward - s * left, state[1] + s * forward + c * left])

    def cell_of(self, state: np.ndarray, xy: np.ndarray, clip: bool = False) -> tuple | None:
        """The egocentric (row, col) of map-frame ``xy`` from ``state``; None off the window,
        or with ``clip`` the window's cell nearest it."""
        forward, left = self.body_frame(state, xy)
        row = self.size // 2 - int(round(forward / self.cell))
        col = self.size // 2 - int(round(left / self.cell))
        if not (0 <= row < self.size and 0 <= col < self.size):
            if not clip:
                return None
            row, col = min(max(row, 0), self.size - 1), min(max(col, 0), self.size - 1)
        return row, col

    def surface_height(self, xy: np.ndarray, default: float = 0.8) -> float:
        """The highest point seen in the coarse cell of ``xy`` (m), else ``default``."""
        height = float(self.height[self.coarse.cells(xy)])
        return height if height > 0 else default
