"""The motion and replanner nodes' logic, kept out of ``nodes/`` so the nodes stay thin.

- :class:`MotionServer` (the motion node): serves ``motion/generate`` with a real generator and
  keeps the chunk it made; a ``plan`` message then plays its first ``execute_steps`` poses out
  as ``body/pose`` + ``character/pose``, one per tick. A plan nobody asked ``motion/generate``
  for (a replayed log, another planner) is generated on the spot.
- :class:`GeneratorClient`: a :class:`MotionGenerator` whose work happens in the motion node,
  so the replanner node runs the very same :class:`~egoseek.motion.replanner.Replanner`.
- :class:`ReplannerLoop` (the replanner node): episodes (``episode/reset`` on the camera node),
  one Algorithm 1 cycle per plan, the plan and the head commands out at ``rate`` steps/s.

The ``plan`` a cycle publishes is the abstract plan with its first ``k + 1`` rows replaced by the
regenerated states (where the body really went and the head the policy chose), and
``execute_steps = k``: rows ``1..k`` are what the motion node plays out.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from egoseek.messages import (
    ActReply,
    ActRequest,
    BodyPose,
    CharacterPose,
    EpisodeStatus,
    GenerateReply,
    GenerateRequest,
    HeadCommand,
    Plan,
)

from .base import MotionChunk, MotionGenerator, check_plan, plan_radius
from .replanner import Replanner, ReplannerConfig


def nominal(name: str) -> tuple[float, float, bool, float]:
    """``(body radius, camera height, holonomic, plan margin)`` of a generator, without
    loading weights."""
    if name == "fetch":
        from .fetch import FetchConfig, FetchGenerator

        c = FetchConfig()
        return c.body_radius, c.camera_height, FetchGenerator.holonomic, 0.0
    if name == "biped":
        from .biped import BipedGenerator

        g = BipedGenerator()
        return g.body_radius, g.camera_height, g.holonomic, g.plan_margin
    if name == "pfnn":
        from .pfnn import STANDING_CAMERA_HEIGHT, PFNNConfig, PFNNGenerator

        c = PFNNConfig()
        return c.body_radius, STANDING_CAMERA_HEIGHT, PFNNGenerator.holonomic, c.sway
    raise ValueError(f"unknown motion generator {name!r}")


def scene_clearance(scene_seed: int, scene_path: str = "") -> Callable[[np.ndarray], np.ndarray]:
    """The clearance (``xy[N, 2] -> [N]`` m) of the camera node's scene, rebuilt from the same
    params: the motion node's pfnn keeps its footprint out of furniture with it, as the
    replanner's generator does in one process."""
    from egoseek.sim import load_scene, make_home

    scene = load_scene(scene_path) if scene_path else make_home(int(scene_seed))
    return scene.free_space.clearance


class GeneratorClient(MotionGenerator):
    """The motion node's generator, called over ``motion/generate``.

    ``reset`` is deferred: the next ``generate`` asks the server to restart at the reset state.
    Heads come from the plan (the replanner overwrites them with the policy's anyway).
    """

    def __init__(self, name: str, call: Callable[[GenerateRequest], GenerateReply]):
        self.name = name
        self.body_radius, self.camera_height, self.holonomic, self.plan_margin = nominal(name)
        self._call = call
        self._reset_at: np.ndarray | None = None
        self._root = np.zeros(4)

    @property
    def root(self) -> np.ndarray:
        return self._root.copy()

    def reset(self, state: np.ndarray) -> None:
        self._reset_at = np.asarray(state, np.float64).copy()
        self._root = np.r_[self._reset_at[:3], self.camera_height]

    def generate(self, states: np.ndarray, M: int, dense: bool = False) -> MotionChunk:
        states = check_plan(states, M).copy()
        reset = self._reset_at is not None
        if reset:
            states[0] = self._reset_at
        reply = self._call(GenerateRequest(states=states, M=int(M), reset=reset))
        self._reset_at = None
        roots = np.asarray(reply.roots, np.float64)
        if roots.shape != (M, 4):
            raise ValueError(f"motion/generate replied roots of shape {roots.shape}, not ({M}, 4)")
        self._root = roots[-1].copy()
        head = states[1 : M + 1, 4:6].copy()
        return MotionChunk(roots, np.asarray(reply.joints), np.asarray(reply.contacts), head)


