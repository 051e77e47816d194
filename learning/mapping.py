"""Map building and geometry from the searchers' own frames: what they see, where it is, the way.

Every searcher with a memory (the ``frontier`` baseline, ``EgoMemory``, ``SearchMap``) builds
the same kind of map: depth frames back-projected (``depth_points``) from the state its odometry
gives, integrated into a 2-D ``OccupancyMap`` of ``GridConfig`` cells (unknown, free floor,
obstacle). Over such a grid ``grid_distances`` (Dijkstra) and ``shortest_path`` find the way,
``locate_target`` and ``sight_target`` place the target the mask shows, and ``bumped`` reads a
blocked move off odometry. Nothing here reads the scene or the target: only frames, the mask
features and odometry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from egoseek.sim.dimensions import BODY_RADIUS

from .body import MAX_STEP

PLAN_CELL = 0.1
"""Cell of the planning grid: fine enough for doorways and the body's clearance (0.3 m cells
are not: their paths graze furniture)."""

CORE_SHARE = 0.8
"""The share of ``body_radius`` taken as the body's solid core: a mapped obstacle that near
where the body stands is a mapping error (``OccupancyMap.clear_footprint``), and a planning cell
that near a mapped obstacle is impassable. Less than the whole radius, since a mapped edge can
be a few cm off the real one, and a body that touched an obstacle must still find a way off it."""

CAUTION_MARGIN = 0.1
"""Metres beyond ``body_radius`` within which a planning cell near a mapped obstacle is passable
but dear (x5): paths keep off furniture when they can."""

IMPLAUSIBLY_NEAR = 0.4
"""A sighting that puts the target this near (horizontally) is an occluder's edge under the
mask's centroid, not the target: one that near and visible would have ended the episode (the
search task succeeds within 0.5 m), so it is ignored."""

BEYOND_DEPTH_GUESS = 6.0
"""The mask sees further than the depth (5 m): a target seen beyond the depth's range is
placed this far along its ray until a sighting within range says where it is."""


@dataclass(frozen=True)
class GridConfig:
    """The cells of an ``OccupancyMap`` (metres)."""

    cell: float = 0.1
    """Occupancy grid cell size."""
    extent: float = 30.0
    """Side of the square map, centred on the start."""
    obstacle_z: tuple[float, float] = (0.05, 1.9)
    """Heights of a depth point that block the body (the simulator's footprint band)."""


def target_visible(obs: dict) -> bool:
    """The mask features say the target is in view (sim/mask_features.py: block sum > 0)."""
    return bool(np.asarray(obs["mask"])[4:].sum() > 0)


_RAYS: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _pixel_rays(size: int) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame ray directions ``[S, S, 3]`` and their cosines ``[S, S]`` (cached)."""
    from egoseek.sim.render import camera_rays

    if size not in _RAYS:
        dirs, cos = camera_rays(size, size, 90.0)
        _RAYS[size] = (dirs.reshape(size, size, 3), cos.reshape(size, size))
    return _RAYS[size]


def depth_points(depth: np.ndarray, state: np.ndarray, stride: int = 3):
    """Back-project every ``stride``-th pixel of one depth frame ``[S, S]`` (normalised, 5 m) from
    the camera of ``state`` (``[x, y, yaw, height, tilt, pan]``): the camera position, the world
    points ``[N, 3]``, and which pixels hit something within range."""
    from egoseek.sim.render import camera_pose_from_state

    dirs, cos = _pixel_rays(depth.shape[-1])
    d = depth[::stride, ::stride].reshape(-1).astype(np.float64) * 5.0
    ray = (
        dirs[::stride, ::stride].reshape(-1, 3) * (d / cos[::stride, ::stride].reshape(-1))[:, None]
    )
    pose = camera_pose_from_state(state)
    hit = depth[::stride, ::stride].reshape(-1) < 0.999
    return pose[:3, 3], ray @ pose[:3, :3].T + pose[:3, 3], hit


def locate_target(depth: np.ndarray, mask: np.ndarray, state: np.ndarray,
                  far: float | None = None) -> np.ndarray | None:  # fmt: skip
    """World position of the mask centroid (mask features ``[xc, yc, ...]``) from the depth
    under it in the newest frame ``[S, S]``; when that depth is out of range, None, or with
    ``far`` the point ``far`` metres (z-depth) along the centroid's ray."""
    from egoseek.sim.render import camera_pose_from_state

    size = depth.shape[-1]
    col = int(np.clip((float(mask[0]) + 1) / 2 * size, 0, size - 1))
    row = int(np.clip((1 - float(mask[1])) / 2 * size, 0, size - 1))
    patch = depth[max(0, row - 1) : row + 2, max(0, col - 1) : col + 2]
    d = float(patch.min()) * 5.0
    if d >= 4.99:
        if far is None:
            return None
        d = float(far)
    dirs, cos = _pixel_rays(size)
    ray = dirs[row, col] * d / cos[row, col]
    pose = camera_pose_from_state(state)
    return pose[:3, :3] @ ray + pose[:3, 3]


class OccupancyMap:
    """A 2-D map of what the depth frames showed: unknown, free floor, obstacle."""

    UNKNOWN, FREE, OBSTACLE = 0, 1, 2

    def __init__(self, cfg: GridConfig, centre_xy: np.ndarray):
        self.cfg = cfg
        self.n = int(round(cfg.extent / cfg.cell))
        self.origin = np.asarray(centre_xy, float) - cfg.extent / 2
        self.free_hits = np.zeros((self.n, self.n), np.int32)
        self.obstacle_hits = np.zeros((self.n, self.n), np.int32)

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ij = np.floor((np.asarray(xy) - self.origin) / self.cfg.cell).astype(int)
        return np.clip(ij[..., 1], 0, self.n - 1), np.clip(ij[..., 0], 0, self.n - 1)

    def centre(self, row: int, col: int) -> np.ndarray:
        return self.origin + (np.array([col, row]) + 0.5) * self.cfg.cell

    def integrate(self, camera_xyz: np.ndarray, points: np.ndarray, hit: np.ndarray) -> None:
        """Mark the floor cells each ray crossed as free and its end point as an obstacle."""
        lo, hi = self.cfg.obstacle_z
        blocking = hit & (points[:, 2] > lo) & (points[:, 2] < hi)
        # walk along each ray in 2-D up to its end, a little short of any obstacle
        steps = np.linspace(0.0, 1.0, 24)[:-1]
        ends = points[:, :2] - camera_xyz[:2]
        length = np.linalg.norm(ends, axis=1, keepdims=True)
        shortened = ends * np.clip((length - self.cfg.cell) / np.maximum(length, 1e-6), 0, 1)
        along = camera_xyz[:2] + steps[None, :, None] * shortened[:, None, :]
        # a cell's count only says whether it was hit (grid() tests > 0): a buffered += counts
        # a cell hit by several rays once, and is much faster than np.add.at
        r, c = self.cells(along.reshape(-1, 2))
        self.free_hits[r, c] += 1
        r, c = self.cells(points[blocking, :2])
        self.obstacle_hits[r, c] += 1

    def clear_footprint(self, xy: np.ndarray, radius: float) -> None:
        """No obstacle within ``radius`` of where the body stands: it is there, so whatever was
        mapped there (a blocked move marked in the wrong direction, a stray depth point) is not."""
        r, c = self.cells(xy)
        k = int(radius / self.cfg.cell)
        rows, cols = np.ogrid[-k : k + 1, -k : k + 1]
        disk = (rows**2 + cols**2) * self.cfg.cell**2 <= radius**2
        r0, c0 = max(0, r - k), max(0, c - k)
        window = self.obstacle_hits[r0 : r + k + 1, c0 : c + k + 1]
        window[disk[r0 - (r - k) :, c0 - (c - k) :][: window.shape[0], : window.shape[1]]] = 0

    def grid(self) -> np.ndarray:
        grid = np.full((self.n, self.n), self.UNKNOWN, np.int8)
        grid[self.free_hits > 0] = self.FREE
        grid[self.obstacle_hits > 0] = self.OBSTACLE
        return grid


def grid_distances(cost: np.ndarray, start: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Dijkstra over 8-connected cells from ``start``; ``cost`` per cell (inf = impassable), an
    edge costs its length times the mean of its two cells. Distances (cells) and predecessors."""
    n_rows, n_cols = cost.shape
    index = np.arange(cost.size).reshape(cost.shape)
    passable = np.isfinite(cost)
    rows, cols, weights = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1, c0, c1 = max(0, -dr), n_rows - max(0, dr), max(0, -dc), n_cols - max(0, dc)
        here = (slice(r0, r1), slice(c0, c1))
        there = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
        both = passable[here] & passable[there]
        rows.append(index[here][both])
        cols.append(index[there][both])
        weights.append(math.hypot(dr, dc) * 0.5 * (cost[here][both] + cost[there][both]))
    r, c, w = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    graph = coo_matrix((w, (r, c)), shape=(cost.size, cost.size)).tocsr()
    dist, pred = dijkstra(graph, directed=False, indices=start[0] * n_cols + start[1],
                          return_predecessors=True)  # fmt: skip
    return dist.reshape(cost.shape), pred


def sight_target(depth: np.ndarray, mask: np.ndarray, state: np.ndarray,
                 xyz: np.ndarray | None, guessed: bool) -> tuple[np.ndarray | None, bool, np.ndarray | None]:  # fmt: skip
    """The target's estimate ``(xyz, guessed)`` after a frame whose mask shows it, seen from
    ``state``, and the point located in it (None: no depth under the mask, or implausibly near).
    With no depth under the mask, a first (or only guessed) estimate is the point
    ``BEYOND_DEPTH_GUESS`` along the mask's ray."""
    located = locate_target(depth, mask, state)
    if located is not None:
        if math.hypot(*(located[:2] - state[:2])) < IMPLAUSIBLY_NEAR:
            return xyz, guessed, None
        return located, False, located
    if xyz is None or guessed:
        return locate_target(depth, mask, state, far=BEYOND_DEPTH_GUESS), True, None
    return xyz, guessed, None


def bumped(last_state: np.ndarray | None, state: np.ndarray,
           last_action: np.ndarray | None) -> np.ndarray | None:  # fmt: skip
    """The unit world direction of the last move asked, when it got less than half of its
    translation (a bumper); None otherwise."""
    if last_action is None or last_state is None:
        return None
    ask = np.clip(np.asarray(last_action, np.float64)[:2], -1, 1) * MAX_STEP[:2]
    c, s = math.cos(last_state[2]), math.sin(last_state[2])
    ask_world = np.array([c * ask[0] - s * ask[1], s * ask[0] + c * ask[1]])
    asked = float(np.hypot(*ask_world))
    moved = float(np.hypot(*(state[:2] - last_state[:2])))
    if asked < 0.02 or moved > 0.5 * asked:
        return None
    return ask_world / asked


def shortest_path(grid: np.ndarray, visited: np.ndarray, start: tuple[int, int],
                  target: tuple[int, int] | None, cell: float, body_radius: float = BODY_RADIUS,
                  margin: float = CAUTION_MARGIN, reach: float = 0.45,
                  previous: tuple[int, int] | None = None, keep: float = 1.0) -> np.ndarray:  # fmt: skip
    """Cells ``[N, 2]`` (row, col) from ``start`` to the goal over an ``OccupancyMap.grid()``
    with ``cell`` metres per cell; empty when there is no goal or no way there.

    Cells nearer than ``CORE_SHARE * body_radius`` to a mapped obstacle are impassable, nearer
    than ``body_radius + margin`` passable but dear (x5): a body pressed against an obstacle must
    still find a way off it. With a ``target`` the goal is the reachable cell nearest it (the
    path may cross unknown space inside the seen area's bounding box, at x3; a cell with
    ``body_radius + margin / 2`` of clearance if one is in reach), if that cell is within
    ``reach`` of it; if not (a target seen over a partial wall or through a doorway), the
    frontier nearest it by path plus straight-line distance, so the search goes on towards
    it. Without a target, the best frontier: a seen cell next to unknown space, at least 0.9 m
    away by path, more than 0.45 m from a ``visited`` cell, scored by path length minus 2.5 m
    for a frontier whose 0.9 m surroundings are all unknown (the ``frontier`` searcher's rule);
    the ``previous`` goal, if still such a frontier and scored within ``keep`` metres of the best,
    stays the goal (without it two frontiers of about equal score trade places as the map grows
    and the body walks back and forth between them)."""
    unknown = grid == OccupancyMap.UNKNOWN
    rows, cols = np.nonzero(~unknown)
    if rows.size == 0:
        return np.zeros((0, 2), int)
    clearance = ndimage.distance_transform_edt(grid != OccupancyMap.OBSTACLE) * cell
    base = np.where(clearance > CORE_SHARE * body_radius, 1.0, np.inf)
    base[clearance <= body_radius + margin] *= 5.0
    base[start] = 1.0
    goal = None
    if target is not None:
        box = np.zeros_like(unknown)
        box[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1] = True
        cost = np.where(unknown, np.where(box, 3.0 * base, np.inf), base)
        cost[start] = 1.0
        dist, pred = grid_distances(cost, start)
        # A goal the body surely fits on first: a mapped edge can be a few cm off the real one,
        # and a goal inside that error is pressed against for the rest of the episode.
        roomy = np.where(clearance >= body_radius + 0.5 * margin, dist, np.inf)
        for candidates in (roomy, dist):
            if np.isfinite(candidates).any():
                nearest, d2 = nearest_reachable(candidates, target, tie_break=0.1)
                if math.sqrt(d2) * cell <= reach:
                    goal = nearest
                    break
    if goal is None:
        cost = np.where(unknown, np.inf, base)
        dist, pred = grid_distances(cost, start)
        frontier = ndimage.binary_dilation(unknown) & np.isfinite(dist) & ~unknown
        frontier &= dist * cell >= 0.9
        if visited.any():
            frontier &= ndimage.distance_transform_edt(~visited) * cell > 0.45
        if target is not None:
            ij = np.indices(grid.shape)
            toward = np.hypot(ij[0] - target[0], ij[1] - target[1]) * cell
            score = np.where(frontier, dist * cell + toward, np.inf)
        else:
            window = max(3, int(round(0.9 / cell)) | 1)
            gain = ndimage.uniform_filter(unknown.astype(np.float32), size=window)
            score = np.where(frontier, dist * cell - 2.5 * gain, np.inf)
        if not frontier.any():
            if target is None:
                return np.zeros((0, 2), int)
            goal = nearest_reachable(dist, target)[0]  # nothing left to explore: get close
        else:
            goal = np.unravel_index(np.argmin(score), score.shape)
            if (target is None and previous is not None and frontier[previous]
                    and score[previous] <= score[goal] + keep):  # fmt: skip
                goal = previous
    n_cols, node, path = dist.shape[1], int(goal[0]) * dist.shape[1] + int(goal[1]), []
    while node >= 0:
        path.append(divmod(node, n_cols))
        node = int(pred[node])
    return np.array(path[::-1], int)


def nearest_reachable(dist: np.ndarray, target: tuple[int, int], tie_break: float = 0.0):
    """The cell with a finite ``dist`` nearest ``target`` (ties: ``tie_break`` x its path
    distance), and its squared distance in cells."""
    reachable = np.argwhere(np.isfinite(dist))
    d2 = ((reachable - np.asarray(target)) ** 2).sum(1)
    best = int(np.argmin(d2 + tie_break * dist[tuple(reachable.T)]))
    return tuple(reachable[best]), float(d2[best])
