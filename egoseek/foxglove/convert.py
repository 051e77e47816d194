"""egoseek messages -> Foxglove's well-known schemas (the foxglove-sdk's protobuf messages).

One :class:`Converter` serves the log export, the live bridge and the log player alike. It is
fed the graph's messages one at a time, in time order, and returns the Foxglove messages each
one makes (:class:`Output`: a Foxglove topic, a ``foxglove.messages`` object, a log time). It
keeps the little state the conversions need: the camera's height for the head's transform, and
whether a body pose has been seen. Foxglove topics start with ``/``; the raw egoseek topics
they come from have none (``CHANNELS`` lists them, docs/foxglove.md explains each).

Frames: ``world`` (Z up, floor at 0) -> ``body`` (``body/pose``: x, y, yaw) -> ``head`` (at the
camera's height, turned by ``head/state``'s pan about +Z and tilted up by its tilt, +X looking
forward as in docs/contracts.md) -> ``camera`` (the optical frame of the images: +Z forward,
+X right, +Y down). Time stamps are the messages' own: each Foxglove message's ``timestamp``
is its source message's ``stamp``; its log time is when the source was recorded (the raw log's
log time) or received (the live bridge), as MCAP means it.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np
from foxglove import messages as fm

from egoseek.logs.writer import stamp_to_ns
from egoseek.messages import (
    BodyPose,
    CharacterPose,
    DepthImage,
    EpisodeStatus,
    HeadState,
    Log,
    Message,
    Plan,
)
from egoseek.sim.dimensions import BODY_RADIUS

MAX_DEPTH_M = 5.0  # DepthImage.depth is z-depth / 5 m (docs/contracts.md, sim/render.py)
FOV_DEG = 90.0  # the camera's horizontal field of view
FRUSTUM_M = 0.6  # how far the drawn frustum reaches
OPTICAL = (-0.5, 0.5, -0.5, 0.5)  # head (x fwd, y left, z up) -> camera (z fwd, x right, y down)

# egoseek topic -> the message type the conversions expect on it
SOURCES: dict[str, type] = {
    "camera/depth": DepthImage,
    "body/pose": BodyPose,
    "head/state": HeadState,
    "character/pose": CharacterPose,
    "plan": Plan,
    "episode/status": EpisodeStatus,
    "rosout": Log,
}

# Foxglove topic -> (its foxglove.messages class, the egoseek topics it is made from)
CHANNELS: dict[str, tuple[type, tuple[str, ...]]] = {
    "/camera/depth": (fm.RawImage, ("camera/depth",)),
    "/camera/mask": (fm.RawImage, ("camera/depth",)),
    "/camera/calibration": (fm.CameraCalibration, ("camera/depth",)),
    "/tf": (fm.FrameTransforms, ("body/pose", "head/state")),
    "/scene/home": (fm.SceneUpdate, ("episode/status",)),
    "/scene/body": (fm.SceneUpdate, ("body/pose",)),
    "/scene/character": (fm.SceneUpdate, ("character/pose",)),
    "/scene/frustum": (fm.SceneUpdate, ("camera/depth",)),
    "/scene/plan": (fm.SceneUpdate, ("plan",)),
    "/scene/target": (fm.SceneUpdate, ("episode/status",)),
    "/head/joints": (fm.JointStates, ("head/state",)),
    "/episode/progress": (fm.JointStates, ("episode/status",)),
    "/rosout": (fm.Log, ("rosout",)),
}
PROGRESS = ("distance_to_target", "success", "step", "path_length", "collisions", "episode")

_BLUE = fm.Color(r=0.2, g=0.45, b=0.95, a=0.45)
_SKELETON = fm.Color(r=0.15, g=0.3, b=0.85, a=1.0)
_GAZE = fm.Color(r=1.0, g=0.55, b=0.1, a=1.0)
_PLAN = fm.Color(r=0.3, g=0.8, b=0.35, a=1.0)
_EXECUTED = fm.Color(r=0.05, g=0.45, b=0.15, a=1.0)
_TARGET = {
    "success": fm.Color(r=0.1, g=0.8, b=0.2, a=1.0),
    "running": fm.Color(r=0.9, g=0.1, b=0.1, a=1.0),
}
_ENDED = fm.Color(r=0.5, g=0.5, b=0.5, a=1.0)
_LEVELS = ((50, fm.LogLevel.Fatal), (40, fm.LogLevel.Error), (30, fm.LogLevel.Warning),
           (20, fm.LogLevel.Info), (10, fm.LogLevel.Debug))  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Output:
    """One Foxglove message to log: ``topic`` (a key of CHANNELS), the message, its log time."""

    topic: str
    message: Any
    log_time_ns: int


def always(_topic: str) -> bool:
    return True


class Converter:
    """Turns egoseek messages into Foxglove messages; see the module docstring.

    ``convert(topic, msg, log_time_ns, wanted)`` returns the outputs of ``msg`` whose Foxglove
    topic ``wanted(topic)`` accepts (the live bridge skips channels nobody watches); the state is
    updated either way. A message it cannot draw (NaN in a plan, a skeleton whose parents do
    not match its joints) raises ValueError naming the field.
    """

    def __init__(self) -> None:
        self.height: float | None = None  # the camera's height above the floor
        self.have_body = False  # a body/pose arrived: it, not the camera frames, places the body
        self._handlers: dict[str, Callable[..., list[Output]]] = {
            "camera/depth": self._depth,
            "body/pose": self._body,
            "head/state": self._head,
            "character/pose": self._character,
            "plan": self._plan,
            "episode/status": self._status,
            "rosout": self._log,
        }

    def convert(
        self,
        topic: str,
        msg: Message,
        log_time_ns: int,
        wanted: Callable[[str], bool] = always,
    ) -> list[Output]:
        """The Foxglove messages ``msg`` on ``topic`` makes ([] for a topic with no conversion)."""
        handler = self._handlers.get(topic)
        if handler is None or type(msg) is not SOURCES[topic]:
            return []
        return handler(msg, wanted, log_time_ns)

    # -- camera ---------------------------------------------------------------------------------

    def _depth(self, msg: DepthImage, wanted, ns: int) -> list[Output]:
        depth, mask = msg.depth, msg.mask
        if depth.ndim != 2 or mask.shape != depth.shape:
            raise ValueError(f"mask {mask.shape} and depth {depth.shape} differ in size")
        pose = np.asarray(msg.camera_pose, dtype=np.float64)
        _check_finite("camera_pose", pose)
        t = _timestamp(msg.stamp)
        h, w = depth.shape
        out = []
        if wanted("/camera/depth"):
            metres = (depth * np.float32(MAX_DEPTH_M)).astype("<f4", copy=False)
            out.append(Output("/camera/depth", _image(t, metres, "32FC1", 4), ns))
        if wanted("/camera/mask"):
            mono = np.where(mask > 0, 255, 0).astype(np.uint8)
            out.append(Output("/camera/mask", _image(t, mono, "mono8", 1), ns))
        if wanted("/camera/calibration"):
            out.append(Output("/camera/calibration", _calibration(t, w, h), ns))
        if wanted("/scene/frustum"):
            out.append(Output("/scene/frustum", _frustum(t, w, h), ns))
        if not self.have_body:  # no body/pose (the rig's head + camera): place the body from here
            self.height = float(pose[2, 3])
            if wanted("/tf"):
                yaw = math.atan2(pose[1, 0], pose[0, 0]) - msg.pan
                body = _transform(t, "world", "body", (pose[0, 3], pose[1, 3], 0.0), _quat_z(yaw))
                head = _head_transforms(t, self.height, msg.pan, msg.tilt)
                out.append(Output("/tf", fm.FrameTransforms(transforms=[body, *head]), ns))
        return out

    # -- body and head --------------------------------------------------------------------------

    def _body(self, msg: BodyPose, wanted, ns: int) -> list[Output]:
        _check_finite("x, y, yaw, height", np.array([msg.x, msg.y, msg.yaw, msg.height]))
        self.have_body, self.height = True, float(msg.height)
        t = _timestamp(msg.stamp)
        out = []
        if wanted("/tf"):
            tf = _transform(t, "world", "body", (msg.x, msg.y, 0.0), _quat_z(msg.yaw))
            out.append(Output("/tf", fm.FrameTransforms(transforms=[tf]), ns))
        if wanted("/scene/body"):
            out.append(Output("/scene/body", _body_entity(t, msg.height), ns))
        return out

    def _head(self, msg: HeadState, wanted, ns: int) -> list[Output]:
        _check_finite("pan, tilt", np.array([msg.pan, msg.tilt]))
        t = _timestamp(msg.stamp)
        out = []
        if wanted("/tf") and self.height is not None:  # the height comes with the body's pose
            tfs = _head_transforms(t, self.height, msg.pan, msg.tilt)
            out.append(Output("/tf", fm.FrameTransforms(transforms=tfs), ns))
        if wanted("/head/joints"):
            joints = [
                fm.JointState(name="pan", position=msg.pan, velocity=msg.pan_velocity),
                fm.JointState(name="tilt", position=msg.tilt, velocity=msg.tilt_velocity),
            ]
            out.append(Output("/head/joints", fm.JointStates(timestamp=t, joints=joints), ns))
        return out

    def _character(self, msg: CharacterPose, wanted, ns: int) -> list[Output]:
        if not wanted("/scene/character"):
            return []
        joints, parents = np.asarray(msg.joints, np.float64), np.asarray(msg.parents)
        if len(parents) != len(joints):
            raise ValueError(f"{len(joints)} joints but {len(parents)} parents")
        _check_finite("joints", joints)
        bones = [(int(p), j) for j, p in enumerate(parents) if 0 <= p < len(joints)]
        t = _timestamp(msg.stamp)
        line = fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineList, thickness=0.04, color=_SKELETON,
            points=_points(joints), indices=[i for bone in bones for i in bone],
        )  # fmt: skip
        return [Output("/scene/character", _update(t, "world", "character", lines=[line]), ns)]

    # -- the plan, the episode, the logs --------------------------------------------------------

    def _plan(self, msg: Plan, wanted, ns: int) -> list[Output]:
        if not wanted("/scene/plan"):
            return []
        states = np.asarray(msg.states, np.float64)
        _check_finite("states", states)
        ground = np.column_stack([states[:, 0], states[:, 1], np.full(len(states), 0.03)])
        done = ground[: max(1, min(msg.execute_steps, len(states) - 1)) + 1]
        strip = fm.LinePrimitiveLineType.LineStrip
        lines = [
            fm.LinePrimitive(type=strip, thickness=0.04, color=_PLAN, points=_points(ground)),
            fm.LinePrimitive(type=strip, thickness=0.07, color=_EXECUTED, points=_points(done)),
        ]
        t = _timestamp(msg.stamp)
        return [Output("/scene/plan", _update(t, "world", "plan", lines=lines), ns)]

    def _status(self, msg: EpisodeStatus, wanted, ns: int) -> list[Output]:
        t = _timestamp(msg.stamp)
        out = []
        target = np.asarray(msg.target, np.float64)
        if wanted("/scene/target") and np.all(np.isfinite(target)):
            out.append(Output("/scene/target", _target_entity(t, msg, target), ns))
        if wanted("/episode/progress"):
            values = (msg.distance_to_target, float(msg.success), msg.step, msg.path_length,
                      msg.collisions, msg.episode)  # fmt: skip
            joints = [
                fm.JointState(name=n, position=float(v))
                for n, v in zip(PROGRESS, values, strict=True)
            ]
            out.append(Output("/episode/progress", fm.JointStates(timestamp=t, joints=joints), ns))
        return out

    def _log(self, msg: Log, wanted, ns: int) -> list[Output]:
        if not wanted("/rosout"):
            return []
        level = next((lv for at, lv in _LEVELS if msg.level >= at), fm.LogLevel.Unknown)
        t = _timestamp(msg.stamp)
        log = fm.Log(timestamp=t, level=level, message=msg.message, name=msg.node or msg.name,
                     file=msg.file, line=max(0, msg.line))  # fmt: skip
        return [Output("/rosout", log, ns)]


# -- the scene ----------------------------------------------------------------------------------


def scene_output(mesh: Any, log_time_ns: int, name: str = "home") -> Output:
    """The home as one ``/scene/home`` SceneUpdate: every triangle of ``mesh`` (a trimesh) in
    the ``world`` frame, shaded by its normal (Foxglove draws triangle lists unlit)."""
    triangles = np.asarray(mesh.triangles, np.float64)  # [F, 3, 3]
    normals = np.asarray(mesh.face_normals, np.float64)
    light = np.array([0.35, 0.55, 0.75]) / np.linalg.norm([0.35, 0.55, 0.75])
    shade = 0.55 + 0.45 * np.abs(normals @ light)
    up = normals[:, 2] > 0.9  # floors and table tops a warmer grey than walls
    rgb = np.where(up[:, None], [0.86, 0.82, 0.74], [0.78, 0.8, 0.84]) * shade[:, None]
    colors = [fm.Color(r=r, g=g, b=b, a=1.0) for r, g, b in np.repeat(rgb, 3, axis=0)]
    mesh_primitive = fm.TriangleListPrimitive(
        points=_points(triangles.reshape(-1, 3)), colors=colors
    )
    t = _timestamp(log_time_ns / 1e9)
    entity = fm.SceneEntity(
        timestamp=t, frame_id="world", id="home", triangles=[mesh_primitive],
        metadata=[fm.KeyValuePair(key="scene", value=name)],
    )  # fmt: skip
    return Output("/scene/home", fm.SceneUpdate(entities=[entity]), log_time_ns)


_HOME_NAME = re.compile(r"^home-(\d+)$")


def scene_source(status: EpisodeStatus) -> tuple[str, Any] | None:
    """How to build a status's scene again: ``("path", file)`` or ``("seed", n)``; None when it
    does not say (a log from before the status carried it names the home ``home-N``)."""
    if status.scene_path:
        return "path", status.scene_path
    if status.scene_seed >= 0:
        return "seed", status.scene_seed
    match = _HOME_NAME.match(status.scene or "")
    return ("seed", int(match.group(1))) if match else None


def load_scene_mesh(source: tuple[str, Any]) -> Any:
    """The trimesh of ``scene_source``'s answer (raises ValueError/FileNotFoundError)."""
    from egoseek.sim import load_scene, make_home

    kind, value = source
    return (load_scene(value) if kind == "path" else make_home(int(value))).mesh


