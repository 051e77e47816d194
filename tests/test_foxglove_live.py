"""The Foxglove bridge node in a real graph, `egoseek play --foxglove`, and the launch files'
foxglove:=true: real processes, ZeroMQ sockets and the SDK's server, read by a WebSocket client
speaking Foxglove's subprotocol (egoseek.foxglove.client, on the `websockets` package)."""

from __future__ import annotations

import json
import re
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from foxglove_logs import STEPS, write_run_log

from egoseek.foxglove.client import FoxgloveClient
from egoseek.logs import LogReader
from egoseek.messages import CharacterPose, DepthImage, EpisodeStatus, Log
from egoseek.runtime.rosout import ROSOUT_TOPIC


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def frame(i: int, size: int = 84) -> DepthImage:
    depth = np.random.default_rng(i).random((size, size), dtype=np.float32)
    return DepthImage(stamp=1_800_000_000.0 + i, depth=depth, mask=(depth > 0.95).astype(np.uint8),
                      step=i)  # fmt: skip


def start_bridge(spawn_node, port: int, **params):
    bridge = spawn_node("egoseek.nodes.foxglove_bridge", name="foxglove",
                        params={"port": port, "nice": 0, **params})  # fmt: skip
    bridge.wait_for_output("Foxglove: open", timeout=60)
    return bridge


def metres(message) -> np.ndarray:
    return np.frombuffer(message.data, "<f4").reshape(message.height, message.width)


def test_the_bridge_sends_the_newest_frame_drops_the_rest_and_counts_them(
    hub, spawn_node, make_node
):
    port = free_port()
    bridge = start_bridge(spawn_node, port, rate=5.0, stats_period=0.5)
    node = make_node("camera")
    pub = node.publisher("camera/depth", DepthImage)
    hub.wait_for(lambda g: "foxglove" in g["topics"].get("camera/depth", {}).get("subscribers", []))
    with FoxgloveClient(port, ["/camera/depth"]) as client:
        client.wait_for(lambda: "/camera/depth" in client.channels, 10)
        time.sleep(0.5)  # the subscription reaches the server
        published = 60
        for i in range(published):  # 200 Hz, 40 times what the bridge sends
            pub.publish(frame(i))
            node.spin_once(0.005)
        newest = frame(published - 1)
        assert client.wait_for(lambda: any(
            np.array_equal(metres(m), newest.depth * np.float32(5)) for _, m in client.decoded("/camera/depth")
        ), 10), "the newest frame never arrived"  # fmt: skip
        received = len(client.messages["/camera/depth"])
    assert 1 <= received < published / 2

    def last_counts() -> tuple[int, int, int] | None:  # received, sent, dropped camera/depth
        found = re.findall(r"received (\d+), sent (\d+) .* \(camera/depth (\d+)", bridge.output())
        return tuple(int(n) for n in found[-1]) if found else None

    # a stats line every 0.5 s: the first ones may predate the last drops (a loaded machine)
    deadline = time.monotonic() + 15
    while (counts := last_counts()) is None or counts[2] < published / 2:
        if time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert counts is not None, bridge.output()
    got, sent, dropped = counts
    # most frames were superseded, and every frame received was sent or dropped (one may wait)
    assert dropped >= published / 2 and sent + dropped >= got - 1, bridge.output()


def test_a_stalled_viewer_loses_its_own_messages_and_holds_back_no_one(hub, spawn_node, make_node):
    port = free_port()
    bridge = start_bridge(spawn_node, port, rate=100.0, backlog=4, stats_period=0.0)
    node = make_node("camera")
    pub = node.publisher("camera/depth", DepthImage)
    hub.wait_for(lambda g: "foxglove" in g["topics"].get("camera/depth", {}).get("subscribers", []))
    with FoxgloveClient(port, ["/camera/depth"], keep=False) as stalled, \
            FoxgloveClient(port, ["/camera/depth"]) as viewer:  # fmt: skip
        for client in (stalled, viewer):
            client.wait_for(lambda c=client: "/camera/depth" in c.channels, 10)
        stalled.stalled.set()
        time.sleep(0.5)
        last = None
        for i in range(100):  # 256x256 frames (256 KB) at ~100 Hz: far more than a socket holds
            last = frame(i, 256)
            pub.publish(last)
            node.spin_once(0.01)
        assert viewer.wait_for(lambda: any(
            np.array_equal(metres(m), last.depth * np.float32(5)) for _, m in viewer.decoded("/camera/depth", last=3)
        ), 15), "the reading viewer fell behind the stalled one"  # fmt: skip
    assert bridge.wait_for_output("full", timeout=10)  # the SDK: "outbox for client ... full"
    assert bridge.poll() is None