class MotionServer:
    """The motion node: ``motion/generate`` and the play-out of plans (module docstring)."""

    def __init__(self, generator: MotionGenerator):
        self.generator = generator
        self.pending: MotionChunk | None = None
        self.queue: deque[tuple[np.ndarray, np.ndarray, np.ndarray, int, int]] = deque()
        self.started = False

    def on_generate(self, req: GenerateRequest) -> GenerateReply:
        """``motion/generate``: follow ``req.states``, keep the chunk for the coming plan."""
        states = check_plan(req.states, int(req.M))
        if req.reset or not self.started:
            self.generator.reset(states[0])
            self.started = True
        chunk = self.generator.generate(states, int(req.M))
        self.pending = chunk
        return GenerateReply(
            roots=chunk.roots,
            joints=np.asarray(chunk.joints, np.float32),
            contacts=np.asarray(chunk.contacts, np.float32),
            joint_names=list(self.generator.joint_names),
        )

    def on_plan(self, msg: Plan) -> None:
        """Queue the plan's executed poses (rows 1..execute_steps)."""
        k = int(msg.execute_steps)
        states = check_plan(msg.states, k)
        chunk = self.pending
        if chunk is None or len(chunk) < k:  # nobody asked: generate it here
            if not self.started or msg.step == 0:
                self.generator.reset(states[0])
                self.started = True
            chunk = self.generator.generate(states, k)
        self.pending = None
        if self.queue and self.queue[-1][3] != msg.episode:
            self.queue.clear()  # poses of an episode that has ended
        for i in range(k):
            self.queue.append(
                (states[i + 1], chunk.joints[i], chunk.contacts[i], msg.episode, msg.step + i + 1)
            )

    def next_pose(self, stamp: float) -> tuple[BodyPose, CharacterPose] | None:
        """The next queued pose as messages, or None when nothing is queued."""
        if not self.queue:
            return None
        state, joints, contacts, episode, step = self.queue.popleft()
        x, y, yaw, height, tilt, pan = (float(v) for v in state)
        body = BodyPose(stamp, x, y, yaw, height, episode=episode, step=step)
        g = self.generator
        character = CharacterPose(
            stamp, g.name, np.asarray(joints, np.float32), list(g.joint_names),
            np.asarray(g.parents, np.int32), np.array([x, y, yaw, height]), pan, tilt,
            np.asarray(contacts, np.float32), episode, step,
        )  # fmt: skip
        return body, character


@dataclass
class EpisodeOutcome:
    episode: int
    state: str
    steps: int
    attempts: int
    penetrations: int


