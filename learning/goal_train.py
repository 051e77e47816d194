"""The learned searcher's recipe (``egoseek train --recipe search``): DAgger from a privileged
teacher, on homes the policy will never be evaluated in.

The teacher knows where the target is (``info["target"]`` and the body's true pose: privileged,
training time only). Its labels are the cell of the target in the body's egocentric window (where
to go; clipped to the window's edge when farther) and, for the head, the same cell, or the cell
``gaze_radius`` towards it when farther. The student sees only what the body senses
(``goal_policy.sensed_inputs``), so to match the teacher it must learn where a target is likely
to be given what the map shows so far: unexplored rooms, table tops not yet looked at, the
mask's first glimpse. With ``teacher="exit"`` both labels aim instead at where the way to the
target over the student's own map first enters unseen space (``exit_point``): which frontier
to go through, a question the map can answer. Each round plays ``episodes_per_round`` episodes in which each step is the
teacher's with probability ``beta ** round`` (round 0: all teacher), else the student's; every
step's inputs are stored with the teacher's labels, and the network is trained on all the
rounds so far (cross-entropy on both heatmaps). Each episode, DAgger's and PPO's, draws its
odometry noise from ``odometry_noise`` (domain randomisation for the noisy protocol). Each
episode's random draws come from a stream of its own, so Ray workers (``--workers N``,
goal_collect.py) play the same rounds as this process.

Here: the recipe (``SearchRecipe``), the teacher's labels, the training env, one round's fit
and the policy file; ``goal_collect.py`` plays the episodes, ``goal_run.py`` runs the whole
recipe into a run folder (``train_search``).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from .goal_policy import (
    GOAL_POLICY_FORMAT,
    GoalMapPolicy,
    GoalNetConfig,
    cell_index,
)

CHECKPOINT, DATASET, POLICY = "checkpoint.pt", "dataset.npz", "policy.pt"
IMITATION_POLICY = "policy-imitation.pt"  # the policy before RL: what RL added is measured on it
SEARCH_CHECKPOINT_FORMAT = "egoseek-search-checkpoint/1"
EXIT_DEPTH = 0.6
"""Metres beyond the frontier an ``exit`` label lies (one choice cell)."""
EXIT_MIN = 1.2
"""Metres along the way an ``exit`` label lies at least."""


DISTANCE_REWARDS = ("negative", "progress")
"""Readings of equation 2's distance term for PPO (``SearchRecipe.rl_distance_reward``)."""


