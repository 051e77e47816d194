"""The policy as the graph sees it: observations from messages, actions back (nodes/policy.py).

``PolicyServer`` answers ``policy/act`` requests (an ActRequest is a whole observation) and, in
streaming mode, builds the observation itself: it keeps the last K depth frames of
``camera/depth`` (restarting the history, filled with the first frame as SearchEnv does, when the
frame's episode changes), computes the mask features of the newest mask with the simulator's
``mask_features``, and takes the head angles from the latest ``head/state`` (or, before one
arrives, from the angles the frame was rendered at).

A policy with memory (``needs_state``: a map built from its own frames and odometry) gets its
odometry from the body's executed motion: when streaming, the latest ``body/pose`` (BodyPose,
what the motion generator or a robot's wheel odometry publishes; a body that never published
one, a fixed pan-tilt rig, has not moved, at ``camera_height``), never the camera's true pose;
when served, ``ActRequest.state`` (the replanner's states along the executed motion);
requests of one ``episode`` share a memory, and imagined requests (``imagine``) act on a copy of
it (``LearnedPolicy.fork``) so that the replanner's rollouts never enter it.
"""

from __future__ import annotations

import numpy as np

from egoseek.messages import Action, ActReply, ActRequest, BodyPose, DepthImage, HeadState
from egoseek.sim.body_sense import BodySense
from egoseek.sim.observation import ObservationHistory


