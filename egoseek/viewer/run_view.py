"""A search run as the viewer sees it: messages in, frames and a summary picture out.

- :class:`RunView` keeps the latest character pose, plan, depth frame and episode status, and
  every episode's path; :meth:`RunView.render` draws the current frame with a
  :class:`~egoseek.viewer.frames.FrameRenderer`. The viewer node feeds it live messages; a log
  feeds it recorded ones (:func:`render_log`), so a live run and a replayed log look the same.
- :func:`write_summary` draws the home from above with each episode's path, start and target.

Messages are read by their fields (``egoseek/CharacterPose``, ``Plan``, ``DepthImage``,
``BodyPose``, ``EpisodeStatus``, see messages/pipeline.py); a malformed one raises ValueError
naming the field, and the view keeps what it had.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .frames import FrameRenderer, ViewConfig
from .video import VideoWriter


@dataclass
class EpisodeTrack:
    """One episode for the summary: where the body went, the target, how it ended."""

    episode: int
    steps_xy: list[tuple[int, float, float]] = field(default_factory=list)  # (step, x, y)
    target: np.ndarray | None = None  # xyz
    state: str = "running"  # running | success | timeout | stopped
    steps: int = 0
    path_length: float = 0.0
    shortest_path: float = float("nan")
    distance_to_target: float = float("nan")

    @property
    def path(self) -> np.ndarray:
        """Body xy ``[N, 2]`` up to the step the episode ended at."""
        done = self.state != "running"
        xy = [(x, y) for step, x, y in self.steps_xy if not done or step <= self.steps]
        return np.asarray(xy, np.float64).reshape(-1, 2)


class RunView:
    """The pipeline's state for pictures, from its messages (see the module docstring)."""

    def __init__(self) -> None:
        self.pose = None  # CharacterPose
        self.plan = None  # Plan
        self.depth = None  # DepthImage
        self.tracks: dict[int, EpisodeTrack] = {}
        self.changed = False  # something new since the last render
        self.finished = 0  # episodes whose verdict is in
        self.track_updates = 0  # counts changes to the tracks (what the summary draws)

    def track(self, episode: int) -> EpisodeTrack:
        return self.tracks.setdefault(int(episode), EpisodeTrack(int(episode)))

    def handlers(self) -> dict[str, Callable]:
        """Topic -> the method that takes its messages (what the viewer subscribes to)."""
        return {
            "character/pose": self.on_pose, "body/pose": self.on_body, "plan": self.on_plan,
            "camera/depth": self.on_depth, "episode/status": self.on_status,
        }  # fmt: skip

    # -- messages ---------------------------------------------------------------------------

    def on_pose(self, msg) -> None:
        """``character/pose``: the skeleton to draw."""
        joints = _array(msg.joints, "character/pose joints", (None, 3))
        if len(np.asarray(msg.parents)) != len(joints):
            raise ValueError(
                f"character/pose has {len(joints)} joints but {len(msg.parents)} parents"
            )
        if self._finished(msg.episode, msg.step):
            return  # a pose played out after the camera ended the episode
        self.pose, self.changed = msg, True

    def on_body(self, msg) -> None:
        """``body/pose``: one step of the episode's path."""
        if not all(math.isfinite(v) for v in (msg.x, msg.y)):
            raise ValueError(f"body/pose x, y must be finite, got {msg.x}, {msg.y}")
        if not self._finished(msg.episode, msg.step):
            self.track(msg.episode).steps_xy.append((int(msg.step), float(msg.x), float(msg.y)))
            self.track_updates += 1

    def on_plan(self, msg) -> None:
        """``plan``: the abstract states the character follows."""
        states = _array(msg.states, "plan states", (None, 6))
        if len(states) < 1 or not np.isfinite(states).all():
            raise ValueError("plan states must be a non-empty finite [N, 6] array")
        self.plan, self.changed = msg, True

    def on_depth(self, msg) -> None:
        """``camera/depth``: the first-person frame and the camera pose (the gaze)."""
        depth = _array(msg.depth, "camera/depth depth", (None, None))
        if np.asarray(msg.mask).shape != depth.shape:
            raise ValueError(
                f"camera/depth mask {np.asarray(msg.mask).shape} != depth {depth.shape}"
            )
        _array(msg.camera_pose, "camera/depth camera_pose", (4, 4))
        self.depth, self.changed = msg, True

    def on_status(self, msg) -> None:
        """``episode/status``: the target, and how the episode goes."""
        t = self.track(msg.episode)
        if t.state != "running":
            return  # the verdict is in; later statuses of the episode change nothing
        target = np.asarray(msg.target, np.float64)
        t.target = target if target.shape == (3,) and np.isfinite(target).all() else None
        t.state, t.steps = str(msg.state), int(msg.step)
        t.path_length, t.shortest_path = float(msg.path_length), float(msg.shortest_path)
        t.distance_to_target = float(msg.distance_to_target)
        self.finished += t.state != "running"
        self.changed = True
        self.track_updates += 1

    def _finished(self, episode: int, step: int) -> bool:
        t = self.tracks.get(int(episode))
        return t is not None and t.state != "running" and step > t.steps

    # -- pictures ---------------------------------------------------------------------------

    def episode(self) -> int | None:
        """The episode on screen: the newest of the depth frame's and the pose's."""
        seen = [m.episode for m in (self.depth, self.pose) if m is not None]
        return max(seen) if seen else None

    def render(self, renderer: FrameRenderer) -> np.ndarray:
        """The current frame (only what belongs to the episode on screen is drawn)."""
        episode = self.episode()

        def current(msg):
            return msg if msg is not None and msg.episode == episode else None

        pose, plan, depth = current(self.pose), current(self.plan), current(self.depth)
        track = self.tracks.get(episode) if episode is not None else None
        self.changed = False
        return renderer.render(
            pose=pose,
            plan=None if plan is None else np.asarray(plan.states),
            depth=None if depth is None else np.asarray(depth.depth),
            mask=None if depth is None else np.asarray(depth.mask),
            target=None if track is None else track.target,
            camera_pose=None if depth is None else np.asarray(depth.camera_pose),
            trail=None if track is None else track.path,
            executed=0 if plan is None else int(plan.execute_steps),
            caption=self.caption(pose, track),
        )

    def caption(self, pose, track: EpisodeTrack | None) -> str:
        """``episode 2   step 14   running   3.1 m to the target   biped``."""
        if track is None:
            return "waiting for the first episode"
        step = max(track.steps, pose.step if pose is not None else 0)
        words = [f"episode {track.episode}", f"step {step}", track.state]
        if math.isfinite(track.distance_to_target):
            words.append(f"{track.distance_to_target:.1f} m to the target")
        if pose is not None:
            words.append(str(pose.character))
        return "   ".join(words)


