"""The paper's search task as a Gymnasium env (section 4.1; docs/contracts.md, Search task).

One episode: a scene, a target placed on a surface, the abstract agent at a random
collision-free start with a random yaw. Each step applies the action, adds the per-step height
noise, renders depth and mask, and scores the reward of equation 2::

    r = 1.0 * r_s + 1.0 * r_d + 1.0 * r_l + 0.1 * r_c
    r_s = 10 on success, r_d = -distance to the target while it is visible (else 0),
    r_l = -0.1, r_c = clip(-0.1 * collisions so far, -3, 0)

"distance" is the horizontal distance from the body's axis to the target (a camera-to-target
distance would keep a tall agent from ever reaching a target in a floor cabinet). Success: that
distance is at most 0.5 m *and* the newest mask has a target pixel (terminated). After
``max_steps`` (100) steps the episode is truncated.
"""

from __future__ import annotations

import dataclasses
import math
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import trimesh

from egoseek.sim.agent import AbstractAgent, AgentConfig
from egoseek.sim.body_sense import BodySense, Odometry, OdometryNoise
from egoseek.sim.mask_features import FEATURE_SIZE, mask_features
from egoseek.sim.observation import ObservationHistory
from egoseek.sim.render import DepthCamera, camera_pose_from_state

REWARD_WEIGHTS = (1.0, 1.0, 1.0, 0.1)  # success, distance, live, collision (paper, eq. 2)
SUCCESS_REWARD = 10.0
LIVE_PENALTY = -0.1
COLLISION_PENALTY = -0.1  # per collision so far
COLLISION_PENALTY_MIN = -3.0
EVAL_HEIGHTS = (0.45, 1.05, 1.65)  # the paper's Table 1
DEFAULT_HEIGHT = 1.65  # used when neither camera_height nor randomize_height is given


def _mask_bounds() -> tuple[np.ndarray, np.ndarray]:
    low = np.zeros(FEATURE_SIZE, np.float32)
    high = np.ones(FEATURE_SIZE, np.float32)
    low[:4] = (-1.0, -1.0, 0.0, -math.pi)
    high[:4] = (1.0, 1.0, math.sqrt(2.0), math.pi)
    return low, high


class SceneSource:
    """Resolves ``SearchEnv(scene=...)`` into a (Scene, DepthCamera) per episode.

    A Scene, a mesh path or one seed is fixed; a sequence of seeds is a pool (``None`` = the
    training seeds 0-999) from which a home is drawn every ``repeat`` episodes: generating one
    takes about 0.2 s, as long as a whole episode of stepping, so a new home per episode would
    halve training throughput. Homes and their cameras are kept in an LRU cache of
    ``cache_size``.
    """

    def __init__(
        self, scene: Any, camera_kwargs: dict, cache_size: int = 16, repeat: int = 10
    ) -> None:
        self.camera_kwargs = camera_kwargs
        self.cache_size = max(1, int(cache_size))
        self.repeat = max(1, int(repeat))
        self._current: Any = None
        self._uses = 0
        self._cache: OrderedDict[Any, tuple[Any, DepthCamera]] = OrderedDict()
        self.pool: list[int] | None = None
        self.fixed: Any = None
        if scene is None:
            from egoseek.sim.home import TRAIN_SEEDS

            self.pool = list(TRAIN_SEEDS)
        elif isinstance(scene, (str, Path)):
            self.fixed = Path(scene)
        elif isinstance(scene, (int, np.integer)):
            self.pool = [int(scene)]
        elif isinstance(scene, Sequence) or isinstance(scene, range):
            self.pool = [int(s) for s in scene]
            if not self.pool:
                raise ValueError("scene: the list of seeds is empty")
        elif hasattr(scene, "mesh") and hasattr(scene, "free_space"):
            self.fixed = scene
        else:
            raise TypeError(
                f"scene must be a Scene, a mesh path, a seed or a list of seeds, got {scene!r}"
            )

    @property
    def single(self) -> bool:
        return self.fixed is not None or len(self.pool) == 1

    def draw(self, rng: np.random.Generator, new_seed: bool = False) -> tuple[Any, DepthCamera]:
        """This episode's scene: a new draw from the pool every ``repeat`` episodes, and
        whenever the env was reseeded (so ``reset(seed=s)`` always gives the same episode)."""
        if self.fixed is not None:
            return self._get("fixed", self._load_fixed)
        if new_seed or self._current is None or self._uses >= self.repeat:
            index = int(rng.integers(len(self.pool))) if len(self.pool) > 1 else 0
            self._current, self._uses = self.pool[index], 0
        self._uses += 1
        seed = self._current
        return self._get(seed, lambda: self._make_home(seed))

    def _get(self, key: Any, build) -> tuple[Any, DepthCamera]:
        if key in self._cache:
            self._cache.move_to_end(key)
            return self._cache[key]
        scene = build()
        entry = (scene, DepthCamera(scene.mesh, **self.camera_kwargs))
        self._cache[key] = entry
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return entry

    def _load_fixed(self) -> Any:
        if isinstance(self.fixed, Path):
            from egoseek.sim.mesh_scene import load_scene

            return load_scene(self.fixed)
        return self.fixed

    @staticmethod
    def _make_home(seed: int) -> Any:
        from egoseek.sim.home import make_home

        return make_home(seed)


