"""Online motion replanning and synthesis: the paper's Algorithm 1, and the 1-step baseline.

The replanner owns no world: it is built on callables, so the same code runs in-process for
evaluation and over services in the replanner node.

- ``render(state[6]) -> (depth[H, W], mask[H, W])``: the camera at an abstract state;
- ``policy(obs, state[6]) -> action[5]``: the search policy on ``{"depth": [K, H, W],
  "mask": [29], "head": [2]}`` (SearchEnv's observation); ``state`` is the abstract state the
  observation was rendered at, for policies that need odometry (``policy_callable`` adapts
  ``egoseek.learning`` policies). During planning the policy sees imagined observations; a
  policy that keeps memory between calls should imagine with a copy (``imagination=``,
  ``imagination_copies``), or it will remember imagined frames too;
- ``step(state[6], action[5]) -> state[6]``: the abstract agent's transition (collisions
  included: plans stay collision-free for the abstract body);
- ``generator``: a :class:`~egoseek.motion.base.MotionGenerator`;
- ``clearance(xy[N, 2]) -> [N]`` (optional): distance to the nearest obstacle footprint, e.g.
  ``scene.free_space.clearance``, to catch the character's footprint penetrating furniture (a
  generator that keeps its own footprint out of furniture, pfnn, is given it too).

One :meth:`Replanner.cycle` is Algorithm 1 (line numbers in the comments):

- lines 2-7: from ``s_0`` and the current depth history, roll the policy out on the abstract
  model for ``T`` steps (imagined observations, on a *copy* of the history);
- line 8: the motion generator follows the plan and returns its first ``M`` poses;
- lines 9-17: along the executed poses, regenerate the abstract states (root and camera height
  from the pose), render them into the *real* history, query the policy on each regenerated
  observation and let its head command overwrite the pose's head.

Indexing: the paper lists ``q_0 .. q_{M-1}`` with ``q_0`` the current pose and renders ``o_M``
separately (line 17). Our generators return the poses *after* each executed step, ``q_1 .. q_M``
(``q_0`` is where the body already is); iteration ``i`` queries the policy on ``o_i``, steps the
abstract model to get ``s_{i+1}``'s head, takes ``s_{i+1}``'s root and height from ``q_{i+1}``,
and renders ``o_{i+1}``. So every executed step is rendered exactly once, and the last render is
line 17's ``o_M`` at the pose where the body really is.

Collisions of the character: the abstract plan is collision-free for the abstract body (build
the abstract agent with the character's ``body_radius`` when it is the larger, so the plan is
collision-free for the character's footprint too), but the character deviates from the plan.
Executed poses (every generated frame when available) are checked against ``clearance``; at the
first pose whose footprint disc would go deeper into an obstacle the chunk is **truncated**,
the penetration is counted, the generator is re-synchronised to the last free pose, and the
replanner plans again from it. If even the first step would penetrate, the body holds its
position for one step (turning the head as the policy says).

Stuck: a body larger than the policy's can be held where the policy sees a way through. After
``ReplannerConfig.stuck_cycles`` cycles that asked it to move and left it in place, the first
real observation of each cycle carries ``"blocked": True`` (a bumper) until it moves again.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from egoseek.sim.agent import AgentConfig, wrap_angle
from egoseek.sim.observation import ObservationHistory

from .base import MotionChunk, MotionGenerator

Render = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
Policy = Callable[[dict, np.ndarray], np.ndarray]
Step = Callable[[np.ndarray, np.ndarray], np.ndarray]
Clearance = Callable[[np.ndarray], np.ndarray]
STILL = 0.01  # m: a cycle that moved the body less than this did not move it

METHODS = ("ours", "1-step")


@dataclass
class ReplannerConfig:
    """Algorithm 1's parameters and the 1-step baseline's."""

    T: int = 10
    """Plan horizon: abstract steps rolled out per plan (lines 3-7)."""
    M: int = 3
    """Executed steps per plan (line 8); the paper evaluates 1, 3, 5, 10."""
    history: int = 5
    """Depth frames in the policy's observation (K)."""
    method: str = "ours"
    """``ours`` (Algorithm 1) or ``1-step`` (section 6.4's baseline)."""
    one_step_horizon: int = 5
    """1-step: steps of the straight-line extrapolation the generator follows and executes."""
    action_scale: tuple[float, ...] = AgentConfig.max_step
    """1-step: per-step size of a +-1 action (the abstract body's, sim.agent.AgentConfig)."""
    tilt_limits: tuple[float, float] = AgentConfig.tilt_limits
    """1-step: head limits of the extrapolation (the abstract body's, sim.agent.AgentConfig)."""
    pan_limits: tuple[float, float] = AgentConfig.pan_limits
    footprint_margin: float = 0.0
    """Extra clearance (m) beyond the generator's ``body_radius`` before a pose penetrates."""
    stuck_cycles: int = 3
    """After this many cycles in a row whose plan asked the body forward or back by at least half
    a step and in which it moved less than ``STILL`` m, the next real observation says
    ``blocked`` (a bumper: a memory policy marks an obstacle ahead). The policy's memory cannot
    tell by itself: in the full-body loop it takes its last move from odometry. 0: never."""

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}; got {self.method!r}")
        if not 1 <= self.M <= self.T:
            raise ValueError(f"need 1 <= M <= T; got M={self.M}, T={self.T}")
        if self.history < 1 or self.one_step_horizon < 1:
            raise ValueError("history and one_step_horizon must be at least 1")
        if self.stuck_cycles < 0:
            raise ValueError(f"stuck_cycles must be 0 or more; got {self.stuck_cycles}")


