"""The learned searcher: a network that reads its own map and frames and picks where to go and
where to look.

Each step the policy

1. integrates the newest depth frame and mask into its ``SearchMap`` at the pose its odometry
   gives (``info["body"]``: the body's own dead reckoning from the episode's start, noisy on a
   real body; never the simulator's pose), corrected by scan matching;
2. runs ``GoalMapNet`` on what it sensed: the egocentric map layers around the body, the newest
   depth frame, the mask features, the head angles, the camera height, the last action and the
   map's target estimate. The network outputs two heatmaps over the window (2x2 blocks of map
   cells: 0.6 m), where to go and where to look (the look one within ``gaze_radius``), and a
   value;
3. hands the two chosen cells to the executor (``executor.py``), which turns them into the
   abstract action: one step along the way to the go cell, the head turned at the look cell.

No planner output reaches the network (no path, no frontier, no distance computed by search):
the map is what the camera saw, and the decision is the network's. The policy file is a
``torch.save`` dict of tensors and plain values (``format`` ``egoseek-goal-policy/1``,
``config``, ``net``, ``head_enabled``, ``recipe``, ``rounds``, ``seed``, ``wall_s``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from .body import executed_action, sensed_state
from .checkpoint import PolicyError
from .executor import ExecutorConfig, aims_at_target, at_stand_off, step_towards
from .replay import resize_depth, to_uint8
from .search_map import LAYERS, VECTOR, SearchMap

GOAL_POLICY_FORMAT = "egoseek-goal-policy/1"
"""The ``format`` of a learned searcher's policy file."""

TURN_SPOT = 0.1
"""A step that moved the body less than this share of a full step forward, and turned it at
least this share of a full turn, turned it on the spot."""
TURN_HOLD = 7
"""A body that cannot side-step keeps its go cell for up to this many steps turning on the spot
(``keep_goal``): half a turn at full speed (pi / 0.5 rad a step)."""

INPUTS = ("depth", "map", "mask", "head", "height", "target", "blocked")
"""The network's inputs, by the names ``egoseek eval --zero-input`` takes."""
MASK_SIZE = 29  # sim/mask_features.py: 4 moments + a 5x5 grid of block sums


@dataclass(frozen=True)
class GoalNetConfig:
    """The network and the map it reads (saved in the policy file)."""

    map_size: int = 64
    """Cells on a side of the egocentric map window."""
    cell: float = 0.3
    """Metres per map cell (the window spans ``map_size * cell``: 19.2 m)."""
    depth_size: int = 42
    """The newest depth frame is area-resized to this side."""
    channels: tuple[int, int, int] = (16, 32, 64)
    """U-Net widths at 1/2, 1/4 and 1/8 of the window."""
    vector_hidden: int = 96
    """Width of the vector inputs' embedding (mask, head, height, the map's target estimate)."""
    gaze_radius: float = 5.0
    """The look cell is chosen within this many metres (the camera sees 0.1-6 m)."""
    executor: dict | None = None
    """ExecutorConfig overrides (``lateral`` False for a body that cannot side-step)."""
    go_keep: float = 1.5
    """Acting (deterministically), the last go cell stays the choice while the network scores
    it within this many logits of its best (0: its argmax at every step). Without it two cells
    of about equal score trade places from step to step and the body turns back and forth
    between them. Training's own choices take the argmax."""

    def to_dict(self) -> dict:
        out = asdict(self)
        out["channels"] = list(self.channels)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> GoalNetConfig:
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown goal-network settings {sorted(unknown)}")
        data = dict(data)
        if "channels" in data:
            data["channels"] = tuple(int(c) for c in data["channels"])
        return cls(**data)

    @property
    def out_size(self) -> int:
        """Choice cells on a side: the network picks among 2x2 blocks of map cells."""
        return self.map_size // 2

    @property
    def out_cell(self) -> float:
        return 2 * self.cell

    @property
    def vector_size(self) -> int:
        return MASK_SIZE + 2 + 1 + len(VECTOR)