def _array(value, what: str, shape: tuple) -> np.ndarray:
    """``value`` as an array of ``shape`` (None = any size), or a ValueError naming ``what``."""
    a = np.asarray(value)
    if a.ndim != len(shape) or any(
        s is not None and s != n for s, n in zip(shape, a.shape, strict=False)
    ):
        want = "x".join("N" if s is None else str(s) for s in shape)
        raise ValueError(f"{what} must have shape [{want}], got {list(a.shape)}")
    return a


VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi")


def check_output(path, suffixes: tuple[str, ...], what: str) -> None:
    """Refuse, with the fix, an output path that could not be written at the end of a run."""
    if not path:
        return
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ValueError(f"{what} {str(path)!r} must end in {' or '.join(suffixes)}")
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"{what} {str(path)!r}: cannot create its folder ({exc})") from None
    if not os.access(folder, os.W_OK) or path.is_dir():
        raise ValueError(f"{what} {str(path)!r} cannot be written: check the folder's permissions")


class LiveOutput:
    """The viewer node's files: frames into the video at its timer, the summary rewritten
    whenever an episode ends (so a launch that stops right after the last one loses nothing),
    and both finished by :meth:`close`.

    Args:
        view: the :class:`RunView` the node's subscriptions feed.
        scene: the run's scene.
        video: the mp4 (None: no video; then nothing is rendered).
        summary: the PNG (None: no summary).
    """

    def __init__(self, view: RunView, scene, video=None, summary=None, fps: float = 5.0,
                 config: ViewConfig | None = None):  # fmt: skip
        check_output(video, VIDEO_SUFFIXES, "video")
        check_output(summary, (".png",), "summary")
        self.view, self.scene, self.summary = view, scene, summary
        if summary:  # import matplotlib now, not at shutdown while the launcher waits
            import matplotlib

            matplotlib.use("Agg")
            import matplotlib.pyplot  # noqa: F401
        self.renderer = FrameRenderer(scene, config) if video else None
        self.writer = VideoWriter(video, fps) if video else None
        self._summarised = (0, -1)  # (view.finished, view.track_updates) at the last summary

    def tick(self) -> None:
        """Render a frame if something changed; rewrite the summary if an episode ended."""
        if self.writer is not None and self.view.changed:
            self.writer.append(self.view.render(self.renderer))
        if self.summary and self.view.finished > self._summarised[0]:
            self.write_summary()

    def write_summary(self) -> None:
        self._summarised = (self.view.finished, self.view.track_updates)
        write_summary(self.scene, self.view.tracks.values(), self.summary)

    def close(self) -> None:
        """Close the video, its last frame the last state (a short run on a busy machine may
        end before the timer's first frame); write the summary once more if the tracks
        changed since."""
        if self.writer is not None:
            if self.view.changed:
                self.writer.append(self.view.render(self.renderer))
            self.writer.close()
            self.renderer.close()
        if self.summary and self.view.track_updates != self._summarised[1]:
            self.write_summary()


