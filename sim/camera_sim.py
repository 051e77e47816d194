"""The camera node's library: one scene, one episode, frames from the body pose and the head.

:class:`CameraSim` keeps what the camera node needs between messages: the latest body pose (from
the motion generator) and the latest *measured* head angles (from the head driver, simulated or
servo), renders the frame they give, and keeps the episode's book: steps, collisions, path
length, distance to the target and success (the paper's check: within ``success_distance`` of
the target, horizontally, with target pixels in the frame). Episodes are set up by
:class:`egoseek.sim.task.SearchEnv` (the same target placement and random start as training),
with the height randomisation off: the body pose carries the camera height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from egoseek.sim.agent import AgentConfig
from egoseek.sim.dimensions import BODY_RADIUS
from egoseek.sim.render import camera_pose_from_state
from egoseek.sim.task import SearchEnv


@dataclass
class Frame:
    """A rendered frame and the state it was rendered from."""

    depth: np.ndarray
    mask: np.ndarray
    camera_pose: np.ndarray
    state: np.ndarray


def finite(*values: float) -> bool:
    """All values are finite real numbers (bad messages carry NaN or inf)."""
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


class CameraSim:
    """Scene + episode for the camera node.

    Args:
        scene: what SearchEnv accepts (a seed, a mesh path, a Scene).
        target: the target's YCB name (or a trimesh mesh, base at z = 0).
        placement: ``no-cabinets`` or ``everywhere``.
        image_size: rendered image side.
        max_steps: steps after which the episode times out (0 = never).
        success_distance: success radius (m).
        seed: the first episode's seed; each reset without one continues the generator.
        body_radius: the body's radius for collision counting and collision-free starts (m).

    The settings are keyword-only: eight of them by position were easy to give in the wrong order.
    """

    def __init__(
        self,
        *,
        scene: Any = 0,
        target: Any = "mustard_bottle",
        placement: str = "no-cabinets",
        image_size: int = 84,
        max_steps: int = 100,
        success_distance: float = 0.5,
        seed: int | None = 0,
        body_radius: float = BODY_RADIUS,
    ) -> None:
        self.env = SearchEnv(
            scene=scene,
            placement=placement,
            image_size=image_size,
            randomize_height=False,
            height_noise=0.0,
            target=target,
            max_steps=max(max_steps, 1),
            success_distance=success_distance,
            agent_config=AgentConfig(body_radius=body_radius),
        )
        self.max_steps = int(max_steps)
        self.success_distance = float(success_distance)
        self._next_seed = seed
        self.episode = 0
        self.reset()
        # how to build the scene again (EpisodeStatus.scene_seed / scene_path)
        self.scene_path = str(Path(scene).resolve()) if isinstance(scene, (str, Path)) else ""
        seed_ = None if self.scene_path else getattr(self.env.scene, "seed", None)
        self.scene_seed = -1 if seed_ is None else int(seed_)

    # ------------------------------------------------------------------ episode

    def reset(self, seed: int | None = None, options: dict | None = None) -> np.ndarray:
        """A new episode: new target placement and start; returns the start state row.

        ``options`` as SearchEnv.reset's (``target``, ``start``, ``height``) fix parts of it.
        """
        seed = self._next_seed if seed is None else seed
        self._next_seed = None
        _, info = self.env.reset(seed=seed, options=options)
        self.episode += 1
        self.start = info["state"].copy()
        self.body = self.start.copy()  # x, y, yaw, height, tilt, pan
        self.steps = 0
        self.claimed = False  # has a client started this episode (start_episode or a pose)?
        self.collisions = 0
        self.path_length = 0.0
        self.outcome = "running"
        self.visible = False
        return self.start.copy()

    def start_episode(self) -> np.ndarray:
        """What the node's ``episode/reset`` does: the first call claims the episode prepared at
        start-up (so ``seed`` names the first episode a client runs: the target and start of
        ``SearchEnv(scene, camera_height=h).reset(seed=seed)``); every later call, or one after body poses arrived,
        starts a new episode. Returns the start state row."""
        if not self.claimed:
            self.claimed = True
            return self.start.copy()
        self.reset()
        self.claimed = True
        return self.start.copy()

    @property
    def done(self) -> bool:
        return self.outcome != "running"

    def set_body(
        self, x: float, y: float, yaw: float, height: float, step: int = 0, episode: int = 0
    ) -> bool:
        """A new body pose. ``step > 0`` is taken as the step count, else poses are counted.

        A pose whose body cylinder overlaps an obstacle counts one collision. A pose of another
        episode (``episode > 0`` and not the current one) is ignored and False returned: the
        motion generator may still be playing out the last plan of an episode that has ended.
        Raises ValueError for non-finite values or a height outside 0.05-3 m.
        """
        if episode > 0 and episode != self.episode:
            return False
        if not finite(x, y, yaw, height):
            raise ValueError(f"body pose must be finite, got x={x} y={y} yaw={yaw} height={height}")
        if not 0.05 <= height <= 3.0:
            raise ValueError(f"camera height {height} m is outside 0.05-3 m")
        self.claimed = True
        if self.done:
            self.body[:4] = (x, y, yaw, height)  # keep rendering where the body is
            return True
        self.path_length += math.hypot(x - self.body[0], y - self.body[1])
        self.body[:4] = (x, y, yaw, height)
        self.steps = int(step) if step > 0 else self.steps + 1
        if not self.env.agent.is_free(self.body[:2])[0]:
            self.collisions += 1
        if self.max_steps and self.steps >= self.max_steps:
            self.outcome = "timeout"
        return True

    def set_head(self, tilt: float, pan: float) -> None:
        """The measured head angles (rad); raises ValueError when not finite."""
        if not finite(tilt, pan):
            raise ValueError(f"head angles must be finite, got tilt={tilt} pan={pan}")
        self.body[4], self.body[5] = tilt, pan

    # ------------------------------------------------------------------ frames

    def render(self) -> Frame:
        """The frame at the current body pose and head angles; updates visibility and success."""
        frame = self.render_state(self.body)
        self.visible = bool(frame.mask.any())
        if not self.done and self.visible and self.distance() <= self.success_distance:
            self.outcome = "success"
        return frame

    def render_state(self, state: np.ndarray) -> Frame:
        """A frame at any abstract state (the replanner's ``camera/render``); no book-keeping."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (6,) or not np.all(np.isfinite(state)):
            raise ValueError(
                f"state must be 6 finite numbers [x, y, yaw, height, tilt, pan]: {state}"
            )
        pose = camera_pose_from_state(state)
        depth, mask = self.env.camera.render(pose)
        return Frame(depth, mask, pose, state.copy())

    # ------------------------------------------------------------------ status

    def distance(self) -> float:
        """Horizontal distance (m) from the body's axis to the target."""
        return float(math.hypot(*(self.env.target[:2] - self.body[:2])))

    def status(self) -> dict[str, Any]:
        """The fields of an ``egoseek/EpisodeStatus`` (without the stamp)."""
        return {
            "episode": self.episode,
            "step": self.steps,
            "state": self.outcome,
            "success": self.outcome == "success",
            "collisions": self.collisions,
            "distance_to_target": self.distance(),
            "path_length": self.path_length,
            "shortest_path": float(self.env.shortest_path),
            "target": self.env.target.copy(),
            "target_name": self.env.target_name,
            "scene": self.env.scene.name,
            "scene_seed": self.scene_seed,
            "scene_path": self.scene_path,
        }