# -- helpers --------------------------------------------------------------------------------------


def _timestamp(stamp: float) -> Any:
    ns = stamp_to_ns(stamp)
    return fm.Timestamp(ns // 10**9, ns % 10**9)


def _check_finite(field: str, values: np.ndarray) -> None:
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{field} is not finite (NaN or inf)")


def _points(xyz: np.ndarray) -> list:
    return [fm.Point3(x=x, y=y, z=z) for x, y, z in np.asarray(xyz, np.float64).tolist()]


def _quat_z(angle: float) -> tuple[float, float, float, float]:
    return 0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)


def _quat_mul(a: tuple, b: tuple) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)  # fmt: skip


def head_rotation(pan: float, tilt: float) -> tuple[float, float, float, float]:
    """body -> head: turned by ``pan`` about +Z, then pitched up by ``tilt`` (Rz(pan) Ry(-tilt))."""
    return _quat_mul(_quat_z(pan), (0.0, math.sin(-tilt / 2), 0.0, math.cos(-tilt / 2)))


def _transform(t, parent: str, child: str, xyz, q) -> Any:
    return fm.FrameTransform(
        timestamp=t, parent_frame_id=parent, child_frame_id=child,
        translation=fm.Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
        rotation=fm.Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]),
    )  # fmt: skip


