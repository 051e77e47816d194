"""``egoseek demo``: ``launch/sim.yaml`` run through the launcher, watched, then checked.

The pipeline has one definition, the launch file; the demo only picks its arguments:

1. :func:`launch_arguments` turns the demo's options into ``NAME:=VALUE`` words (the recorder
   writes ``OUT/run.mcap``, the live viewer node ``OUT/demo.mp4`` and ``OUT/summary.png``).
2. :func:`run_launch` runs ``python -m egoseek launch sim --hub DIR ...`` as a subprocess, its
   output in ``OUT/launch.log``, and spins a watcher node on ``episode/status`` for progress.
   The launch ends by itself when the replanner has run its episodes (it is ``required``).
   Ctrl-C sends SIGINT to the launcher and waits for it (its own session, so the terminal's
   SIGINT reaches only the demo and the launcher stops its nodes once, in order).
3. :func:`check_outputs` reads back what the nodes wrote: the log (not truncated, the episode
   results from its ``episode/status``), the video (frames) and the summary (a PNG).
"""

from __future__ import annotations

import logging
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .graph import nominal

# The viewer renders at most this many frames a second. With the launch file's pacing (rate:=10
# steps/s) it kept about 70% of the steps on this shared 2-core machine; faster, or an unpaced
# graph (rate:=0, whose poses come in bursts), kept fewer and slowed the graph as much.
# docs/pipeline.md has the measurement.
VIEWER_FPS = 5.0


class DemoError(RuntimeError):
    """The run failed; the message ends with the lines of the log that say why."""


@dataclass
class DemoEpisode:
    episode: int
    state: str
    steps: int
    distance_to_target: float
    path_length: float
    shortest_path: float


@dataclass
class DemoFiles:
    """Where a demo run's files are (all under ``out``)."""

    out: Path
    video_wanted: bool = True

    @property
    def log(self) -> Path:
        return self.out / "run.mcap"

    @property
    def video(self) -> Path | None:
        return self.out / "demo.mp4" if self.video_wanted else None

    @property
    def summary(self) -> Path:
        return self.out / "summary.png"

    @property
    def launch_log(self) -> Path:
        return self.out / "launch.log"


def launch_arguments(
    files: DemoFiles, character: str, policy: str, episodes: int, max_steps: int,
    scene_seed: int, seed: int, T: int, M: int, pfnn_weights: str = "",
) -> list[str]:  # fmt: skip
    """The ``NAME:=VALUE`` words of ``launch/sim.yaml`` for one demo run."""
    arguments = {
        "record": files.log, "overwrite": "true", "summary": files.summary,
        "episodes": episodes, "character": character, "policy": policy,
        "scene_seed": scene_seed, "seed": seed, "T": T, "M": M, "max_steps": max_steps,
        "body_radius": nominal(character)[0],  # the character's footprint: starts and collisions
        "viewer_fps": VIEWER_FPS,
    }  # fmt: skip
    if files.video is not None:
        arguments["video"] = files.video
    if pfnn_weights:
        arguments["pfnn_weights"] = pfnn_weights
    return [f"{name}:={value}" for name, value in arguments.items()]