@dataclass
class Cycle:
    """What one replanning cycle did.

    plan:      [P+1, 6] the abstract plan handed to the generator (P = T, or the 1-step horizon).
    actions:   [P, 5] the actions that made it (1-step: the one action repeated).
    states:    [k+1, 6] regenerated abstract states ``s_0 .. s_k`` along the executed motion.
    chunk:     the executed poses ``q_1 .. q_k`` (heads overwritten by the policy).
    penetrated: the generator's motion was cut short at a penetrating pose.
    held:      nothing could be executed safely; the body held still for one step.
    """

    plan: np.ndarray
    actions: np.ndarray
    states: np.ndarray
    chunk: MotionChunk
    penetrated: bool = False
    held: bool = False
    policy_queries: int = 0
    renders: int = 0
    visible: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """[k] the target's mask was non-empty in the frame rendered after each executed step."""

    @property
    def executed(self) -> int:
        return len(self.chunk)


def _default_features() -> Callable[[np.ndarray], np.ndarray]:
    from egoseek.sim.mask_features import mask_features

    return mask_features


class Replanner:
    """Algorithm 1 on injected callables (see the module docstring)."""

    def __init__(
        self,
        render: Render,
        policy: Policy,
        step: Step,
        generator: MotionGenerator,
        config: ReplannerConfig | None = None,
        clearance: Clearance | None = None,
        features: Callable[[np.ndarray], np.ndarray] | None = None,
        dense: bool = False,
        imagination: Callable[[], Policy] | None = None,
    ):
        """``imagination()``, when given, returns the policy to roll out in lines 3-7 (e.g. a
        copy of a policy that keeps memory between calls, so that imagined observations never
        enter the memory of the policy that acts); by default ``policy`` itself."""
        self.render, self.policy, self.step = render, policy, step
        self.imagination = imagination
        self.generator = generator
        self.config = config or ReplannerConfig()
        self.clearance = clearance
        generator.keep_free(clearance)  # pfnn keeps its own footprint out; the others ignore it
        self.features = features or _default_features()
        self.dense = dense
        self.state = np.zeros(6)
        self.history: ObservationHistory | None = None
        self.attempts = 0  # abstract trajectories generated (section 6.4's "number of attempts")
        self.penetrations = 0
        self.holds = 0
        self.still_cycles = 0  # cycles in a row that asked the body to move and left it in place
        self.bumps = 0  # observations that said "blocked" (ReplannerConfig.stuck_cycles)
        self.last_mask: np.ndarray | None = None  # the newest rendered target mask

    # -- episode ---------------------------------------------------------------------------

    def reset(self, state: np.ndarray) -> dict[str, np.ndarray]:
        """Start at abstract ``state``: the character stands there; the history is filled with
        the first frame (as SearchEnv does). Returns the first observation."""
        self.state = np.asarray(state, dtype=np.float64).copy()
        self.generator.reset(self.state)
        self.state[3] = self.generator.camera_height  # the character's own camera height
        depth, mask = self.render(self.state)
        self.history = ObservationHistory.start(
            depth, self.features(mask), self.state[4:6], self.config.history
        )
        self.last_mask = mask
        self.attempts = self.penetrations = self.holds = self.still_cycles = self.bumps = 0
        return self.history.observation()

    def cycle(self) -> Cycle:
        """One replanning cycle (``ours``: Algorithm 1; ``1-step``: the baseline)."""
        if self.history is None:
            raise RuntimeError("call reset(state) before cycle()")
        if self.config.method == "1-step":
            return self._one_step_cycle()
        plan, actions = self.plan()  # lines 2-7
        chunk = self.generator.generate(plan, self.config.M, dense=self.dense)  # line 8
        return self._execute(plan, actions, chunk, requery=True, queries=self.config.T)

    # -- Algorithm 1 -------------------------------------------------------------------------

    def plan(self) -> tuple[np.ndarray, np.ndarray]:
        """Lines 2-7: roll the policy out on the abstract model for T steps from ``s_0``."""
        T = self.config.T
        imagined = self.history.copy()  # imagined frames never enter the real history
        policy = self.imagination() if self.imagination is not None else self.policy
        states, actions = [self.state.copy()], []  # line 2: B = {s_0}
        for _ in range(T):  # line 3
            action = np.asarray(policy(imagined.observation(), states[-1]), np.float64)  # line 4
            nxt = np.asarray(self.step(states[-1], action), np.float64)  # line 5
            depth, mask = self.render(nxt)  # line 6
            imagined.push(depth, self.features(mask), nxt[4:6])
            states.append(nxt)  # line 7
            actions.append(action)
        self.attempts += 1
        return np.array(states), np.array(actions, np.float32)

    def _execute(
        self,
        plan: np.ndarray,
        actions: np.ndarray,
        chunk: MotionChunk,
        requery: bool,
        queries: int,
    ) -> Cycle:
        """Lines 9-17 on the collision-free part of ``chunk``."""
        chunk, penetrated, held = self._safe_prefix(plan, chunk)
        heads = chunk.head.copy()
        states = [self.state.copy()]
        renders, visible = 0, []
        stuck = 0 < self.config.stuck_cycles <= self.still_cycles
        for i in range(len(chunk)):  # line 9
            s_i = states[-1]
            if requery:
                obs = self.history.observation()
                if stuck and i == 0:  # the bumper, once per stuck cycle
                    obs["blocked"] = True
                    self.bumps += 1
                action = np.asarray(self.policy(obs, s_i), np.float64)  # line 14
                s_next = np.asarray(self.step(s_i, action), np.float64).copy()  # line 15
                queries += 1
            else:  # 1-step: the head follows the extrapolated plan
                s_next = plan[min(i + 1, len(plan) - 1)].copy()
            s_next[:3] = chunk.roots[i, :3]  # line 10: the root from the pose
            s_next[3] = chunk.roots[i, 3]  # line 11: the camera height from the pose
            heads[i] = s_next[4:6]  # line 16: overwrite the pose's head
            depth, mask = self.render(s_next)  # lines 12 and 17
            self.history.push(depth, self.features(mask), s_next[4:6])  # line 13
            self.last_mask = mask
            visible.append(bool(np.any(mask)))
            renders += 1
            states.append(s_next)
        self._count_still(actions, states)
        self.state = states[-1].copy()
        executed = chunk.with_head(heads)
        return Cycle(
            plan, actions, np.array(states), executed, penetrated, held, queries, renders,
            np.array(visible, bool),
        )  # fmt: skip

    def _count_still(self, actions: np.ndarray, states: list[np.ndarray]) -> None:
        """Count cycles whose plan asked for at least half a step forward or back and that moved
        the body less than ``STILL``."""
        asked = abs(float(actions[0][0])) >= 0.5
        moved = float(np.hypot(*(states[-1][:2] - states[0][:2])))
        self.still_cycles = self.still_cycles + 1 if asked and moved < STILL else 0

    # -- collisions of the character ---------------------------------------------------------

    def _safe_prefix(self, plan: np.ndarray, chunk: MotionChunk) -> tuple[MotionChunk, bool, bool]:
        """Cut ``chunk`` before its first step that penetrates an obstacle: a pose (or a frame
        within the step) whose footprint disc overlaps an obstacle *more* than the pose before
        it did. (Moving out of an overlap is allowed, so a start already touching furniture,
        as a body larger than the abstract one can be, does not freeze the character.)"""
        if self.clearance is None:
            return chunk, False, False
        radius = self.generator.body_radius + self.config.footprint_margin
        roots = chunk.roots if chunk.frames_roots is None else chunk.frames_roots
        per_step = len(roots) // len(chunk)
        clearance = self.clearance(np.vstack([self.state[:2], roots[:, :2]]))
        deeper = (clearance[1:] < radius) & (clearance[1:] < clearance[:-1] - 1e-9)
        bad = deeper.reshape(len(chunk), per_step).any(axis=1)
        if not bad.any():
            return chunk, False, False
        self.penetrations += 1
        k = int(np.argmax(bad))
        if k > 0:
            self.generator.reset(np.r_[chunk.roots[k - 1, :3], self.state[3], chunk.head[k - 1]])
            return chunk.truncated(k), True, False
        self.holds += 1
        return self._hold(plan), True, True

    def _hold(self, plan: np.ndarray) -> MotionChunk:
        """One step standing where the body is (the head may still turn)."""
        self.generator.reset(self.state)
        still = np.array([self.state, np.r_[self.state[:4], plan[1, 4:6]]])
        chunk = self.generator.generate(still, 1, dense=self.dense)
        here = np.r_[self.state[:3], chunk.roots[0, 3]]
        frames = None if chunk.frames_roots is None else np.tile(here, (len(chunk.frames_roots), 1))
        return dataclasses.replace(chunk, roots=here[None], frames_roots=frames)

    # -- the 1-step baseline -------------------------------------------------------------------

    def _one_step_cycle(self) -> Cycle:
        """Section 6.4's 1-step: one action, extrapolated along a straight line for N steps;
        the generator follows and executes all N; the head follows the extrapolation."""
        n = self.config.one_step_horizon
        action = np.asarray(self.policy(self.history.observation(), self.state), np.float64)
        self.attempts += 1
        plan = extrapolate(self.state, action, n, self.config)
        chunk = self.generator.generate(plan, n, dense=self.dense)
        actions = np.repeat(action[None].astype(np.float32), n, axis=0)
        return self._execute(plan, actions, chunk, requery=False, queries=1)