def _head_transforms(t, height: float, pan: float, tilt: float) -> list:
    return [
        _transform(t, "body", "head", (0.0, 0.0, height), head_rotation(pan, tilt)),
        _transform(t, "head", "camera", (0.0, 0.0, 0.0), OPTICAL),
    ]


def _image(t, pixels: np.ndarray, encoding: str, size: int) -> Any:
    h, w = pixels.shape
    return fm.RawImage(timestamp=t, frame_id="camera", width=w, height=h, encoding=encoding,
                       step=w * size, data=pixels.tobytes())  # fmt: skip


def focal_px(width: int) -> float:
    return (width / 2.0) / math.tan(math.radians(FOV_DEG) / 2.0)


def _calibration(t, w: int, h: int) -> Any:
    f, cx, cy = focal_px(w), (w - 1) / 2.0, (h - 1) / 2.0
    return fm.CameraCalibration(
        timestamp=t, frame_id="camera", width=w, height=h, distortion_model="plumb_bob",
        D=[0.0] * 5, K=[f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[f, 0.0, cx, 0.0, 0.0, f, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    )  # fmt: skip


def _update(t, frame: str, entity_id: str, frame_locked: bool = False, **primitives) -> Any:
    entity = fm.SceneEntity(timestamp=t, frame_id=frame, id=entity_id, frame_locked=frame_locked,
                            **primitives)  # fmt: skip
    return fm.SceneUpdate(entities=[entity])


def _frustum(t, w: int, h: int) -> Any:
    """The camera's field of view to FRUSTUM_M, in the optical frame (frame-locked)."""
    d = FRUSTUM_M
    x, y = d * (w / 2.0) / focal_px(w), d * (h / 2.0) / focal_px(w)
    corners = np.array([[-x, -y, d], [x, -y, d], [x, y, d], [-x, y, d]])
    points = np.vstack([[0.0, 0.0, 0.0], corners])
    indices = [0, 1, 0, 2, 0, 3, 0, 4, 1, 2, 2, 3, 3, 4, 4, 1]
    line = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, thickness=0.02, color=_GAZE,
                            points=_points(points), indices=indices)  # fmt: skip
    return _update(t, "camera", "frustum", frame_locked=True, lines=[line])


def _body_entity(t, height: float) -> Any:
    """The abstract body: a cylinder up to the camera, an arrow for its heading (frame-locked)."""
    cylinder = fm.CylinderPrimitive(
        pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=height / 2),
                     orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
        size=fm.Vector3(x=2 * BODY_RADIUS, y=2 * BODY_RADIUS, z=height),
        bottom_scale=1.0, top_scale=1.0, color=_BLUE,
    )  # fmt: skip
    arrow = fm.ArrowPrimitive(
        pose=fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.05),
                     orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
        shaft_length=0.45, shaft_diameter=0.05, head_length=0.15, head_diameter=0.12, color=_BLUE,
    )  # fmt: skip
    return _update(t, "body", "body", frame_locked=True, cylinders=[cylinder], arrows=[arrow])


def _target_entity(t, msg: EpisodeStatus, target: np.ndarray) -> Any:
    color = _TARGET.get(msg.state, _ENDED) if not msg.success else _TARGET["success"]
    x, y, z = (float(v) for v in target)
    at = fm.Pose(position=fm.Vector3(x=x, y=y, z=z + 0.1),
                 orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0))  # fmt: skip
    ball = fm.SpherePrimitive(pose=at, size=fm.Vector3(x=0.15, y=0.15, z=0.15), color=color)
    pin = fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineList, thickness=0.02, color=color,
                           points=_points([[x, y, 0.0], [x, y, z + 0.1]]))  # fmt: skip
    label = fm.TextPrimitive(
        pose=fm.Pose(position=fm.Vector3(x=x, y=y, z=z + 0.35),
                     orientation=fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
        billboard=True, font_size=14.0, scale_invariant=True, color=color,
        text=f"{msg.target_name or 'target'}: episode {msg.episode} {msg.state}",
    )  # fmt: skip
    return _update(t, "world", "target", spheres=[ball], lines=[pin], texts=[label])