class PolicyServer:
    """Wraps a policy (``load_policy``) for the policy node."""

    def __init__(self, policy, history: int = 5, deterministic: bool = True,
                 camera_height: float = 1.65):  # fmt: skip
        if getattr(policy, "name", "").startswith("frontier"):
            raise ValueError(
                "the frontier baseline keeps no fork of its map for imagined requests and cannot serve the graph; "
                "use a trained policy (search, the shipped one, or a policy.pt), random or noisy"
            )
        self.policy = policy
        self.history = int(history)
        self.deterministic = bool(deterministic)
        self.observations: ObservationHistory | None = None  # the streamed frames' history
        self.episode: int | None = None
        self.head: tuple[float, float] | None = None  # (tilt, pan) from head/state
        self.body: BodyPose | None = None  # the latest body/pose: the body's odometry
        self.pending: DepthImage | None = None  # a frame waiting for its body/pose
        self.camera_height = float(camera_height)
        BodySense.of_state(np.r_[np.zeros(3), self.camera_height])  # checks the height
        self.needs_state = bool(getattr(policy, "needs_state", False))
        self.served_episode: int | None = None  # the episode of policy/act's memory
        self.imagined = None  # the fork imagined requests act on

    def act_request(self, req: ActRequest) -> ActReply:
        """``policy/act``: the action for the observation in the request."""
        depth = np.asarray(req.depth, np.float32)
        mask = np.asarray(req.mask_features, np.float32)
        if depth.ndim != 3 or depth.shape[0] != self.history or depth.shape[1] != depth.shape[2]:
            raise ValueError(f"ActRequest.depth must be [{self.history}, S, S], got {depth.shape}")
        if mask.shape != (29,):
            raise ValueError(f"ActRequest.mask_features must have 29 values, got {mask.shape}")
        obs = {"depth": depth, "mask": mask, "head": np.array([req.tilt, req.pan], np.float32)}
        state = np.asarray(req.state, np.float64)
        if state.size == 0 and self.needs_state:
            raise ValueError(
                "this policy keeps a map and needs odometry: set ActRequest.state to "
                "[x, y, yaw, height, tilt, pan] of the newest frame"
            )
        if state.size and (state.shape != (6,) or not np.isfinite(state).all()):
            raise ValueError(f"ActRequest.state must be 6 finite numbers, got {state.tolist()}")
        if req.imagine not in ("", "start", "continue"):
            raise ValueError(
                f"ActRequest.imagine must be '', 'start' or 'continue', got {req.imagine!r}"
            )
        # the graph's body is a character or a robot, not the abstract agent (LearnedPolicy.prepare)
        info = None
        if state.size:
            body = BodySense.of_state(state, blocked=bool(req.blocked), action_from_odometry=True,
                                      body_radius=req.body_radius or None,
                                      sidesteps=req.sidesteps)  # fmt: skip
            info = {"body": body}
        policy = self._served_policy(int(req.episode), req.imagine)
        return ActReply(action=self._act(obs, bool(req.deterministic), info, policy))

    def _served_policy(self, episode: int, imagine: str):
        """The policy (or the imagined fork of it) that answers this request."""
        if not self.needs_state:
            return self.policy
        if episode != self.served_episode:
            self.policy.reset()
            self.served_episode, self.imagined = episode, None
        if imagine == "start" or (imagine == "continue" and self.imagined is None):
            self.imagined = self.policy.fork()
        if imagine:
            return self.imagined
        self.imagined = None
        return self.policy

    def on_head(self, msg: HeadState) -> None:
        if not msg.stale and np.isfinite([msg.tilt, msg.pan]).all():
            self.head = (float(msg.tilt), float(msg.pan))

    def on_body(self, msg: BodyPose) -> list[Action]:
        """``body/pose``: the body's executed motion (odometry) for the next frames; the action
        for a frame that was waiting for this pose, if one was."""
        values = [msg.x, msg.y, msg.yaw, msg.height]
        if not np.isfinite(values).all() or not 0.0 < msg.height < 3.0:
            raise ValueError(f"BodyPose must be finite with a height of 0-3 m, got {values}")
        self.body = msg
        if self.pending is not None and not self._pose_behind(self.pending):
            frame, self.pending = self.pending, None
            return [self._act_on_frame(frame)]
        return []

    def odometry(self, msg: DepthImage) -> np.ndarray:
        """The state ``[x, y, yaw, height, tilt, pan]`` frame ``msg`` was seen from, by the
        body's odometry (the latest ``body/pose`` of the frame's episode)."""
        body = self.body
        if body is not None and body.episode == msg.episode:
            pose = [body.x, body.y, body.yaw, body.height]
        else:
            pose = [0.0, 0.0, 0.0, self.camera_height]
        return np.array([*pose, msg.tilt, msg.pan], np.float64)

    def _pose_behind(self, frame: DepthImage) -> bool:
        """The body publishes its poses and this frame's (its episode and step) has not come
        yet: the frame and its pose travel on two sockets, and either may arrive first."""
        body = self.body
        if not self.needs_state or body is None:
            return False  # a body that never moved (a fixed rig): nothing to wait for
        return (body.episode, body.step) < (frame.episode, frame.step)

    def on_depth(self, msg: DepthImage) -> list[Action]:
        """``camera/depth`` -> the actions for the observations that are complete: this
        frame's, unless it waits for its ``body/pose`` (then it comes from ``on_body``), after
        a frame that waited in vain (acted on with the pose known)."""
        depth = np.asarray(msg.depth, np.float32)
        if depth.ndim != 2 or depth.shape[0] != depth.shape[1]:
            raise ValueError(f"DepthImage.depth must be square [S, S], got {depth.shape}")
        if np.asarray(msg.mask).shape != depth.shape:
            raise ValueError(f"DepthImage.mask {np.asarray(msg.mask).shape} != depth {depth.shape}")
        actions = []
        if self.pending is not None:  # its pose never came: act with what is known
            frame, self.pending = self.pending, None
            actions.append(self._act_on_frame(frame))
        if self._pose_behind(msg):
            self.pending = msg
        else:
            actions.append(self._act_on_frame(msg))
        return actions

    def _act_on_frame(self, msg: DepthImage) -> Action:
        from egoseek.sim.mask_features import mask_features

        depth = np.asarray(msg.depth, np.float32)
        features = mask_features(np.asarray(msg.mask))
        head = self.head if self.head is not None else (msg.tilt, msg.pan)
        history = self.observations
        if (
            history is None
            or msg.episode != self.episode
            or history.frames.shape[1:] != depth.shape
        ):
            self.observations = ObservationHistory.start(depth, features, head, self.history)
            self.episode = msg.episode
            self.policy.reset()
        else:
            history.push(depth, features, head)
        obs = self.observations.observation()
        info = None
        if self.needs_state:  # odometry: where the body's own motion says it is
            state = self.odometry(msg)
            info = {"body": BodySense.of_state(state, action_from_odometry=True)}
        action = self._act(obs, self.deterministic, info)
        return Action(stamp=msg.stamp, values=action, episode=msg.episode, step=msg.step)

    def _act(self, obs: dict, deterministic: bool, info: dict | None = None, policy=None):
        policy = self.policy if policy is None else policy
        action = np.asarray(policy.act(obs, deterministic=deterministic, info=info), np.float32)
        return np.clip(action, -1.0, 1.0)
