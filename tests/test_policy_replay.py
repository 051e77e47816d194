"""Replay reproduces decisions (issue 13, part 8): a recorded run's observations, played into a
fresh policy node, give the recorded actions, through the whole chain: the camera node renders
the frames the body's poses call for, the shipped policy (with its map) streams its actions, the
recorder writes them, `egoseek play` plays the frames and poses back, `egoseek log compare`
compares the two logs' policy/action."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import numpy as np

from egoseek.logs import LogReader
from egoseek.messages import Action, BodyPose, DepthImage, Empty
from egoseek.runtime.queues import EVERY_MESSAGE
from egoseek.runtime.registry import graph_info

POSES = 12
OBSERVED = ("camera/depth", "body/pose")


def egoseek(hub, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "egoseek", *args], env=hub.env,
                          capture_output=True, text=True, timeout=timeout)  # fmt: skip


def wait_subscribed(hub, topic: str, nodes: set[str], timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        topics = graph_info(hub.address, timeout=1.0)["topics"]
        if nodes <= set(topics.get(topic, {}).get("subscribers", [])):
            time.sleep(0.5)  # the sockets connect just after the hub knows of them
            return
        time.sleep(0.1)
    raise AssertionError(f"{nodes} never subscribed {topic}: {graph_info(hub.address)}")


def queue_counts(hub, node: str, topic: str, delivered: int, timeout: float = 30.0) -> dict:
    """``node``'s counters for its ``topic`` subscription (as ``node list --json`` shows them),
    once they say ``delivered`` messages (the counters ride on heartbeats, once a second)."""
    deadline = time.monotonic() + timeout
    while True:
        entry = next(n for n in graph_info(hub.address, timeout=1.0)["nodes"] if n["name"] == node)
        counts = next((q for q in entry["subscriptions"] if q["topic"] == topic), {})
        if counts.get("delivered", 0) + counts.get("dropped", 0) >= delivered:
            return counts
        if time.monotonic() > deadline:
            raise AssertionError(f"{node} never counted {delivered} on {topic}: {entry}")
        time.sleep(0.2)


def record(spawn_node, path, topics: str, name: str):
    params = {"path": str(path), "topics": topics}
    return spawn_node("egoseek.nodes.recorder", name=name, params=params)


def stop_recording(recorder) -> None:
    recorder.send_signal(signal.SIGINT)  # a clean stop: the footer is written
    assert recorder.wait(timeout=20) == 0, recorder.output()


def test_replaying_a_runs_observations_into_a_fresh_policy_gives_its_actions(
    hub, spawn_node, make_node, tmp_path
):
    run, replay = tmp_path / "run.mcap", tmp_path / "replay.mcap"
    stream = {"policy": "search", "stream": True}  # the shipped policy, which keeps a map
    policy = spawn_node("egoseek.nodes.policy", name="policy", params=stream)
    recorder = record(spawn_node, run, ",".join((*OBSERVED, "policy/action")), "recorder")
    camera = spawn_node("egoseek.nodes.camera", name="camera", params={"rate": 0.0})
    body = make_node("body")  # the motion generator's part: the body's executed poses
    poses = body.publisher("body/pose", BodyPose)
    actions: list[Action] = []
    # the test keeps every action (it is not spinning while `egoseek play` runs)
    collector = body.subscribe("policy/action", Action, actions.append, queue=EVERY_MESSAGE)
    start = body.client("episode/start", Empty, BodyPose)
    assert start.wait_for_service(30.0), camera.output()
    first = start.call(Empty(), timeout=10.0)
    wait_subscribed(hub, "camera/depth", {"policy", "recorder"})
    wait_subscribed(hub, "body/pose", {"policy", "recorder", "camera"})
    wait_subscribed(hub, "policy/action", {"recorder", "body"})
    for step in range(1, POSES + 1):  # walk ahead and turn a little, as a plan would
        yaw = first.yaw + 0.05 * step
        x = first.x + 0.05 * step * np.cos(yaw)
        y = first.y + 0.05 * step * np.sin(yaw)
        poses.publish(BodyPose(body.now(), x, y, yaw, first.height, episode=first.episode,
                               step=step))  # fmt: skip
        deadline = time.monotonic() + 20.0
        while len(actions) < step and time.monotonic() < deadline:
            body.spin_once(0.05)
        assert len(actions) == step, policy.output() + camera.output()
    time.sleep(0.5)
    stop_recording(recorder)
    recorded = [m.decode() for m in LogReader(run).messages(["policy/action"])]
    assert len(recorded) == POSES and len(list(LogReader(run).messages(["camera/depth"]))) == POSES
    assert all(
        isinstance(m.decode(), DepthImage) for m in LogReader(run).messages(["camera/depth"])
    )
    camera.stop()
    policy.stop()

    fresh = spawn_node("egoseek.nodes.policy", name="policy", params=stream)
    again = record(spawn_node, replay, "policy/action", "recorder-2")
    wait_subscribed(hub, "camera/depth", {"policy"})
    time.sleep(0.5)
    played = egoseek(hub, "play", str(run), "--topics", ",".join(OBSERVED), "--delay", "2")
    assert played.returncode == 0, played.stderr
    deadline = time.monotonic() + 30.0
    while len(actions) < 2 * POSES and time.monotonic() < deadline:
        body.spin_once(0.1)
    assert collector.queue.dropped_overflow == 0
    for topic in OBSERVED:  # the policy acted on every frame and pose played, none dropped
        assert queue_counts(hub, "policy", topic, POSES)["dropped"] == 0, topic
    assert len(actions) == 2 * POSES, fresh.output()
    stop_recording(again)
    compare = egoseek(hub, "log", "compare", str(run), str(replay), "--topic", "policy/action")
    assert compare.returncode == 0, compare.stdout + compare.stderr
    np.testing.assert_array_equal([a.values for a in actions[:POSES]],
                                  [a.values for a in actions[POSES:]])  # fmt: skip