# ---------------------------------------------------------------------------- from a log


def render_log(
    log_path: str | Path,
    scene,
    video: str | Path | None = None,
    summary: str | Path | None = None,
    fps: float = 10.0,
    config: ViewConfig | None = None,
    progress: Callable[[int], None] | None = None,
) -> dict:
    """A recorded run's video (one frame per ``camera/depth`` frame, i.e. per step) and
    summary. Returns ``{"frames": N, "episodes": [EpisodeTrack, ...]}``.

    Args:
        log_path: the MCAP log (``egoseek record``, or the launch file's ``record:=``).
        scene: the run's :class:`egoseek.sim.Scene` (``make_home(scene_seed)``).
        video, summary: the mp4 and PNG to write (None: skip).
        progress: called with the number of frames written so far.
    """
    from egoseek.logs import LogReader

    view = RunView()
    handlers = view.handlers()
    renderer = FrameRenderer(scene, config) if video else None
    writer = VideoWriter(video, fps) if video else None
    try:
        for record in LogReader(log_path).messages():
            if record.topic not in handlers or not record.playable:
                continue
            handlers[record.topic](record.decode())
            if writer is not None and record.topic == "camera/depth":
                writer.append(view.render(renderer))
                if progress is not None:
                    progress(writer.frames)
    finally:
        if writer is not None:
            writer.close()
        if renderer is not None:
            renderer.close()
    tracks = list(view.tracks.values())
    if summary:
        write_summary(scene, tracks, summary)
    return {"frames": writer.frames if writer else 0, "episodes": tracks}


# ---------------------------------------------------------------------------- the summary

OUTCOME_MARKERS = {"success": "*", "timeout": "x", "stopped": "s", "running": "."}


