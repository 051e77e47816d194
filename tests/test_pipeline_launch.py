"""`egoseek launch sim`: the whole simulated pipeline as processes, its log, video and summary.

One short episode (random policy, 8 steps) runs end to end through the real launcher, nodes,
sockets, recorder and viewer; while it runs, the hub's view of the graph is checked against the
wiring of docs/pipeline.md. The files it leaves are then checked as a user would: the CLI's
`log info --json`, imageio on the mp4, Pillow on the PNG, and the log rendered again offline.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import time

import imageio.v2 as imageio
import pytest
from PIL import Image

from egoseek.logs import LogReader
from egoseek.runtime import HubUnavailable, graph_info
from egoseek.runtime.testing import short_tempdir

# topic -> (publisher, subscribers that must be there); services -> the node serving them
WIRING = {
    "camera/depth": ("camera", {"viewer"}),
    "episode/status": ("camera", {"replanner", "viewer"}),
    "body/pose": ("motion", {"camera", "viewer"}),
    "character/pose": ("motion", {"viewer"}),
    "plan": ("replanner", {"motion", "viewer"}),
    "head/command": ("replanner", {"head"}),
    "head/state": ("head", {"camera"}),
}
SERVICES = {
    "camera/render": "camera",
    "episode/reset": "camera",
    "policy/act": "policy",
    "motion/generate": "motion",
    "viewer/ready": "viewer",
}
LOGGED = ("camera/depth", "body/pose", "character/pose", "plan", "head/state", "head/command",
          "episode/status")  # fmt: skip
STEPS = 8


def egoseek(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "egoseek", *args], capture_output=True,
                          text=True, **kwargs)  # fmt: skip


def read_video(path) -> list:
    """Every frame of an mp4 (the reader's length may be unknown, so no list(reader))."""
    reader = imageio.get_reader(path)
    try:
        return [frame for frame in reader.iter_data()]
    finally:
        reader.close()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One launch of the pipeline; the graph as the hub saw it once every node was up."""
    out = tmp_path_factory.mktemp("pipeline")
    hub = short_tempdir("eg-pipe-")
    argv = [
        sys.executable, "-m", "egoseek", "launch", "sim", "--hub", str(hub),
        "policy:=random", "episodes:=1", f"max_steps:={STEPS}", "rate:=10",
        f"record:={out / 'run.mcap'}", f"video:={out / 'run.mp4'}", "viewer_fps:=10",
    ]  # fmt: skip
    launcher = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    graph, deadline = None, time.monotonic() + 150
    try:
        while launcher.poll() is None and time.monotonic() < deadline:
            try:
                seen = graph_info(str(hub), timeout=0.5)
            except HubUnavailable:
                seen = None
            if seen and set(SERVICES) <= set(seen["services"]) and _wired(seen):
                graph = seen
                break
            time.sleep(0.1)
        output, _ = launcher.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
        shutil.rmtree(hub, ignore_errors=True)
    return {"out": out, "code": launcher.returncode, "output": output, "graph": graph}


def _wired(graph: dict) -> bool:
    topics = graph["topics"]
    return all(
        t in topics and subs <= set(topics[t]["subscribers"]) for t, (_, subs) in WIRING.items()
    )


def test_the_launch_runs_its_episode_and_exits_0(run):
    assert run["code"] == 0, run["output"]
    assert "stopping: required node replanner exited" in run["output"]
    assert re.search(r"episode 1: (timeout|success) after \d+ steps", run["output"]), run["output"]
    # the first episode waited for the viewer, so its video shows it from the start
    assert "waiting for viewer/ready" in run["output"]
    ready, start = run["output"].index("viewer ready"), run["output"].index("episode 1: start")
    assert ready < start, run["output"]
    ended = re.findall(r"^\[launch\]\s+(\w+)\s+(.*)$", run["output"].split("summary (")[-1], re.M)
    assert {name for name, _ in ended} >= {"hub", "recorder", "viewer", "head", "camera",
                                          "policy", "motion", "replanner"}  # fmt: skip
    assert all("exit 0" in how for _, how in ended), ended


def test_every_topic_and_service_is_wired_as_the_nodes_expect(run):
    graph = run["graph"]
    assert graph is not None, "the graph never had every node wired:\n" + run["output"]
    for topic, (publisher, subscribers) in WIRING.items():
        assert graph["topics"][topic]["publishers"] == [publisher], topic
        assert subscribers <= set(graph["topics"][topic]["subscribers"]), topic
    for service, server in SERVICES.items():
        assert graph["services"][service]["node"] == server


def test_the_log_holds_every_pipeline_topic(run):
    log = run["out"] / "run.mcap"
    result = egoseek("log", "info", str(log), "--json", timeout=60)
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert not info["truncated"]
    counts = {topic: info["topics"].get(topic, {}).get("count", 0) for topic in LOGGED}
    assert all(counts.values()), counts
    assert counts["body/pose"] >= STEPS and counts["character/pose"] >= STEPS
    statuses = [r.decode() for r in LogReader(log).messages() if r.topic == "episode/status"]
    assert statuses[-1].episode == 1 and statuses[-1].state in ("timeout", "success")


def test_the_viewer_wrote_a_video_and_a_summary(run):
    frames = read_video(run["out"] / "run.mp4")
    assert frames and frames[0].shape == (360, 1000, 3)
    assert max(f.std() for f in frames) > 20  # pictures, not blank frames
    with Image.open(run["out"] / "run-summary.png") as summary:
        assert summary.format == "PNG" and summary.width >= 600 and summary.height >= 400


def test_the_recorded_log_renders_offline_one_frame_per_camera_frame(run, tmp_path):
    from egoseek.sim import make_home
    from egoseek.viewer.run_view import render_log

    log = run["out"] / "run.mcap"
    result = render_log(log, make_home(0), tmp_path / "again.mp4", tmp_path / "again.png")
    depth_frames = sum(r.topic == "camera/depth" for r in LogReader(log).messages())
    assert result["frames"] == depth_frames == len(read_video(tmp_path / "again.mp4"))
    [episode] = result["episodes"]
    assert episode.state in ("timeout", "success") and len(episode.path) == episode.steps
    assert (tmp_path / "again.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