class ReplannerLoop:
    """Episodes of Algorithm 1 in the graph; call :meth:`tick` often (a node timer).

    Args:
        replanner: built on service-backed callables and a :class:`GeneratorClient`.
        reset_episode: asks the camera node for a new episode; returns its start state row.
        publish_plan, publish_head: where the plan and the head commands go.
        episodes: how many episodes to run (0 = forever); then ``on_finished()`` is called.
        rate: executed steps per second (0 = as fast as the services answer).
        max_steps: safety stop for an episode whose status never says it ended.
        warmup: seconds to wait before the first episode, so that the hub has passed the
            subscriptions to this node's publisher (a ZeroMQ publisher drops what it sends
            before it knows of any subscriber: the first plans would be lost).
    """

    def __init__(
        self,
        replanner: Replanner,
        reset_episode: Callable[[], tuple[int, np.ndarray]],
        publish_plan: Callable[[Plan], None],
        publish_head: Callable[[HeadCommand], None],
        on_finished: Callable[[], None],
        episodes: int = 0,
        rate: float = 10.0,
        max_steps: int = 100,
        clock: Callable[[], float] = time.monotonic,
        log=None,
        warmup: float = 1.0,
    ):
        self.replanner = replanner
        self.reset_episode, self.publish_plan, self.publish_head = (
            reset_episode,
            publish_plan,
            publish_head,
        )
        self.on_finished = on_finished
        self.episodes, self.rate, self.max_steps = episodes, rate, max_steps
        self.clock, self.log = clock, log
        self.episode = -1  # the camera node's episode number
        self.running = False
        self.step = 0
        self.plan_id = 0
        self.heads: deque[np.ndarray] = deque()
        self.next_due = 0.0
        self.outcomes: list[EpisodeOutcome] = []
        self.not_before = self.clock() + warmup

    def on_status(self, msg: EpisodeStatus) -> None:
        """The camera node says how the episode goes; end it on success or timeout."""
        if self.running and msg.episode == self.episode and msg.state != "running":
            self._end(msg.state)

    def tick(self) -> None:
        """Start an episode, pace out head commands, or run the next cycle."""
        if self.heads:  # also after an episode ended: the motion node plays the same steps
            now = self.clock()
            if now >= self.next_due:
                self._send_head(self.heads.popleft())
                self.next_due = now + (1.0 / self.rate if self.rate > 0 else 0.0)
            return
        if not self.running:
            if self.episodes and len(self.outcomes) >= self.episodes:
                return
            if self.clock() < self.not_before:
                return
            self._start()  # only once the last episode's poses have been played out
            return
        if self.step >= self.max_steps:
            self._end("timeout")
            return
        self._cycle()

    def _start(self) -> None:
        self.episode, start = self.reset_episode()
        state = np.asarray(start, np.float64).copy()
        state[4:6] = 0.0
        self.replanner.reset(state)
        self.running, self.step = True, 0
        self._send_head(state)
        if self.log:
            self.log.info("episode %d: start at %s", self.episode, np.round(state[:3], 2))

    def _cycle(self) -> None:
        try:
            cycle = self.replanner.cycle()
        except Exception:  # a service failed mid-cycle: re-synchronise the character, then retry
            self.replanner.generator.reset(self.replanner.state)
            raise
        k = cycle.executed
        states = np.array(cycle.plan, np.float64)
        if len(states) < k + 1:  # a hold longer than the plan cannot happen, but be safe
            states = np.vstack([states, np.repeat(states[-1:], k + 1 - len(states), axis=0)])
        states[: k + 1] = cycle.states
        self.plan_id += 1
        self.publish_plan(
            Plan(self.clock(), states, np.asarray(cycle.actions, np.float32), self.plan_id, k,
                 self.episode, self.step)
        )  # fmt: skip
        self.heads.extend(cycle.states[1:])
        self.step += k

    def _send_head(self, state: np.ndarray) -> None:
        self.publish_head(HeadCommand(self.clock(), float(state[5]), float(state[4])))

    def _end(self, state: str) -> None:
        r = self.replanner
        outcome = EpisodeOutcome(self.episode, state, self.step, r.attempts, r.penetrations)
        self.outcomes.append(outcome)
        self.running = False
        if self.log:
            self.log.info(
                "episode %d: %s after %d steps, %d plans, %d penetrations cut",
                outcome.episode, state, outcome.steps, outcome.attempts, outcome.penetrations,
            )  # fmt: skip
        if self.episodes and len(self.outcomes) >= self.episodes:
            self.on_finished()


