"""Fuzzing every decode path with real processes and sockets (issue 15, part 4): at least
10,000 bad messages each to typed subscribers (a listener process and an in-test node with an
array type), a raw subscriber (`egoseek record`), a service and the hub's registry; then every
one of them still serves, the drops are counted, and nothing good that was recorded is lost."""

from __future__ import annotations

import signal
from pathlib import Path

import zmq
from fuzz_frames import (
    SUBSCRIBED,
    bad_registry_request,
    bad_service_request,
    bad_topic_message,
    messages,
)
from test_logs_graph import Cli
from test_runtime_faults import LISTENER, TALKER, publish_until_heard

from egoseek.logs import LogReader
from egoseek.messages import DepthImage, String
from egoseek.runtime import parse_hub_address

COUNT = 10_000
BURST = 250  # messages sent before the receivers get a moment (a PUB drops past its HWM)


def socket_to(kind: int, endpoint: str) -> zmq.Socket:
    sock = zmq.Context.instance().socket(kind)
    sock.linger = 0
    sock.connect(endpoint)
    return sock


def test_ten_thousand_bad_messages_per_socket_kind_stop_nothing(
    hub, spawn_node, make_node, tmp_path: Path
):
    listener = spawn_node(LISTENER, name="listener")
    talker = spawn_node(TALKER, name="talker", params={"rate": 5.0})
    recorder = Cli(hub, tmp_path, "record", "-o", str(tmp_path / "fuzz.mcap"))
    recorder.wait_for_stderr("recording")
    viewer = make_node("viewer")
    frames: list[DepthImage] = []
    viewer.subscribe("camera/depth", DepthImage, frames.append)
    good = make_node("good")
    chatter = good.publisher("chatter", String)
    publish_until_heard(good, chatter, listener, lambda: String("before"), "heard: before")
    hub.wait_for(lambda g: "echo" in g["services"] and "recorder" in str(g["nodes"]))
    # the listener hearing `good` says nothing of when the recorder connected to it (it learns
    # of new publishers by heartbeat, 0.25 s): go on saying "before" for 2 s more
    for _ in range(40):
        chatter.publish(String("before"))
        good.spin_once(0.05)

    raw = socket_to(zmq.PUB, parse_hub_address(hub.address).publish)
    viewer.spin_until(lambda: False, timeout=0.3)  # the proxy has the subscriptions
    for i, parts in enumerate(messages(_any_topic, COUNT, seed=1)):
        raw.send_multipart(parts)
        if i % BURST == 0:
            viewer.spin_once(0.01)
    service = socket_to(zmq.DEALER, hub.graph()["services"]["echo"]["endpoint"])
    for parts in messages(bad_service_request, COUNT, seed=2):
        service.send_multipart(parts)
    registry = socket_to(zmq.DEALER, parse_hub_address(hub.address).registry)
    for parts in messages(bad_registry_request, COUNT, seed=3):
        registry.send_multipart(parts)
    huge = bytes(5 * 2**20)  # one 5 MiB frame of each kind, too
    raw.send_multipart([b"chatter", b"\xdb" + huge, huge])
    service.send_multipart([b"", bytes(8), huge, huge])
    registry.send_multipart([huge])

    # every one still serves: the hub answers, the listener hears, the viewer decodes frames,
    # the talker's service answers, the recorder records
    graph = hub.wait_for(lambda g: g["hub"]["bad_requests"] > COUNT, timeout=120)
    assert graph["hub"]["bad_requests"] == COUNT + 1
    publish_until_heard(good, chatter, listener, lambda: String("after"), "heard: after")
    camera = good.publisher("camera/depth", DepthImage)
    frame = DepthImage(stamp=1.0, depth=_depth(), mask=_depth().astype("uint8"))
    for _ in range(200):
        camera.publish(frame)
        if viewer.spin_until(lambda: bool(frames), timeout=0.05):
            break
    assert frames and frames[-1].depth.shape == (4, 4)
    echo = good.client("echo", String, String)
    assert echo.call(String("still there"), timeout=10.0).data == "echo: still there"
    for process in (listener, talker):
        assert process.poll() is None, process.output()
        assert "Traceback" not in process.output(), process.output()

    # the drops are counted where the graph shows them
    stats = viewer.stats()["subscriptions"][0]
    assert stats["dropped_bad"] > 0 and stats["delivered"] >= 1, stats
    assert viewer.stats()["dropped"]["malformed"] > 0
    nodes = hub.wait_for(
        lambda g: _service_stats(g).get("bad_requests", 0) >= COUNT // 2, timeout=60
    )
    assert _service_stats(nodes)["calls"] >= 1
    listener_queue = _node(nodes, "listener")["subscriptions"]
    assert listener_queue[0]["dropped_bad"] > 0, listener_queue
    assert "dropped a malformed message" in listener.output()
    # one line per kind of problem, however many came (rate-limited)
    assert listener.output().count("header frame is not an egoseek header") <= 3

    recorder.proc.send_signal(signal.SIGINT)
    code, _ = recorder.finish()
    assert code == 0, recorder.stderr()
    assert "malformed msgs not recorded" in recorder.stderr()
    log = list(LogReader(tmp_path / "fuzz.mcap").messages(["chatter"]))
    ours = [m.decode().data for m in log if m.schema_hash == String.SCHEMA_HASH]
    assert "before" in ours and "after" in ours  # messages of other schemas are kept as sent


def _any_topic(rng) -> list[bytes]:
    topic = rng.choice(list(SUBSCRIBED))
    return bad_topic_message(rng, topic, SUBSCRIBED[topic])


def _depth():
    import numpy as np

    return np.zeros((4, 4), np.float32)


def _node(graph: dict, name: str) -> dict:
    return next(n for n in graph["nodes"] if n["name"] == name)


def _service_stats(graph: dict) -> dict:
    return _node(graph, "talker")["services"]["echo"]