def build_net(cfg: GoalNetConfig):
    """A ``GoalMapNet`` (torch imported only here)."""
    import torch
    from torch import nn

    def conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
        return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.ReLU())

    class GoalMapNet(nn.Module):
        """Map layers + coordinates -> a small U-Net; the depth CNN's and the vector MLP's
        features join at the bottleneck (1/8 of the window); two logit maps (go, look) at half
        the window's resolution, and a value read from the bottleneck's features detached (its
        regression in RL must not reshape what the heatmaps were taught)."""

        def __init__(self) -> None:
            super().__init__()
            c1, c2, c3 = cfg.channels
            self.down1 = nn.Sequential(conv(len(LAYERS) + 3, c1, 2), conv(c1, c1))
            self.down2 = nn.Sequential(conv(c1, c2, 2), conv(c2, c2))
            self.down3 = nn.Sequential(conv(c2, c3, 2), conv(c3, c3))
            self.depth = nn.Sequential(
                nn.Conv2d(1, 16, 5, 2, 2), nn.ReLU(), nn.Conv2d(16, 32, 3, 2, 1), nn.ReLU(),
                nn.Conv2d(32, 32, 3, 2, 1), nn.ReLU(), nn.AdaptiveAvgPool2d(3), nn.Flatten(),
                nn.Linear(32 * 9, 64), nn.ReLU())  # fmt: skip
            self.vector = nn.Sequential(nn.Linear(cfg.vector_size, cfg.vector_hidden), nn.ReLU(),
                                        nn.Linear(cfg.vector_hidden, cfg.vector_hidden), nn.ReLU())  # fmt: skip
            joined = 64 + cfg.vector_hidden
            self.join = nn.Conv2d(c3 + joined, c3, 1)
            self.up3 = conv(c3 + c2, c2)
            self.up2 = conv(c2 + c1, c1)
            self.logits = nn.Conv2d(c1, 2, 1)
            self.value = nn.Sequential(nn.Linear(c3 + joined, 64), nn.ReLU(), nn.Linear(64, 1))
            axis = torch.linspace(-1.0, 1.0, cfg.map_size)
            rows, cols = torch.meshgrid(axis, axis, indexing="ij")
            coords = torch.stack([rows, cols, torch.sqrt(rows**2 + cols**2)])
            self.register_buffer("coords", coords[None], persistent=False)

        def forward(self, maps, depth, vector):
            b = maps.shape[0]
            x1 = self.down1(torch.cat([maps, self.coords.expand(b, -1, -1, -1)], 1))
            x2 = self.down2(x1)
            x3 = self.down3(x2)
            joined = torch.cat([self.depth(depth), self.vector(vector)], 1)
            pooled = torch.cat([x3.mean((2, 3)), joined], 1)
            grid = joined[:, :, None, None].expand(-1, -1, x3.shape[2], x3.shape[3])
            x3 = torch.relu(self.join(torch.cat([x3, grid], 1)))
            up = nn.functional.interpolate
            y = self.up3(torch.cat([up(x3, scale_factor=2.0), x2], 1))
            y = self.up2(torch.cat([up(y, scale_factor=2.0), x1], 1))
            y = self.logits(y)
            return y[:, 0].flatten(1), y[:, 1].flatten(1), self.value(pooled.detach())[:, 0]

    return GoalMapNet()