def run_launch(
    files: DemoFiles, arguments: list[str], progress: Callable | None = None,
    timeout: float = 600.0,
) -> None:  # fmt: skip
    """Run ``egoseek launch sim`` with ``arguments`` until it ends; DemoError if it failed.

    ``progress(msg)`` gets every ``episode/status`` message while it runs.
    """
    from egoseek.messages import EpisodeStatus
    from egoseek.runtime import Node

    # The hub's ipc sockets must have short paths (unix sockets: ~100 bytes), so the hub lives
    # in /tmp like --isolated's; unlike --isolated, the demo knows the address to watch.
    hub = Path(tempfile.mkdtemp(prefix="egoseek-demo-", dir="/tmp"))
    command = [sys.executable, "-m", "egoseek", "launch", "sim", "--hub", str(hub), *arguments]
    files.out.mkdir(parents=True, exist_ok=True)
    watcher = None
    try:
        with open(files.launch_log, "w") as log:
            launcher = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT,
                                        start_new_session=True)  # fmt: skip
        try:
            _wait_for_hub(hub, launcher)
            watcher = Node("demo-watcher", environ={"EGOSEEK_HUB": str(hub)},
                           handle_signals=False)  # fmt: skip
            watcher.log.setLevel(logging.ERROR)  # not "no hub" when the launch ends first
            if progress is not None:
                watcher.subscribe("episode/status", EpisodeStatus, progress)
            if not watcher.spin_until(lambda: launcher.poll() is not None, timeout=timeout):
                _stop(launcher)
                raise DemoError(f"the launch did not end within {timeout:.0f} s"
                                + _log_tail(files.launch_log))  # fmt: skip
        except KeyboardInterrupt:
            _stop(launcher)
            raise
        finally:
            if launcher.poll() is None:
                _stop(launcher)
    finally:
        if watcher is not None:
            watcher.close()
        shutil.rmtree(hub, ignore_errors=True)
    if launcher.returncode != 0:
        raise DemoError(f"the launch failed (exit {launcher.returncode})"
                        + _log_tail(files.launch_log))  # fmt: skip


def _wait_for_hub(hub: Path, launcher: subprocess.Popen, timeout: float = 60.0) -> None:
    """Until the launcher's hub has bound its registry socket (so the watcher can join)."""
    deadline = time.monotonic() + timeout
    while not (hub / "registry").exists():
        if launcher.poll() is not None or time.monotonic() > deadline:
            return  # the launcher's exit code and log say what went wrong
        time.sleep(0.05)


def _stop(launcher: subprocess.Popen, timeout: float = 30.0) -> None:
    """SIGINT, as Ctrl-C would: the launcher stops its nodes (the recorder closes its log)."""
    launcher.send_signal(signal.SIGINT)
    try:
        launcher.wait(timeout)
    except subprocess.TimeoutExpired:
        launcher.kill()
        launcher.wait()


def _log_tail(path: Path, lines: int = 15) -> str:
    """The last lines of the node that failed (the launcher's summary names it), or the log's."""
    text = path.read_text(errors="replace").splitlines() if path.exists() else []
    failed = [line.split("required node ", 1)[1].split()[0] for line in text
              if "stopping: required node" in line and "failed" in line]  # fmt: skip
    shown = [line for line in text if failed and line.startswith(f"[{failed[0]}]")] or text
    starts = [
        i for i, line in enumerate(text) if line.startswith("[launch]") and "summary (" in line
    ]
    summary = text[starts[-1] :] if starts else []
    tail = list(dict.fromkeys(shown[-lines:] + summary))
    return f"; the last lines of {path}:\n" + "\n".join(tail)


def check_outputs(files: DemoFiles) -> tuple[list[DemoEpisode], int]:
    """The episodes from the log's ``episode/status`` and the video's frame count (0 without
    a video); DemoError naming the file that is missing or malformed."""
    from egoseek.logs import LogReader

    for path in (files.log, files.summary, files.video):
        if path is not None and not path.is_file():
            raise DemoError(f"the run wrote no {path}" + _log_tail(files.launch_log))
    reader = LogReader(files.log)
    if reader.info().truncated:
        raise DemoError(f"{files.log} is truncated: the recorder did not close it")
    finals: dict[int, DemoEpisode] = {}
    for record in reader.messages(["episode/status"]):
        m = record.decode()
        if m.state != "running" and m.episode not in finals:
            finals[m.episode] = DemoEpisode(m.episode, m.state, m.step, m.distance_to_target,
                                            m.path_length, m.shortest_path)  # fmt: skip
    if files.summary.read_bytes()[:8] != b"\x89PNG\r\n\x1a\n":
        raise DemoError(f"{files.summary} is not a PNG")
    return [finals[k] for k in sorted(finals)], _video_frames(files.video)


def _video_frames(video: Path | None) -> int:
    if video is None:
        return 0
    import imageio.v2 as imageio

    try:
        with imageio.get_reader(video) as reader:
            frames = sum(1 for _ in reader)
    except (OSError, RuntimeError, ValueError) as exc:
        raise DemoError(f"{video} cannot be read as a video: {exc}") from None
    if frames == 0:
        raise DemoError(f"{video} has no frames")
    return frames