def _load_target_mesh(target: str | trimesh.Trimesh) -> tuple[trimesh.Trimesh, str]:
    if isinstance(target, trimesh.Trimesh):
        return target, "custom"
    from egoseek.sim.targets import load_target

    return load_target(target), str(target)


def _target_pose(placed: Any, rng: np.random.Generator) -> np.ndarray:
    """world_from_target for what place_target returns (a point or a 4x4), random yaw about Z."""
    placed = np.asarray(placed, dtype=np.float64)
    if placed.shape == (4, 4):
        return placed
    if placed.shape != (3,):
        raise ValueError(f"place_target returned shape {placed.shape}; expected xyz or 4x4")
    pose = trimesh.transformations.rotation_matrix(rng.uniform(-math.pi, math.pi), [0, 0, 1])
    pose[:3, 3] = placed
    return pose


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The search task's settings, one object (``SearchEnv(config=EnvConfig(...))``).

    SearchEnv also takes them as keyword arguments, which override ``config``'s.

    Fields:
        scene: a Scene, a mesh path, a seed, a list of seeds (a pool drawn per episode), or
            ``None`` for the training pool (seeds 0-999).
        camera_height: a fixed camera height for evaluation (the paper uses 0.45, 1.05, 1.65);
            ``None`` draws it per episode when ``randomize_height``, else 1.65.
        placement: ``"no-cabinets"`` (not inside low cabinets) or ``"everywhere"``.
        image_size: rendered square image side (the paper renders 100 and crops 84 for CURL).
        history: K, the number of depth frames in the observation (newest first).
        randomize_height: draw the height from ``height_range`` per episode.
        height_noise: per-step uniform noise on the camera height, +-metres (0 disables).
        head_enabled: False locks the camera to the body (the section 6.2 ablation).
        seed: seeds the env's generator for the first reset (reset(seed=...) reseeds).
        target: a YCB target name (sim/targets.py) or a trimesh mesh (base at z = 0).
        agent_config: the body and its limits; ``head_enabled`` overrides its field.
        max_steps: episode length cap (T_max = 100).
        success_distance: success radius (m, horizontal, body axis to target).
        height_range: the per-episode height range when randomising.
        scene_cache: how many generated homes to keep.
        scene_repeat: episodes in a row on one home drawn from a pool (a reseeded reset
            always draws anew).
        odometry_noise: the noise of the body's odometry (``sim.body_sense.OdometryNoise``, or
            ``(xy, yaw)``: metres and radians per moving step); none by default.
    """

    scene: Any = None
    camera_height: float | None = None
    placement: str = "no-cabinets"
    image_size: int = 84
    history: int = 5
    randomize_height: bool = True
    height_noise: float = 0.1
    head_enabled: bool = True
    seed: int | None = None
    target: str | trimesh.Trimesh = "mustard_bottle"
    agent_config: AgentConfig | None = None
    max_steps: int = 100
    success_distance: float = 0.5
    height_range: tuple[float, float] = (1.0, 1.8)
    scene_cache: int = 16
    scene_repeat: int = 10
    odometry_noise: OdometryNoise | tuple[float, float] | None = None

    def check(self) -> None:
        """Refuse settings the task cannot run with, naming the setting."""
        if self.placement not in ("no-cabinets", "everywhere"):
            raise ValueError(
                f"unknown placement {self.placement!r}: use 'no-cabinets' or 'everywhere'"
            )
        if self.history < 1 or self.image_size < 5 or self.max_steps < 1:
            raise ValueError("history >= 1, image_size >= 5 and max_steps >= 1 are required")
        h = self.camera_height
        if h is not None and not 0.05 < h < 3.0:
            raise ValueError(f"camera_height {h} m is not a camera height (0.05-3 m)")


class SearchEnv(gym.Env):
    """Find the target with egocentric depth + mask (paper section 4.1).

    Settings: :class:`EnvConfig` (``config``), or its fields as keyword arguments.

    ``info["body"]`` is what a searcher may know of its body (``BodySense``: odometry from the
    episode's start, nominal camera height); ``info["state"]``, the exact pose, is the
    simulator's, for scoring and for privileged teachers.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: EnvConfig | None = None, **settings: Any) -> None:
        c = dataclasses.replace(config or EnvConfig(), **settings)
        c.check()
        self.placement = c.placement
        self.image_size, self.history = int(c.image_size), int(c.history)
        self.camera_height = c.camera_height
        self.randomize_height, self.height_noise = bool(c.randomize_height), float(c.height_noise)
        self.height_range = tuple(float(h) for h in c.height_range)
        self.max_steps, self.success_distance = int(c.max_steps), float(c.success_distance)
        agent = c.agent_config or AgentConfig()
        if agent.head_enabled != c.head_enabled:
            agent = dataclasses.replace(agent, head_enabled=c.head_enabled)
        self.agent_config = agent
        self.target_mesh, self.target_name = _load_target_mesh(c.target)
        camera_kwargs = {"width": c.image_size, "height": c.image_size}
        self.scenes = SceneSource(c.scene, camera_kwargs, c.scene_cache, c.scene_repeat)
        odometry_noise = c.odometry_noise
        if odometry_noise is not None and not isinstance(odometry_noise, OdometryNoise):
            odometry_noise = OdometryNoise(*odometry_noise)
        self.odometry = Odometry(odometry_noise)

        size = self.image_size
        mask_low, mask_high = _mask_bounds()
        head_low = np.array([agent.tilt_limits[0], agent.pan_limits[0]], np.float32)
        head_high = np.array([agent.tilt_limits[1], agent.pan_limits[1]], np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "depth": gym.spaces.Box(0.0, 1.0, (self.history, size, size), np.float32),
                "mask": gym.spaces.Box(mask_low, mask_high, dtype=np.float32),
                "head": gym.spaces.Box(head_low, head_high, dtype=np.float32),
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)

        self.scene = None
        self.camera: DepthCamera | None = None
        self.agent: AbstractAgent | None = None
        self.target = np.zeros(3)
        self._first_seed = c.seed
        self._geodesic = None
        self._history: ObservationHistory | None = None
        self._visible = False
        self._base_height = DEFAULT_HEIGHT
        self._steps = 0
        self._shortest = float("nan")
        self._success = False

    # ------------------------------------------------------------------ gymnasium API

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options`` may fix parts of it (evaluation, tests, the node):
        ``{"target": [x, y, z]}`` (the target's base), ``{"start": [x, y, yaw]}``,
        ``{"height": h}``; the rest is drawn from the env's generator as usual."""
        if seed is None and self._first_seed is not None:
            seed, self._first_seed = self._first_seed, None
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        self.scene, self.camera = self.scenes.draw(rng, new_seed=seed is not None)
        self.agent = AbstractAgent(self.scene.free_space, self.agent_config)
        self._place_target(rng, options.get("target"))
        height = options.get("height")
        self._base_height = float(height) if height is not None else self._draw_height(rng)
        start = self._draw_start(rng, options.get("start"))
        self.agent.reset(start)
        self.odometry.reset(start[:3], self._odometry_rng(seed))
        clearance = self.agent.config.body_radius + self.agent.margin
        self._geodesic = self.scene.free_space.geodesic_field(self.target[:2], clearance)
        self._shortest = float(self._geodesic(start[:2])[0])
        self._steps = 0
        depth, mask = self._observe_state()
        features = self._update_mask(mask)
        self._history = ObservationHistory.start(
            depth, features, self.agent.state[4:6], self.history
        )
        self._success = False
        return self._observation(), self._info()

    def step(self, action):
        if self.agent is None:
            raise RuntimeError("call reset() before step()")
        self.agent.step(action)
        self.odometry.update(self.agent.state[:3])
        self._steps += 1
        depth, mask = self._observe_state()
        self._history.push(depth, self._update_mask(mask), self.agent.state[4:6])
        distance = self.distance_to_target()
        self._success = self._visible and distance <= self.success_distance
        reward = self.reward(self._success, distance, self._visible, self.agent.collisions)
        terminated = self._success
        truncated = not terminated and self._steps >= self.max_steps
        return self._observation(), reward, terminated, truncated, self._info()

    # ------------------------------------------------------------------ the task's parts

    @staticmethod
    def reward(success: bool, distance: float, visible: bool, collisions: int) -> float:
        """Equation 2 with the paper's weights [1.0, 1.0, 1.0, 0.1]."""
        w_s, w_d, w_l, w_c = REWARD_WEIGHTS
        r_s = SUCCESS_REWARD if success else 0.0
        r_d = -distance if visible else 0.0
        r_c = max(COLLISION_PENALTY * collisions, COLLISION_PENALTY_MIN)
        return w_s * r_s + w_d * r_d + w_l * LIVE_PENALTY + w_c * r_c

    @property
    def shortest_path(self) -> float:
        """Geodesic length (m) from this episode's start to the target (for SPL)."""
        return self._shortest

    def distance_to_target(self) -> float:
        """Horizontal distance (m) from the body's axis to the target's position."""
        return float(math.hypot(*(self.target[:2] - self.agent.state[:2])))

    def render_state(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Depth ``[S, S]`` and mask ``[S, S]`` at an abstract state, in this episode's scene."""
        if self.camera is None:
            raise RuntimeError("call reset() before render_state()")
        return self.camera.render(camera_pose_from_state(state))

    def _place_target(self, rng: np.random.Generator, position: Any = None) -> None:
        if position is None:
            from egoseek.sim.targets import place_target

            placed = place_target(self.scene, rng, self.placement, target=self.target_mesh)
        else:
            placed = np.asarray(position, dtype=np.float64)
            if placed.shape != (3,) or not np.all(np.isfinite(placed)):
                raise ValueError(f"options['target'] must be a finite [x, y, z], got {position!r}")
        pose = _target_pose(placed, rng)
        self.camera.set_target(self.target_mesh, pose)
        self.target = pose[:3, 3].copy()

    def _odometry_rng(self, seed: int | None) -> np.random.Generator | None:
        """The noise's own generator, so that noise never changes the episode's other draws:
        from the reset seed, or (an unseeded reset with noise) one draw of the env's."""
        if seed is not None:
            return np.random.default_rng([int(seed), 0x0D0])
        if self.odometry.noise.enabled:
            return np.random.default_rng(int(self.np_random.integers(2**63)))
        return None

    def _draw_height(self, rng: np.random.Generator) -> float:
        if self.camera_height is not None:
            return float(self.camera_height)
        if self.randomize_height:
            return float(rng.uniform(*self.height_range))
        return DEFAULT_HEIGHT

    def _draw_start(self, rng: np.random.Generator, given: Any = None, tries: int = 50):
        """A collision-free start in the main free region, not already within success range,
        with a random yaw; or ``given`` ``[x, y, yaw]`` (checked by the agent's reset)."""
        tilt, pan = self.agent.clamp_head(0.0, 0.0)
        if given is not None:
            x, y, yaw = (float(v) for v in given)
            return np.array([x, y, yaw, self._base_height, tilt, pan])
        clearance = self.agent.config.body_radius + self.agent.margin
        xy = self.scene.free_space.sample_free(rng, clearance, tries)
        far = np.hypot(*(xy - self.target[:2]).T) > self.success_distance
        xy = xy[int(np.argmax(far))]  # the first far one (or the first at all, if none is far)
        yaw = rng.uniform(-math.pi, math.pi)
        return np.array([xy[0], xy[1], yaw, self._base_height, tilt, pan])

    def _observe_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Apply the per-step height noise, then render the agent's camera."""
        height = self._base_height
        if self.height_noise > 0:
            height += float(self.np_random.uniform(-self.height_noise, self.height_noise))
        self.agent.state[3] = height
        return self.camera.render(camera_pose_from_state(self.agent.state))

    def _update_mask(self, mask: np.ndarray) -> np.ndarray:
        """The newest mask's features (and whether they show the target)."""
        features = mask_features(mask)
        self._visible = bool(features[4:].any())
        return features

    def _observation(self) -> dict[str, np.ndarray]:
        return self._history.observation()

    def _info(self) -> dict[str, Any]:
        state = self.agent.state
        return {
            "state": state.copy(),
            "target": self.target.copy(),
            "target_name": self.target_name,
            "geodesic_distance": self._geodesic.at(state[0], state[1]),
            "shortest_path": self._shortest,
            "distance": self.distance_to_target(),
            "path_length": self.agent.path_length,
            "collisions": self.agent.collisions,
            "success": self._success,
            "visible": self._visible,
            "steps": self._steps,
            "scene": self.scene.name,
            "height": self._base_height,
            "body": BodySense.of_state(
                np.r_[self.odometry.pose, self._base_height],
                sidesteps=self.agent_config.max_step[1] > 0,
            ),  # fmt: skip
        }