def policy_callable(policy, deterministic: bool = True, body_radius: float | None = None,
                    sidesteps: bool = True) -> Policy:  # fmt: skip
    """Adapt an ``egoseek.learning`` policy (``act(obs, deterministic, info)``) to ``Policy``.
    The character's motion is not the abstract agent's, so a policy with a memory takes its last
    action from the states it is called at (``action_from_odometry``), unless the observation
    says the body was ``blocked`` (``ReplannerConfig.stuck_cycles``). ``body_radius`` (the
    plans' radius, when wider than the abstract agent's): its memory's path hint keeps it.
    ``sidesteps`` False (the plans drop sideways moves, ``abstract_step``): the policy is told
    its body cannot make them (``BodySense.sidesteps``)."""

    from egoseek.sim.body_sense import BodySense

    def act(obs: dict, state: np.ndarray) -> np.ndarray:
        body = BodySense.of_state(state, blocked=bool(obs.get("blocked")),
                                  action_from_odometry=True, body_radius=body_radius,
                                  sidesteps=sidesteps)  # fmt: skip
        return policy.act(obs, deterministic=deterministic, info={"body": body})

    return act


def imagination_copies(
    policy, deterministic: bool = True, body_radius: float | None = None, sidesteps: bool = True
) -> Callable[[], Policy] | None:
    """For a policy with memory (learning's frontier, noisy, random baselines, a learned policy
    with a map), a factory of copies to imagine with; None for a stateless learned policy (it
    imagines as itself)."""
    from egoseek.learning.policy import LearnedPolicy

    if isinstance(policy, LearnedPolicy) and not policy.needs_state:
        return None
    if hasattr(policy, "fork"):  # a learned policy: the same weights, its own memory
        return lambda: policy_callable(policy.fork(), deterministic, body_radius, sidesteps)
    return lambda: policy_callable(copy.deepcopy(policy), deterministic, body_radius, sidesteps)


