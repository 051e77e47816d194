"""Turns the network's two choices into one abstract action: walk towards a cell, look at a cell.

The learned searcher (``goal_policy.py``) decides *where to go* (a cell of its map) and *where to
look* (another cell); this module only executes that step, as a motor skill would:

- the body takes one step along the shortest way over the searcher's own fine grid
  (``SearchMap.fine``) to the chosen cell (``way_to``: through seen floor and, optimistically,
  unknown space), turning towards the way and side-stepping onto it; when the cell is the
  target's, the way leads to the target's estimate itself, and the body stops short of it
  (further short of one over its eyes, ``stand_off_distance``, stepping back when nearer);
- a body that cannot side-step (``ExecutorConfig.lateral`` False: fetch) turns on the spot until
  it roughly faces the way (``walk_heading``), then walks; it keeps its turn's direction while
  the way lies near straight behind it (``turn_bearing``); ``GoalMapPolicy.keep_goal`` holds
  its go cell, at one point of the map, while it turns;
- the head turns towards the chosen cell, tilted at the highest point the map saw there (a table
  top, a shelf) or at table height where it saw nothing.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from egoseek.sim.agent import wrap_angle

from .body import MAX_STEP, PAN_LIMITS, TILT_LIMITS
from .mapping import (
    CAUTION_MARGIN,
    CORE_SHARE,
    PLAN_CELL,
    OccupancyMap,
    grid_distances,
    nearest_reachable,
)
from .search_map import SearchMap

WAY_MARGIN = 1.5
"""Metres of unknown space around the seen area (and the goal) a way may cross."""
WAY_DETOUR = 4.0
"""Metres a way may go beyond the box of the body and its goal (bounds the search's work)."""
ESCAPE_RADIUS = 0.4
"""Within this of the body, cells too near mapped obstacles are passable (dearly)."""
TURN_KEEP = math.pi / 4
"""A body that cannot side-step keeps turning the way it turned while the way lies within this
of straight behind it (radians): there the bearing's sign is a toss-up, and a turn reversed at
every step leaves the body turning back and forth on the spot."""
BACK_SLACK = 0.05
"""Metres nearer than its stand-off the body may stand before it steps back."""


@dataclass(frozen=True)
class ExecutorConfig:
    """How a chosen cell becomes a step (metres, radians)."""

    stride: float = 0.6
    """How far along the way each step aims (more than a step: the body then moves at full speed)."""
    lookahead: float = 0.2
    """The body turns towards the way's point this far ahead."""
    approach_distance: float = 0.2
    """Stop this far (horizontally) from the target's estimate."""
    high_stand_off: float = 0.4
    """Stop this far from an estimate more than ``above_eyes`` over the camera, and step back to
    it when nearer: what stands on a shelf over the eyes hides behind the shelf's edge from
    below, and shows only from a step away (within the task's success radius, 0.5 m)."""
    above_eyes: float = 0.2
    """How far (m) over the camera an estimate calls for ``high_stand_off``."""
    closer_after: int = 3
    """Steps standing at the stand-off (the episode going on: not found yet) before the body
    goes nearer the estimate: seen from below, the estimate lies on the target's near edge."""
    closer_step: float = 0.1
    """How much nearer (m) each further step standing takes it."""
    slide_after: int = 2
    """Moves blocked in a row after which the body slides along what stopped it (``slide``):
    after one, the bump's mark on the map turns the way aside; when the way runs into the same
    edge again (the escape cells near the body let it), only sliding gets the body on."""
    target_radius: float = 0.6
    """A chosen cell this near the target's estimate means "go to the target"."""
    walk_heading: float = 0.8
    """Walk forward only when the way is within this of the body's heading (else turn first)."""
    lateral: bool = True
    """Side-step onto the way (False for a body that cannot: fetch)."""


def parse_overrides(text: str) -> dict:
    """``ExecutorConfig`` fields from ``"name=value[,name=value]"`` (``egoseek eval
    --executor``), each value of its field's type; a ValueError naming what is wrong."""
    fields = {f.name: f.type for f in dataclasses.fields(ExecutorConfig)}
    out = {}
    for item in filter(None, (part.strip() for part in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep or name not in fields:
            raise ValueError(f"{item!r}: expected NAME=VALUE with NAME one of {sorted(fields)}")
        kind = {"float": float, "int": int, "bool": _boolean}[fields[name]]
        try:
            out[name] = kind(value)
        except ValueError:
            raise ValueError(f"{name}={value!r}: not of its type, {fields[name]}") from None
    return out


def _boolean(value: str) -> bool:
    if value.lower() in ("1", "true", "yes"):
        return True
    if value.lower() in ("0", "false", "no"):
        return False
    raise ValueError(value)


def way_path(smap: SearchMap, state: np.ndarray, goal_xy: np.ndarray) -> np.ndarray | None:
    """Fine-grid cells ``[n, 2]`` of the shortest way from map-frame ``state`` towards
    ``goal_xy``, body first; None when nothing is seen yet.

    The way is optimistic, as a person walking to a place not yet seen: unknown cells are
    passable (at twice the cost of seen floor) within ``WAY_MARGIN`` of the seen area and the goal;
    cells nearer than ``CORE_SHARE * body_radius`` to a mapped obstacle are not, nearer than
    ``body_radius + CAUTION_MARGIN`` they cost five times as much. When the goal cell cannot be reached
    (inside furniture, behind mapped walls) the way leads to the reachable cell nearest it."""
    fine = smap.fine
    grid = fine.grid()
    rows, cols = np.nonzero(grid != OccupancyMap.UNKNOWN)
    if rows.size == 0:
        return None
    here, goal = fine.cells(state[:2]), fine.cells(goal_xy)
    pad = int(round(WAY_MARGIN / PLAN_CELL))
    reach = int(round(WAY_DETOUR / PLAN_CELL))  # a way strays at most this far beyond the two
    r0 = max(0, min(rows.min(), here[0], goal[0]) - pad, min(here[0], goal[0]) - reach)
    c0 = max(0, min(cols.min(), here[1], goal[1]) - pad, min(here[1], goal[1]) - reach)
    r1 = min(max(rows.max(), here[0], goal[0]) + pad, max(here[0], goal[0]) + reach) + 1
    c1 = min(max(cols.max(), here[1], goal[1]) + pad, max(here[1], goal[1]) + reach) + 1
    crop = grid[r0:r1, c0:c1]
    clearance = ndimage.distance_transform_edt(crop != OccupancyMap.OBSTACLE) * PLAN_CELL
    cost = np.where(clearance > CORE_SHARE * smap.body_radius, 1.0, np.inf)
    cost[clearance <= smap.body_radius + CAUTION_MARGIN] *= 5.0
    cost[crop == OccupancyMap.UNKNOWN] *= 2.0
    start = (int(here[0]) - r0, int(here[1]) - c0)
    # The body stands where it stands: a map that puts obstacles at its side (a few cm of
    # odometry error, a chair leg) must not wall it in. Near it, any cell not itself an
    # obstacle is passable, dearly.
    ij = np.indices(crop.shape)
    near = np.hypot(ij[0] - start[0], ij[1] - start[1]) * PLAN_CELL <= ESCAPE_RADIUS
    cost[near & ~np.isfinite(cost) & (crop != OccupancyMap.OBSTACLE)] = 20.0
    cost[start] = 1.0
    dist, pred = grid_distances(cost, start)
    end, _ = nearest_reachable(dist, (int(goal[0]) - r0, int(goal[1]) - c0), tie_break=0.1)
    node, path = int(end[0]) * dist.shape[1] + int(end[1]), []
    while node >= 0:
        path.append(divmod(node, dist.shape[1]))
        node = int(pred[node])
    return np.array(path[::-1], int) + (r0, c0)


def way_to(
    smap: SearchMap, state: np.ndarray, goal_xy: np.ndarray
) -> tuple[float, float, float] | None:
    """``(forward, left, length)``: the unit body-frame direction of the point ``lookahead`` ahead
    on ``way_path`` from map-frame ``state`` towards ``goal_xy``, and the way's length (m); None
    when nothing is seen yet."""
    path = way_path(smap, state, goal_xy)
    if path is None:
        return None
    if len(path) == 1:
        return 0.0, 0.0, 0.0
    length = float(np.hypot(*np.diff(path, axis=0).T).sum()) * PLAN_CELL
    ahead = path[min(int(round(ExecutorConfig.lookahead / PLAN_CELL)), len(path) - 1)]
    forward, left = smap.body_frame(state, smap.fine.centre(*ahead))
    norm = max(math.hypot(forward, left), 1e-6)
    return forward / norm, left / norm, length


def turn_bearing(bearing: float, last_turn: float, config: ExecutorConfig) -> float:
    """The turn (radians, left positive) towards ``bearing`` for a body whose last step turned
    by ``last_turn`` (any scale: its sign counts). A body that side-steps moves whichever way it
    turns, so it takes the bearing as it is; one that cannot (``lateral`` False) makes no
    headway until it faces the way, so near straight behind (``TURN_KEEP``) it keeps turning
    the way it was turning: the long way round costs it at most ``2 * TURN_KEEP``."""
    if config.lateral or abs(bearing) <= math.pi - TURN_KEEP or bearing * last_turn >= 0:
        return bearing
    return bearing + math.copysign(2.0 * math.pi, last_turn)


def stand_off_distance(above_camera: float, config: ExecutorConfig, stood: int = 0) -> float:
    """How near (m, horizontally) the body goes to a target estimate ``above_camera`` metres
    over its camera (``high_stand_off`` when that is more than ``above_eyes``), after standing
    ``stood`` steps at it without the episode ending (``closer_after``, ``closer_step``)."""
    stand_off = config.approach_distance
    if above_camera > config.above_eyes:
        stand_off = max(config.approach_distance, config.high_stand_off)
    return max(stand_off - config.closer_step * max(stood - config.closer_after + 1, 0), 0.0)


def at_stand_off(smap: SearchMap, state: np.ndarray, goal_xy: np.ndarray, config: ExecutorConfig,
                 stood: int = 0) -> bool:  # fmt: skip
    """The go cell at ``goal_xy`` is the target's and the body at map-frame ``state`` stands
    within 2 cm of its stand-off from the estimate (or nearer)."""
    if not aims_at_target(smap, goal_xy, config):
        return False
    target = smap.target_xyz
    distance = math.dist(smap.body_frame(state, target[:2]), (0.0, 0.0))
    return distance <= stand_off_distance(float(target[2]) - state[3], config, stood) + 0.02


def slide(move: tuple[float, float], bump: np.ndarray | None) -> tuple[float, float]:
    """The body-frame ``move`` without its part into ``bump`` (the body-frame unit of the last
    move blocked): along the edge that stopped it, as a hand slides along a wall, not into the
    edge again (the map's escape cells near the body let the way run into it)."""
    if bump is None:
        return move
    into = move[0] * bump[0] + move[1] * bump[1]
    if into <= 0:
        return move
    return move[0] - into * bump[0], move[1] - into * bump[1]


def aims_at_target(smap: SearchMap, goal_xy: np.ndarray, config: ExecutorConfig) -> bool:
    """A go cell at ``goal_xy`` means "go to the target": the map has an estimate within
    ``target_radius`` of it."""
    target = smap.target_xyz
    return target is not None and math.dist(goal_xy, target[:2]) <= config.target_radius


def step_towards(smap: SearchMap, state: np.ndarray, goal_xy: np.ndarray, gaze_xy: np.ndarray,
                 config: ExecutorConfig = ExecutorConfig(), last_turn: float = 0.0,
                 stood: int = 0) -> np.ndarray:  # fmt: skip
    """The normalised action ``[dx, dy, dyaw, dtilt, dpan]`` that walks the body at map-frame
    ``state`` one step towards ``goal_xy`` and turns its head towards ``gaze_xy``;
    ``last_turn``: the body's last yaw step (``turn_bearing``; only a body without side-steps
    reads it); ``stood``: steps the body has stood at the target's estimate
    (``stand_off_distance``). After ``slide_after`` moves blocked in a row it slides along what
    stopped it (``slide``)."""
    move, face = None, None
    bump = None  # a body that cannot side-step would turn to slide: it does not
    if smap.bump is not None and smap.bumps >= config.slide_after and config.lateral:
        c, s = math.cos(state[2]), math.sin(state[2])
        bump = np.array([c * smap.bump[0] + s * smap.bump[1], -s * smap.bump[0] + c * smap.bump[1]])
    target = smap.target_xyz
    to_target = (
        smap.body_frame(state, target[:2]) if aims_at_target(smap, goal_xy, config) else None
    )
    # Going to the target, the way leads to the estimate itself: the chosen cell's centre moves
    # as the body moves and turns (the window moves with it) and as the estimate settles, and a
    # way to a point on one side of the table the target stands on, then the other, turns the
    # body back and forth in view of the target without a step nearer.
    way = way_to(smap, state, goal_xy if to_target is None else target[:2])
    back = 0.0
    if to_target is not None:
        distance = math.hypot(*to_target)
        stand_off = stand_off_distance(float(target[2]) - state[3], config, stood)
        room = max(distance - stand_off, 0.0)
        if distance < stand_off - BACK_SLACK:
            back = stand_off - distance  # too near to see it: step back, facing it
        elif way is not None and way[2] > 0:
            step = min(way[2], config.stride, room)
            move = _some(slide((way[0] * step, way[1] * step), bump))
        way_ends = way is None or way[2] == 0
        if move is None and not back and room > 0 and (bump is not None or (way_ends and not smap.blocked)):  # fmt: skip
            step = min(config.stride, room)  # on the way's last cell, or sliding: straight at it
            move = slide((to_target[0] / distance * step, to_target[1] / distance * step), bump)
        if move is None:
            face = math.atan2(to_target[1], to_target[0])
    elif way is not None and way[2] > 0:
        step = min(way[2], config.stride)
        move = _some(slide((way[0] * step, way[1] * step), bump))
    action = np.zeros(5)
    if move is not None:
        heading = math.atan2(move[1], move[0])
        if bump is None:  # sliding, it side-steps without turning: a turn swings it back in
            action[2] = turn_bearing(heading, last_turn, config) / MAX_STEP[2]
        if abs(heading) < config.walk_heading:
            action[0] = move[0] / MAX_STEP[0]
        action[1] = move[1] / MAX_STEP[1] if config.lateral else 0.0
    elif face is not None:
        action[2] = turn_bearing(face, last_turn, config) / MAX_STEP[2]
        if back > 0:
            step = min(back, MAX_STEP[0])
            forward, left = (-v / distance * step for v in to_target)
            action[0] = forward / MAX_STEP[0]
            action[1] = left / MAX_STEP[1] if config.lateral else 0.0
    action[:3] = np.clip(action[:3], -1.0, 1.0)
    action[3:] = look_at(smap, state, gaze_xy, turn=float(action[2]) * MAX_STEP[2])
    return np.clip(action, -1.0, 1.0).astype(np.float32)


def _some(move: tuple[float, float]) -> tuple[float, float] | None:
    """``move``, or None when it is too short to take (2 cm)."""
    return move if math.hypot(*move) > 0.02 else None


def look_at(smap: SearchMap, state: np.ndarray, gaze_xy: np.ndarray, turn: float = 0.0):
    """``[dtilt, dpan]`` (normalised) turning the head of the body at ``state`` towards the top
    of what the map saw at ``gaze_xy`` (at the target's estimate, when the cell is the target's),
    allowing for the body turning by ``turn`` this step."""
    forward, left = smap.body_frame(state, gaze_xy)
    distance = max(math.hypot(forward, left), 0.3)
    pan = wrap_angle(math.atan2(left, forward) - turn)
    target = smap.target_xyz
    if target is not None and math.dist(gaze_xy, target[:2]) <= ExecutorConfig.target_radius:
        height = float(target[2])  # the mask's estimate: look at the target itself
    else:
        height = smap.surface_height(gaze_xy)
    tilt = math.atan2(height - state[3], distance)
    tilt = min(max(tilt, TILT_LIMITS[0]), TILT_LIMITS[1])
    pan = min(max(pan, PAN_LIMITS[0]), PAN_LIMITS[1])
    return np.array([(tilt - state[4]) / MAX_STEP[3], (pan - state[5]) / MAX_STEP[4]])