def write_summary(
    scene, tracks: Iterable[EpisodeTrack], path: str | Path, title: str = "", dpi: int = 110
) -> None:
    """The home from above (rooms, obstacles) with each episode's path, start and target.

    Args:
        scene: a :class:`egoseek.sim.Scene` (its rooms and ``free_space`` are drawn).
        tracks: the episodes (:class:`EpisodeTrack`), each in its own colour.
        path: the PNG to write.
        title: the picture's title (default: the scene and how many targets were found).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tracks = sorted(tracks, key=lambda t: t.episode)
    (x0, y0), (x1, y1) = np.asarray(scene.mesh.bounds)[:, :2]
    size = (min(13.0, 0.75 * (x1 - x0) + 4.5), min(10.0, 0.75 * (y1 - y0) + 1.0))
    fig, ax = plt.subplots(figsize=size)
    _draw_home(ax, scene)
    colours = plt.cm.tab10.colors
    for n, track in enumerate(tracks):
        c = colours[n % len(colours)]
        xy = track.path
        label = f"episode {track.episode}: {track.state} after {track.steps} steps"
        if math.isfinite(track.shortest_path) and track.shortest_path > 0:
            label += f"\n  walked {track.path_length:.1f} m, shortest {track.shortest_path:.1f} m"
        ax.plot([], [], "-", color=c, lw=2.5, label=label)
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], "-", color=c, lw=2.5, zorder=5, solid_capstyle="round")
            ax.plot(*xy[0], "o", color=c, ms=10, mec="white", mew=1.5, zorder=6)
            marker = OUTCOME_MARKERS.get(track.state, ".")
            ax.plot(*xy[-1], marker, color=c, ms=11, mew=3, zorder=6)
        if track.target is not None:
            ax.plot(*track.target[:2], "*", color=c, ms=22, mec="k", mew=1.0, zorder=7)
    found = sum(t.state == "success" for t in tracks)
    name = getattr(scene, "name", "scene")
    ax.set_title(
        title or f"{name}: target found in {found} of {len(tracks)} episodes\n"
        "o start    * target    x time out", fontsize=10,
    )  # fmt: skip
    if tracks:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=9, frameon=False)
    ax.set_xlim(x0 - 0.2, x1 + 0.2)
    ax.set_ylim(y0 - 0.2, y1 + 0.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def _draw_home(ax, scene) -> None:
    """Rooms in pale colours with their names, obstacle footprints in grey."""
    room_colours = ("#e7eef9", "#f9eee2", "#e6f4e6", "#f5e8f2", "#f3f3e0")
    for k, room in enumerate(getattr(scene, "rooms", None) or []):
        for g in getattr(room.polygon, "geoms", [room.polygon]):
            ax.fill(*g.exterior.xy, color=room_colours[k % len(room_colours)], zorder=0)
        centre = room.polygon.representative_point()
        ax.text(centre.x, centre.y, room.name, ha="center", va="center", fontsize=11,
                color="#888", zorder=1)  # fmt: skip
    fs = getattr(scene, "free_space", None)
    if fs is not None:
        h, w = fs.occupied.shape
        x0, y0 = np.asarray(fs.origin, np.float64) - fs.resolution / 2
        extent = (x0, x0 + w * fs.resolution, y0, y0 + h * fs.resolution)
        occupied = np.ma.masked_where(~fs.occupied, np.ones(fs.occupied.shape))
        ax.imshow(occupied, origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.7,
                  zorder=2, interpolation="nearest")  # fmt: skip


# ---------------------------------------------------------------------------- what it costs


def bench_frames(scene_seed: int = 0, frames: int = 30) -> dict:
    """Time the viewer's work on a home: set-up, and one frame (render + read-back + panels).

    ``python -c "from egoseek.viewer.run_view import bench_frames; print(bench_frames())"``
    """
    import time

    from egoseek.motion import make_generator
    from egoseek.sim import camera_pose_from_state, make_home

    from .frames import Skeleton

    scene = make_home(scene_seed)
    started = time.perf_counter()
    renderer = FrameRenderer(scene)
    setup_s = time.perf_counter() - started
    xy = scene.free_space.sample_free(np.random.default_rng(0), 0.3, 1)[0]
    mg = make_generator("biped")
    state = np.array([xy[0], xy[1], 0.0, mg.camera_height, 0.0, 0.0])
    mg.reset(state)
    pose = Skeleton(mg.generate(np.repeat(state[None], 4, 0), 1).joints[0], np.asarray(mg.parents))
    plan = state + np.outer(np.arange(11), [0.15, 0, 0, 0, 0, 0])
    depth = np.random.default_rng(0).random((84, 84), np.float32)
    mask = (depth > 0.95).astype(np.uint8)
    times = []
    for i in range(frames + 1):
        camera_pose = camera_pose_from_state(state + [0, 0, 0, 0, 0, 0.05 * i])
        t = time.perf_counter()
        renderer.render(pose, plan, depth, mask, np.r_[xy + 1.0, 0.4], camera_pose, plan[:3, :2],
                        3, "bench")  # fmt: skip
        times.append(time.perf_counter() - t)
    renderer.close()
    ms = 1000 * np.asarray(times[1:])  # the first frame warms the shaders up
    c = renderer.config
    return {
        "setup_s": round(setup_s, 2),
        "frame_ms_p50": round(float(np.median(ms)), 1),
        "frame_ms_p90": round(float(np.percentile(ms, 90)), 1),
        "frames": frames,
        "frame_size": [c.height, c.width + c.height if c.depth_panel else c.width],
    }