def abstract_step(agent, sidesteps: bool = True) -> Step:
    """``sim.agent.AbstractAgent`` as a pure transition ``step(state, action) -> state``.

    The agent is placed at ``state`` without its start check (a character's pose may sit closer
    to furniture than the abstract body's radius); from such a pose a move may go anywhere that
    is no deeper (``_depth_margin``), so the body can plan its way out.
    ``sidesteps=False`` drops the action's sideways part (``dy``): the abstract model then plans
    only what a character that cannot step sideways (fetch's differential drive) can follow.
    """

    def step(state: np.ndarray, action: np.ndarray) -> np.ndarray:
        agent.state = np.asarray(state, np.float64).copy()
        agent.target = agent.state.copy()
        action = np.array(action, np.float64)
        if not sidesteps:
            action[1] = 0.0
        margin = agent.margin
        agent.margin = min(margin, _depth_margin(agent, agent.state))
        try:
            return agent.step(action)[0]
        finally:
            agent.margin = margin

    return step


def _depth_margin(agent, state: np.ndarray) -> float:
    """The collision margin that lets a pose closer to furniture than the plans' clearance move
    anywhere no deeper (a start drawn for a smaller body, a character's sway): with the usual
    margin every move from there is blocked at its first point, and the body is trapped."""
    clearance = float(agent.free_space.clearance(state[None, :2])[0])
    return clearance - agent.config.body_radius - 1e-6


def extrapolate(
    state: np.ndarray, action: np.ndarray, n: int, config: ReplannerConfig
) -> np.ndarray:
    """``[n+1, 6]``: ``state`` moved ``n`` times by ``action`` along a *straight line* (the
    translation stays in the starting body frame) while yaw and head change at the action's
    rates ("a straight line path in the action direction, with respective orientations")."""
    scale = np.asarray(config.action_scale, np.float64)
    delta = np.clip(np.asarray(action, np.float64), -1, 1) * scale
    yaw = state[2]
    c, s = math.cos(yaw), math.sin(yaw)
    step_xy = np.array([c * delta[0] - s * delta[1], s * delta[0] + c * delta[1]])
    k = np.arange(n + 1)[:, None]
    out = np.tile(np.asarray(state, np.float64), (n + 1, 1))
    out[:, :2] += k * step_xy
    out[:, 2] = wrap_angle(yaw + k[:, 0] * delta[2])
    out[:, 4] = np.clip(state[4] + k[:, 0] * delta[3], *config.tilt_limits)
    out[:, 5] = np.clip(state[5] + k[:, 0] * delta[4], *config.pan_limits)
    return out