class PolicyClient:
    """The policy node's ``policy/act`` as the replanner's policy: ``policy(obs, state)``.

    It tells the node which episode an observation belongs to (the node keeps one memory per
    episode), so the replanner sets :attr:`episode` at each reset; :meth:`imagination` is a
    rollout's policy, acting on a copy of that memory (``ActRequest.imagine``).
    """

    def __init__(self, call: Callable[[ActRequest], ActReply], body_radius: float,
                 sidesteps: bool = True) -> None:  # fmt: skip
        self.call = call
        self.body_radius = body_radius
        self.sidesteps = sidesteps
        self.episode = 0

    def __call__(self, obs: dict, state: np.ndarray) -> np.ndarray:
        return self.act(obs, state)

    def act(self, obs: dict, state: np.ndarray, imagine: str = "") -> np.ndarray:
        """The node's action for ``obs`` at ``state``; ``imagine`` is "", "start" or "continue"."""
        tilt, pan = (float(v) for v in obs["head"])
        req = ActRequest(depth=obs["depth"], mask_features=obs["mask"], tilt=tilt, pan=pan,
                         state=np.asarray(state, np.float64), episode=self.episode,
                         imagine=imagine, blocked=bool(obs.get("blocked", False)),
                         body_radius=self.body_radius, sidesteps=self.sidesteps)  # fmt: skip
        return np.asarray(self.call(req).action, np.float64)

    def imagination(self) -> Callable[[dict, np.ndarray], np.ndarray]:
        """A fresh rollout's policy: its first call starts an imagined copy, later ones go on."""
        calls = iter(["start"])
        return lambda obs, state: self.act(obs, state, next(calls, "continue"))


def build_replanner(
    node,
    character: str,
    scene: int | str,
    config: ReplannerConfig,
    sidesteps: str = "auto",
    timeout: float = 5.0,
) -> tuple[Replanner, Callable[[], tuple[int, np.ndarray]]]:
    """The replanner node's :class:`Replanner` on service clients of ``node``, and the
    episode-reset call. ``character``: the motion node's; ``scene``: the camera node's home seed
    or mesh path (the abstract model collides with it); ``sidesteps``: whether plans may step
    sideways, ``auto`` (if the character can), ``yes`` or ``no``; ``timeout``: seconds per
    service call."""
    from egoseek.messages import Empty, RenderReply, RenderRequest
    from egoseek.sim import AbstractAgent, AgentConfig, load_scene, make_home
    from egoseek.sim.mask_features import mask_features

    from .replanner import abstract_step

    render_client = node.client("camera/render", RenderRequest, RenderReply)
    act_client = node.client("policy/act", ActRequest, ActReply)
    generate_client = node.client("motion/generate", GenerateRequest, GenerateReply)
    reset_client = node.client("episode/reset", Empty, BodyPose)

    def render(state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        reply = render_client.call(RenderRequest(*(float(v) for v in state)), timeout=timeout)
        return np.asarray(reply.depth), np.asarray(reply.mask)

    generator = GeneratorClient(
        character, lambda req: generate_client.call(req, timeout=max(timeout, 10.0))
    )
    world = load_scene(scene) if isinstance(scene, str) else make_home(int(scene))
    radius = plan_radius(generator)  # plans, path hints: fit it
    sideways = {"auto": generator.holonomic, "yes": True, "no": False}.get(sidesteps)
    if sideways is None:
        raise ValueError(f"sidesteps must be auto, yes or no; got {sidesteps!r}")
    policy = PolicyClient(lambda req: act_client.call(req, timeout=timeout), radius, sideways)

    def reset_episode() -> tuple[int, np.ndarray]:
        pose = reset_client.call(Empty(), timeout=max(timeout, 30.0))
        policy.episode = int(pose.episode)
        return pose.episode, np.array([pose.x, pose.y, pose.yaw, pose.height, 0.0, 0.0])

    agent = AbstractAgent(world.free_space, AgentConfig(body_radius=radius))
    replanner = Replanner(
        render, policy, abstract_step(agent, sideways), generator, config,
        clearance=world.free_space.clearance, features=mask_features, imagination=policy.imagination,
    )  # fmt: skip
    return replanner, reset_episode