@dataclass(frozen=True)
class SearchRecipe:
    """Hyperparameters of the learned searcher's DAgger recipe."""

    net: GoalNetConfig = field(default_factory=GoalNetConfig)
    """The network and its map (saved in the policy)."""
    train_homes: int = 50
    """Procedural homes ``0..train_homes-1`` (evaluation's held-out homes are 1000-1049)."""
    height_range: tuple[float, float] = (0.4, 1.8)
    """Camera heights drawn per episode (Table 1 evaluates 0.45, 1.05 and 1.65 m)."""
    height_noise: float = 0.0
    """Per-step camera height noise (m). The map takes the camera at its nominal height, so
    noise here puts the floor among the obstacles; evaluation has none."""
    teacher: str = "target"
    """The go label: ``target``, the target's cell whatever the map shows (``search.pt``'s
    recipe); ``exit``, where the optimistic way over the student's own map to the target first
    enters unknown space (the target itself once the way is all seen, or the student has
    sighted it). Measured side by side in docs/learning.md."""
    locked_tilt: float | None = None
    """None: the head moves. A tilt (rad): the head is locked at it, pan 0 (section 6.2's
    ablation, made fair: at -0.35 a 1.65 m camera still sees table tops ahead; level it does
    not)."""
    placement: str = "everywhere"
    """Where targets are placed (section 6.1's training placement: cabinets included)."""
    odometry_noise: tuple[tuple[float, float], ...] = ((0.0, 0.0), (0.02, 0.02), (0.03, 0.03))
    """Per-episode odometry noise (xy m, yaw rad per moving step), drawn uniformly."""
    rounds: int = 10
    """DAgger rounds (round 0 is the teacher alone)."""
    episodes_per_round: int = 40
    """Episodes played per round."""
    beta: float = 0.5
    """The teacher acts with probability ``beta ** round`` at each step."""
    updates_per_round: int = 800
    """Gradient steps after each round, on everything gathered so far."""
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    gaze_weight: float = 0.5
    """Weight of the look head's cross-entropy against the go head's."""
    max_steps: int = 100
    """Episode length (T_max, as evaluation)."""
    rl_iterations: int = 20
    """PPO iterations after imitation (goal_rl.py; 0: imitation only)."""
    rl_episodes: int = 16
    """Episodes played per PPO iteration."""
    rl_value_warmup: int = 2
    """First iterations that train the value head alone."""
    rl_lr: float = 1e-4
    rl_epochs: int = 3
    rl_minibatch: int = 64
    rl_clip: float = 0.2
    rl_target_kl: float = 0.0
    """An iteration's policy updates stop when the approximate KL from the policy that played
    passes this (0: never)."""
    rl_gamma: float = 0.99
    rl_lambda: float = 0.95
    rl_value_coef: float = 0.5
    rl_entropy: float = 0.001
    """Entropy bonus of the go cell's softmax."""
    rl_temperature: float = 0.5
    """Softmax temperature of the choices played and optimised (evaluation takes the argmax)."""
    rl_distance_reward: str = "negative"
    """Equation 2's distance term for PPO: ``negative``, as written (minus the distance while
    the target is visible); ``progress``, the distance gained towards it while visible
    (``goal_rl.progress_reward``)."""
    rl_reward_scale: float = 0.1
    """Rewards times this for the value head and the advantages (equation 2's returns reach
    -100: unscaled, the value regression's gradients dwarf the policy's)."""

    def __post_init__(self) -> None:
        if self.rl_distance_reward not in DISTANCE_REWARDS:  # before a run, not at its RL phase
            raise ValueError(f"rl_distance_reward must be one of {DISTANCE_REWARDS}, got "
                             f"{self.rl_distance_reward!r}")  # fmt: skip

    def to_dict(self) -> dict:
        out = asdict(self)
        out["net"] = self.net.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict) -> SearchRecipe:
        data = dict(data)
        data["net"] = GoalNetConfig.from_dict(data["net"])
        data["height_range"] = tuple(data["height_range"])
        data["odometry_noise"] = tuple(tuple(n) for n in data["odometry_noise"])
        return cls(**data)


SMOKE = SearchRecipe(net=GoalNetConfig(channels=(4, 8, 16), vector_hidden=16), rounds=2, episodes_per_round=2, updates_per_round=3, batch_size=4,
                     train_homes=1, max_steps=8, rl_iterations=2, rl_episodes=2,
                     rl_value_warmup=1, rl_minibatch=8)  # fmt: skip
"""A recipe small enough for the tests (seconds)."""


def teacher_cells(policy: GoalMapPolicy, true_state: np.ndarray, target: np.ndarray,
                  state: np.ndarray | None = None, teacher: str = "target") -> tuple[int, int]:  # fmt: skip
    """The privileged labels: flat indices of the go cell and the look cell in the body's window.

    ``target``: the go cell is the target's (clipped to the window), the look cell the target's
    or ``gaze_radius`` towards it. ``exit`` (needs the student's map-frame ``state``): both aim
    at ``exit_point`` instead, so a label never lies in space the student has not seen unless
    the way to the target leads there: what it must learn is which unseen part of its map hides
    the target, not where the target is."""
    dx, dy = target[0] - true_state[0], target[1] - true_state[1]
    c, s = math.cos(true_state[2]), math.sin(true_state[2])
    forward, left = c * dx + s * dy, -s * dx + c * dy
    if teacher == "exit":
        forward, left = exit_point(policy, state, forward, left)
    return window_cells(policy, forward, left)


def exit_point(policy: GoalMapPolicy, state: np.ndarray, forward: float, left: float) -> tuple[float, float]:  # fmt: skip
    """(forward, left) of where the optimistic way from the student's map-frame ``state`` to the
    target (``forward``, ``left`` from the body, truth) first enters unknown space; the target's
    own when the way is all seen or the student's map has sighted the target."""
    from .executor import way_path
    from .mapping import PLAN_CELL, OccupancyMap

    smap = policy.smap
    if smap.target_xyz is not None:
        return forward, left
    c, s = math.cos(state[2]), math.sin(state[2])
    target_xy = np.array([state[0] + c * forward - s * left, state[1] + s * forward + c * left])
    path = way_path(smap, state, target_xy)
    if path is None:
        return forward, left
    unknown = np.flatnonzero(smap.fine.grid()[path[:, 0], path[:, 1]] == OccupancyMap.UNKNOWN)
    if unknown.size == 0:
        return forward, left
    # A little into the unknown, and never at the body's feet (unseen space beside it, out of
    # the camera's view, would make the label "stand still").
    along = np.r_[0.0, np.cumsum(np.hypot(*np.diff(path, axis=0).T))] * PLAN_CELL
    beyond = np.searchsorted(along, max(along[unknown[0]] + EXIT_DEPTH, EXIT_MIN))
    return smap.body_frame(state, smap.fine.centre(*path[min(beyond, len(path) - 1)]))