def cell_centres(cfg: GoalNetConfig) -> tuple[np.ndarray, np.ndarray]:
    """(forward, left) metres from the body of the centre of each choice cell ``[n, n]``: the
    window's cells in 2x2 blocks (``out_size`` a side, ``out_cell`` metres), row 0 ahead."""
    offsets = (cfg.map_size // 2 - 0.5 - 2 * np.arange(cfg.out_size)) * cfg.cell
    return np.meshgrid(offsets, offsets, indexing="ij")


def cell_index(cfg: GoalNetConfig, forward: float, left: float) -> int:
    """The flat index of the choice cell nearest (forward, left), clipped to the window."""
    first = (cfg.map_size // 2 - 0.5) * cfg.cell
    row = min(max(int(round((first - forward) / cfg.out_cell)), 0), cfg.out_size - 1)
    col = min(max(int(round((first - left) / cfg.out_cell)), 0), cfg.out_size - 1)
    return row * cfg.out_size + col


def cell_point(cfg: GoalNetConfig, state: np.ndarray, index: int) -> np.ndarray:
    """Map-frame xy of choice cell ``index`` seen from map-frame ``state``."""
    forward, left = (a.ravel()[index] for a in cell_centres(cfg))
    c, s = math.cos(state[2]), math.sin(state[2])
    return np.array([state[0] + c * forward - s * left, state[1] + s * forward + c * left])


def gaze_disc(cfg: GoalNetConfig) -> np.ndarray:
    """Flat bool ``[out_size**2]``: the cells the look head may choose (within ``gaze_radius``)."""
    forward, left = cell_centres(cfg)
    return (np.hypot(forward, left) <= cfg.gaze_radius).ravel()


def sensed_inputs(smap: SearchMap, state: np.ndarray, obs: dict, cfg: GoalNetConfig) -> dict[str, np.ndarray]:
    """The network's inputs at map-frame ``state`` (what ``GoalMapPolicy`` and the trainer
    store): ``map`` uint8 ``[C, N, N]`` (layers x 255), ``depth`` uint8 ``[1, D, D]``,
    ``vector`` float32 (mask, head, height, the map's ``VECTOR``).

    The last action is not among them: in the teacher's steps it points at the target, and a
    student given it learns to keep going the way it went (the copycat problem of imitation).
    The ``goal`` layer is the student's own last choice, in training as when it acts."""
    layers = smap.egocentric(state)
    depth = resize_depth(np.asarray(obs["depth"][:1], np.float32), cfg.depth_size)
    vector = np.concatenate([
        np.asarray(obs["mask"], np.float32),
        np.asarray(obs["head"], np.float32),
        np.array([state[3] / 2.0], np.float32),
        smap.vector(state),
    ])  # fmt: skip
    return {"map": to_uint8(np.clip(layers, 0.0, 1.0)), "depth": to_uint8(depth), "vector": vector}


VECTOR_SLICES = {
    "mask": slice(0, MASK_SIZE),
    "head": slice(MASK_SIZE, MASK_SIZE + 2),
    "height": slice(MASK_SIZE + 2, MASK_SIZE + 3),
    "target": slice(MASK_SIZE + 3, MASK_SIZE + 7),
    "blocked": slice(MASK_SIZE + 7, MASK_SIZE + 9),  # blocked, and the mask shows it now
}


def zero_inputs(inputs: dict[str, np.ndarray], names) -> dict[str, np.ndarray]:
    """``sensed_inputs``'s output with the named ``INPUTS`` zeroed (the ablations)."""
    out = {k: v.copy() for k, v in inputs.items()}
    for name in names:
        if name in ("map", "depth"):
            out[name][:] = 0
        else:
            out["vector"][..., VECTOR_SLICES[name]] = 0.0
    return out


def to_tensors(batch: dict[str, np.ndarray], device):
    """uint8/float arrays (a leading batch axis) -> the network's float tensors."""
    import torch

    maps = torch.as_tensor(batch["map"], device=device).float() / 255.0
    depth = torch.as_tensor(batch["depth"], device=device).float() / 255.0
    vector = torch.as_tensor(batch["vector"], device=device).float()
    return maps, depth, vector


class GoalMapPolicy:
    """A trained ``GoalMapNet`` with its map and executor; the policy interface of load_policy."""

    name = "learned"

    def __init__(self, payload: dict, device: str = "cpu", source: str = ""):
        import torch

        self.config = GoalNetConfig.from_dict(payload["config"])
        self.meta = {k: v for k, v in payload.items() if k not in ("net", "config")}
        self.source = source
        self.head_enabled = bool(payload.get("head_enabled", True))
        self.locked_head = tuple(float(a) for a in payload.get("locked_head", (0.0, 0.0)))  # head off
        self.device = torch.device(device)
        self.net = build_net(self.config).to(self.device).eval()
        self.net.load_state_dict(payload["net"])
        self.executor = ExecutorConfig(**(self.config.executor or {}))
        self.disc = gaze_disc(self.config)
        self.rng = np.random.default_rng(int(payload.get("seed", 0)))
        self.smap = SearchMap(self.config.map_size, self.config.cell)
        self.last_action = np.zeros(5, np.float32)
        self.last_odometry: np.ndarray | None = None
        self.sidesteps = True  # the body's (info["body"]): False, the executor turns and walks
        self.zeroed: frozenset[str] = frozenset()
        self.last_choice: dict | None = None  # the last step's cells and value (viewer, tests)
        self.goal_logits: np.ndarray | None = None  # the last choice's go scores
        self.kept_goal: np.ndarray | None = None  # map-frame xy of the last go cell acted on
        self.turns = 0  # steps in a row the body turned on the spot (no side-steps: keep_goal)
        self.stood = 0  # steps in a row the body stood at the target's estimate (executor)

    input_names = INPUTS
    image_size = 84
    needs_state = True

    def reset(self, info: dict | None = None) -> None:
        self.smap.reset()
        self.last_action = np.zeros(5, np.float32)
        self.last_odometry = None
        self.last_choice = None
        self.goal_logits = None
        self.kept_goal = None
        self.turns = 0
        self.stood = 0

    def fork(self) -> GoalMapPolicy:
        """A copy sharing the weights, with its own copy of the map (the replanner imagines)."""
        twin = copy.copy(self)
        twin.smap = copy.deepcopy(self.smap)
        twin.last_action = self.last_action.copy()
        twin.rng = copy.deepcopy(self.rng)
        return twin

    def observe(self, obs: dict, info: dict | None) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Integrate this frame; the map-frame state and the network's inputs."""
        body, state = sensed_state(obs, info, self.source or "the learned searcher")
        if body.body_radius is not None:
            self.smap.body_radius = float(body.body_radius)
        self.sidesteps = body.sidesteps
        from_odometry = body.action_from_odometry and not body.blocked
        if from_odometry and self.last_odometry is not None:  # policy.py: LearnedPolicy.prepare
            self.last_action = executed_action(self.last_odometry, state)
        self.last_odometry = state
        state = self.smap.observe(obs["depth"][0], obs["mask"], state, self.last_action)
        if body.blocked:
            self.smap.blocked = True
        inputs = sensed_inputs(self.smap, state, obs, self.config)
        return state, zero_inputs(inputs, self.zeroed) if self.zeroed else inputs

    def choose(self, inputs: dict[str, np.ndarray], deterministic: bool = True) -> tuple[int, int]:
        """The go and look cells (flat indices of the egocentric window)."""
        import torch

        tensors = to_tensors({k: v[None] for k, v in inputs.items()}, self.device)
        with torch.no_grad():
            goal, gaze, value = self.net(*tensors)
        goal = goal[0].cpu().numpy().astype(np.float64)
        gaze = np.where(self.disc, gaze[0].cpu().numpy().astype(np.float64), -np.inf)
        if deterministic:
            g, k = int(np.argmax(goal)), int(np.argmax(gaze))
        else:
            g, k = (int(self.rng.choice(v.size, p=softmax(v))) for v in (goal, gaze))
        self.goal_logits = goal
        self.last_choice = {"goal": g, "gaze": k, "value": float(value[0])}
        return g, k

    def keep_goal(self, state: np.ndarray, goal_cell: int) -> int:
        """``goal_cell``, or the last go cell acted on (seen from map-frame ``state`` now) while
        the last ``choose`` scored it within ``go_keep`` logits of ``goal_cell``.

        ``kept_goal`` becomes the chosen cell's centre seen from ``state``; a body that cannot
        side-step keeps the kept cell's point itself: re-read from the grid of a body that turned
        on the spot it moves by up to a third of a cell a step, and a way to it that changes
        sides of a table with it turns the body back and forth without a step forward.

        Such a body also keeps its go cell whatever the scores while it turns on the spot
        towards it (``TURN_HOLD`` steps at most), unless the new choice is the target's cell:
        its window turns with it, and a choice that changes with the heading (a cell ahead at
        one heading, another at the next) would turn it back and forth for good."""
        kept = None
        if self.config.go_keep > 0 and self.kept_goal is not None and self.goal_logits is not None:
            kept = cell_index(self.config, *self.smap.body_frame(state, self.kept_goal))
            if self.goal_logits[kept] >= self.goal_logits[goal_cell] - self.config.go_keep:
                goal_cell = kept
            elif self._turning() and not aims_at_target(
                self.smap, cell_point(self.config, state, goal_cell), self.executor
            ):
                goal_cell = kept
        if self.steps_sideways or goal_cell != kept:
            self.kept_goal = cell_point(self.config, state, goal_cell)
        if self.last_choice is not None:
            self.last_choice["goal"] = goal_cell
        return goal_cell

    def _turning(self) -> bool:
        """A body without side-steps turning on the spot (``TURN_HOLD`` steps at most)."""
        return not self.steps_sideways and 0 < self.turns <= TURN_HOLD

    @property
    def steps_sideways(self) -> bool:
        """The body side-steps (``BodySense.sidesteps``) and the executor lets it."""
        return self.sidesteps and self.executor.lateral

    def act(self, obs: dict, deterministic: bool = True, info: dict | None = None) -> np.ndarray:
        state, inputs = self.observe(obs, info)
        goal_cell, gaze_cell = self.choose(inputs, deterministic)
        goal_xy = None
        last = self.last_action  # the move that brought the body here: a turn on the spot?
        on_the_spot = abs(float(last[0])) < TURN_SPOT and abs(float(last[2])) >= TURN_SPOT
        self.turns = self.turns + 1 if on_the_spot else 0
        if deterministic:
            goal_cell = self.keep_goal(state, goal_cell)
            if not self.steps_sideways:
                goal_xy = self.kept_goal.copy()  # the kept point itself (keep_goal)
        return self.execute(state, goal_cell, gaze_cell, goal_xy=goal_xy)

    def execute(self, state: np.ndarray, goal_cell: int, gaze_cell: int,
                chosen: int | None = None,
                goal_xy: np.ndarray | None = None) -> np.ndarray:  # fmt: skip
        """The abstract action walking towards ``goal_cell`` (or the map-frame point
        ``goal_xy`` in it) and looking at ``gaze_cell``; the map's ``goal`` layer remembers
        ``chosen`` (the network's own go cell, when another one is executed: the trainer's
        teacher steps), else the goal. A body that cannot side-step turns as
        ``executor.turn_bearing`` says, from its last action's turn."""
        if goal_xy is None:
            goal_xy = cell_point(self.config, state, goal_cell)
        gaze_xy = cell_point(self.config, state, gaze_cell)
        self.smap.goal = goal_xy if chosen is None else cell_point(self.config, state, chosen)
        executor = self.executor
        if not self.sidesteps and executor.lateral:
            executor = dataclasses.replace(executor, lateral=False)
        last_turn = 0.0 if executor.lateral else float(self.last_action[2])
        look_xy = gaze_xy if self.head_enabled else goal_xy
        action = step_towards(self.smap, state, goal_xy, look_xy, executor, last_turn, self.stood)
        if not self.head_enabled:
            action[3:] = 0.0
        standing = at_stand_off(self.smap, state, goal_xy, executor, self.stood)
        self.stood = self.stood + 1 if standing else 0
        self.last_action = action
        return action.copy()


def softmax(logits: np.ndarray) -> np.ndarray:
    z = logits - logits[np.isfinite(logits)].max()
    p = np.where(np.isfinite(z), np.exp(z), 0.0)
    return p / p.sum()


def load_goal_policy(payload: dict, path: str, device: str = "cpu") -> GoalMapPolicy:
    """A ``GoalMapPolicy`` from a ``torch.load``-ed policy file, or a PolicyError naming what is
    missing."""
    missing = [k for k in ("config", "net") if k not in payload]
    if missing:
        raise PolicyError(f"{path}: a {GOAL_POLICY_FORMAT} file needs {missing}; it has "
                          f"{sorted(payload)}")  # fmt: skip
    try:
        return GoalMapPolicy(payload, device=device, source=str(path))
    except (RuntimeError, ValueError, TypeError) as exc:
        first = str(exc).splitlines()[0]
        raise PolicyError(f"{path}: its weights do not fit this version's goal network "
                          f"({first}); retrain with `egoseek train --recipe search`") from None  # fmt: skip