def test_scene_logs_and_bad_messages_through_the_bridge(hub, spawn_node, make_node):
    port = free_port()
    bridge = start_bridge(spawn_node, port, rate=20.0)
    talker = make_node("camera")
    status_pub = talker.publisher("episode/status", EpisodeStatus)
    pose_pub = talker.publisher("character/pose", CharacterPose)
    log_pub = talker.publisher(ROSOUT_TOPIC, Log)
    hub.wait_for(
        lambda g: "foxglove" in g["topics"].get("episode/status", {}).get("subscribers", [])
    )
    topics = ["/scene/home", "/rosout", "/scene/target", "/scene/character"]
    with FoxgloveClient(port, topics) as client:
        client.wait_for(lambda: set(topics) <= set(client.channels), 10)
        time.sleep(0.5)
        bad = CharacterPose(1.0, "biped", np.zeros((3, 3), np.float32), ["a", "b", "c"],
                            np.array([-1, 0], np.int32))  # fmt: skip
        pose_pub.publish(bad)
        status_pub.publish(EpisodeStatus(stamp=1.0, episode=1, step=0, scene="home-0",
                                         scene_seed=0, target=np.array([1.0, 2.0, 0.5])))  # fmt: skip
        log_pub.publish(Log(2.0, 30, "the battery is low", "camera", "camera"))
        assert client.wait_for(lambda: client.messages.get("/scene/home"), 60), bridge.output()
        assert client.wait_for(lambda: client.messages.get("/rosout"), 10)
        [(_, log)] = client.decoded("/rosout")
        assert (log.message, log.level, log.name) == ("the battery is low", 3, "camera")
        [(_, target)] = client.decoded("/scene/target")[:1]
        assert target.entities[0].spheres[0].pose.position.y == pytest.approx(2.0)
        [(_, home)] = client.decoded("/scene/home")
        points = len(home.entities[0].triangles[0].points)
    from egoseek.sim import make_home

    assert points == 3 * len(make_home(0).mesh.faces)
    with FoxgloveClient(port, ["/scene/home"]) as late:  # a viewer that comes later gets it too
        assert late.wait_for(lambda: late.messages.get("/scene/home"), 10)
    out = bridge.output()
    assert out.count("not shown: a character/pose message (3 joints but 2 parents)") == 1, out
    assert bridge.poll() is None


def test_a_port_in_use_gives_one_line_naming_it(hub, spawn_node):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        bridge = spawn_node("egoseek.nodes.foxglove_bridge", name="foxglove", params={"port": port})
        assert bridge.wait(timeout=60) == 2
    errors = [line for line in bridge.output().splitlines() if "ERROR" in line]
    assert len(errors) == 1 and f"port {port} on 127.0.0.1 is already in use" in errors[0], errors
    assert "Traceback" not in bridge.output()


def test_nodes_started_with_rosout_publish_their_log_records(hub, make_node):
    from egoseek.runtime import Node
    from egoseek.runtime.testing import node_environment

    listener = make_node("listener")
    records: list[Log] = []
    listener.subscribe(ROSOUT_TOPIC, Log, records.append)
    env = {**node_environment(hub.env, "talker"), "EGOSEEK_ROSOUT": "1"}
    with Node("talker", environ=env, handle_signals=False) as talker:
        hub.wait_for(lambda g: "talker" in g["topics"].get(ROSOUT_TOPIC, {}).get("publishers", []))
        listener.spin_until(lambda: False, 0.5)  # connected to the talker's publisher
        talker.log.warning("wheel %d slipping", 3)
        assert listener.spin_until(lambda: records, 5)
    [record] = records
    assert (record.level, record.message, record.node) == (30, "wheel 3 slipping", "talker")
    assert record.file.endswith("test_foxglove_live.py") and record.line > 0
    quiet = make_node("quiet")  # not started by the launcher: no rosout
    assert ROSOUT_TOPIC not in quiet.describe()["publishes"]


def test_play_foxglove_serves_a_log_without_a_graph(tmp_path):
    log = tmp_path / "run.mcap"
    write_run_log(log)
    port = free_port()
    argv = [sys.executable, "-m", "egoseek", "play", str(log), "--foxglove", "--port", str(port),
            "--rate", "2", "--delay", "0.2", "--json"]  # fmt: skip
    player = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    topics = ["/camera/depth", "/scene/home", "vendor/widget"]
    try:
        with FoxgloveClient(port, topics) as client:
            client.wait_for(
                lambda: set(topics) <= set(client.channels) or player.poll() is not None, 60
            )
            out, err = player.communicate(timeout=60)
    finally:
        player.kill()
    assert player.returncode == 0, err
    assert "waiting for a Foxglove client" in err and f"ws://localhost:{port}" in err
    stats = json.loads(out)
    assert stats["messages"] == sum(t.count for t in LogReader(log).info().topics.values())
    recorded = [m.decode() for m in LogReader(log).messages(["camera/depth"])]
    got = [m for _, m in client.decoded("/camera/depth")]
    assert len(got) == STEPS
    for sent, image in zip(recorded, got, strict=True):
        assert np.array_equal(metres(image), sent.depth * np.float32(5))
    assert len(client.messages["/scene/home"]) >= 1
    assert client.channels["vendor/widget"]["encoding"] == "egoseek-msgpack"  # kept raw
    assert client.messages.get("vendor/widget")