def window_cells(policy: GoalMapPolicy, forward: float, left: float) -> tuple[int, int]:
    """The go cell of a point (forward, left) from the body (clipped to the window) and the look
    cell (the point's, or ``gaze_radius`` towards it)."""
    cfg = policy.config
    reach = (cfg.map_size // 2 - 1) * cfg.cell
    scale = min(1.0, reach / max(abs(forward), abs(left), 1e-9))
    goal = cell_index(cfg, forward * scale, left * scale)
    shrink = min(1.0, (cfg.gaze_radius - cfg.out_cell) / max(math.hypot(forward, left), 1e-9))
    gaze = cell_index(cfg, forward * shrink, left * shrink)
    if not policy.disc[gaze]:  # a target under the body: the disc's centre
        gaze = cell_index(cfg, 0.0, 0.0)
    return goal, gaze


def make_search_env(recipe: SearchRecipe, seed: int):
    from egoseek.sim import AgentConfig, SearchEnv

    head = {}
    if recipe.locked_tilt is not None:
        head = {"head_enabled": False,
                "agent_config": AgentConfig(head_enabled=False, locked_head=(recipe.locked_tilt, 0.0))}  # fmt: skip
    return SearchEnv(**head, scene=list(range(recipe.train_homes)), scene_cache=recipe.train_homes,
                     image_size=84, history=5, placement=recipe.placement, randomize_height=True,
                     height_range=recipe.height_range, height_noise=recipe.height_noise, seed=seed, max_steps=recipe.max_steps)  # fmt: skip


def fit(net, optimiser, data: dict[str, np.ndarray], recipe: SearchRecipe, rng: np.random.Generator,
        disc: np.ndarray) -> dict:  # fmt: skip
    """``updates_per_round`` gradient steps on ``data``; mean losses and go-cell accuracy."""
    import torch
    import torch.nn.functional as F

    from .goal_policy import to_tensors

    net.train()
    mask = torch.as_tensor(~disc)
    totals = {"goal_loss": 0.0, "gaze_loss": 0.0, "goal_accuracy": 0.0}
    n = len(data["goal"])
    for _ in range(recipe.updates_per_round):
        idx = rng.integers(0, n, recipe.batch_size)
        maps, depth, vector = to_tensors({k: data[k][idx] for k in ("map", "depth", "vector")}, "cpu")  # fmt: skip
        goal_logits, gaze_logits, _ = net(maps, depth, vector)
        goal = torch.as_tensor(data["goal"][idx])
        gaze = torch.as_tensor(data["gaze"][idx])
        goal_loss = F.cross_entropy(goal_logits, goal)
        gaze_loss = F.cross_entropy(gaze_logits.masked_fill(mask, -1e9), gaze)
        loss = goal_loss + recipe.gaze_weight * gaze_loss
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        totals["goal_loss"] += goal_loss.item()
        totals["gaze_loss"] += gaze_loss.item()
        totals["goal_accuracy"] += float((goal_logits.argmax(1) == goal).float().mean())
    net.eval()
    return {k: v / recipe.updates_per_round for k, v in totals.items()}


def policy_payload(net, recipe: SearchRecipe, *, rounds: int, seed: int, wall_s: float) -> dict:
    return {
        "format": GOAL_POLICY_FORMAT,
        "config": recipe.net.to_dict(),
        "net": {k: v.detach().cpu().clone() for k, v in net.state_dict().items()},
        "recipe": "search",
        "rounds": int(rounds),
        "seed": int(seed),
        "head_enabled": recipe.locked_tilt is None,
        "locked_head": [float(recipe.locked_tilt or 0.0), 0.0],
        "wall_s": float(wall_s),
    }