def test_play_foxglove_refuses_clock_and_a_port_in_use(tmp_path):
    log = tmp_path / "run.mcap"
    write_run_log(log, topics={"head/state"})
    clock = subprocess.run([sys.executable, "-m", "egoseek", "play", str(log), "--foxglove",
                            "--clock"], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert clock.returncode == 2 and "--clock publishes /clock into a graph" in clock.stderr
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        busy = subprocess.run([sys.executable, "-m", "egoseek", "play", str(log), "--foxglove",
                               "--port", str(port)], capture_output=True, text=True, timeout=60)  # fmt: skip
    assert busy.returncode == 2
    assert busy.stderr.strip().splitlines()[-1] == (
        f"error: port {port} on 127.0.0.1 is already in use (another Foxglove bridge, or "
        "`egoseek play --foxglove`?): choose another port with --port PORT"
    )


def resolved(capsys, *arguments: str) -> dict:
    """``egoseek launch ... --print --json``, in this process: the nodes it would start."""
    from egoseek.cli import main as cli_main

    capsys.readouterr()
    code = cli_main(["launch", *arguments, "--print", "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    return {node["name"]: node for node in json.loads(out)["nodes"]}


def test_foxglove_true_adds_the_bridge_to_sim_rig_and_the_station(capsys):
    assert "foxglove" not in resolved(capsys, "sim")
    sim = resolved(capsys, "sim", "foxglove:=true", "foxglove_port:=9001")["foxglove"]
    assert sim["required"] and sim["params"] == {"port": 9001, "host": "127.0.0.1"}
    assert sim["argv"][-1] == "egoseek.nodes.foxglove_bridge"
    rig = resolved(capsys, "rig", "foxglove:=true", "foxglove_host:=0.0.0.0")
    assert rig["foxglove"]["params"] == {"port": 8765, "host": "0.0.0.0"} and "replanner" in rig
    head_only = resolved(capsys, "rig", "foxglove:=true", "pipeline:=false")
    assert set(head_only) == {"head", "camera", "foxglove"}
    station = resolved(capsys, "rig-station", "--no-hub", "foxglove:=true")
    assert station["foxglove"]["params"] == {"port": 8765, "host": "127.0.0.1"}
    assert "foxglove" not in resolved(capsys, "rig-station", "--no-hub")


def test_launch_sim_foxglove_serves_the_depth_that_topic_echo_shows():
    """The issue's live check: `launch sim foxglove:=true`, a Foxglove client on /camera/depth
    and `topic echo camera/depth` side by side; the frames they both saw have equal pixels."""
    import os
    import signal

    from egoseek.logs.writer import stamp_to_ns
    from egoseek.runtime.testing import short_tempdir

    hub, port = short_tempdir("eg-fox-"), free_port()
    argv = [sys.executable, "-m", "egoseek", "launch", "sim", "--hub", str(hub),
            "policy:=random", "episodes:=0", "rate:=10", "foxglove:=true",
            f"foxglove_port:={port}"]  # fmt: skip
    launcher = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with FoxgloveClient(port, ["/camera/depth"]) as client:
            assert client.wait_for(lambda: client.messages.get("/camera/depth"), 120), (
                launcher.poll()
            )
            echo = subprocess.run(
                [sys.executable, "-m", "egoseek", "topic", "echo", "camera/depth", "--count",
                 "3", "--full", "--json", "--timeout", "30"],
                capture_output=True, text=True, timeout=60, env={**os.environ, "EGOSEEK_HUB": str(hub)},
            )  # fmt: skip
            assert echo.returncode == 0, echo.stderr
            echoed = {stamp_to_ns(m["stamp"]): m for m in map(json.loads, echo.stdout.splitlines())}

            def seen() -> dict:
                return {
                    m.timestamp.seconds * 10**9 + m.timestamp.nanos: m
                    for _, m in client.decoded("/camera/depth")
                }

            assert client.wait_for(lambda: set(echoed) & set(seen()), 10), "no frame seen by both"
            got = seen()
            for ns in set(echoed) & set(got):
                depth = np.array(echoed[ns]["depth"], np.float32) * np.float32(5)
                assert np.array_equal(metres(got[ns]), depth)
    finally:
        launcher.send_signal(signal.SIGINT)
        try:
            launcher.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            launcher.kill()
            launcher.communicate()
