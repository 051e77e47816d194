"""Topics across real processes: pub/sub through the hub, remaps, the registry's view."""

import shutil
import time
from pathlib import Path

from egoseek.messages import Header, String
from egoseek.runtime import Node
from egoseek.runtime.testing import HubProcess, short_tempdir

NODES = Path(__file__).parent / "nodes_for_tests"


def test_listener_process_hears_talker_process(hub, spawn_node):
    talker = spawn_node(str(NODES / "talker.py"), name="talker", params={"rate": 50.0})
    listener = spawn_node(str(NODES / "listener.py"), name="listener")
    listener.wait_for_output("heard: hello", timeout=15)
    graph = hub.wait_for(lambda g: {"talker", "listener"} <= {n["name"] for n in g["nodes"]})
    topic = graph["topics"]["chatter"]
    assert topic["type"] == "egoseek/String"
    assert topic["publishers"] == ["talker"] and topic["subscribers"] == ["listener"]
    assert talker.poll() is None


def test_a_publisher_started_after_its_subscriber_is_found(hub, spawn_node, make_node):
    node = make_node("early")
    heard: list[String] = []
    node.subscribe("chatter", String, heard.append)
    node.spin_until(lambda: False, timeout=0.3)  # registered, no publisher yet
    spawn_node(str(NODES / "talker.py"), name="talker", params={"rate": 50.0})
    endpoint = hub.wait_for_node("talker")["endpoint"]
    # the hub pushes the new publisher; the node connects even while nobody spins it
    for _ in range(200):
        if endpoint in node._receiver._peers:
            break
        time.sleep(0.05)
    assert endpoint in node._receiver._peers
    assert node.spin_until(lambda: len(heard) >= 3, timeout=15)


def test_in_test_node_receives_and_remaps(hub, spawn_node, make_node):
    spawn_node(
        str(NODES / "talker.py"),
        name="talker",
        params={"rate": 50.0, "prefix": "hi"},
        remap={"chatter": "speech"},
    )
    node = make_node("ear")
    heard: list[String] = []
    node.subscribe("speech", String, heard.append)
    assert node.spin_until(lambda: len(heard) >= 3, timeout=15)
    assert heard[0].data.startswith("hi ")
    assert "speech" in hub.graph()["topics"]


def test_raw_subscription_and_raw_publish_round_trip(hub, make_node):
    """What the recorder and the player do: take messages undecoded, send them back as they were."""
    recorder, player, source, sink = (make_node(n) for n in ("rec", "play", "src", "sink"))
    records: list[tuple[str, Header, bytes, list[bytes]]] = []
    recorder.subscribe_raw(
        None, lambda t, h, b, f: records.append((t, h, bytes(b), [bytes(x) for x in f]))
    )
    pub = source.publisher("chatter", String)
    assert recorder.spin_until(lambda: pub.publish(String("rec me")) or records, timeout=15)
    topic, header, body, frames = records[0]
    assert (topic, header.type, header.hash, header.sender) == (
        "chatter",
        String.TYPE,
        String.SCHEMA_HASH,
        "src",
    )
    heard: list[String] = []
    sink.subscribe("replayed", String, heard.append)
    for _ in range(300):
        player.publish_raw("replayed", header, body, frames)
        if sink.spin_until(lambda: heard, timeout=0.05):
            break
    assert heard[0] == String("rec me")
    graph = hub.graph()
    assert "rec" in graph["topics"]["chatter"]["subscribers"]  # subscribes to everything
    assert graph["topics"]["replayed"]["publishers"] == ["play"]


def test_a_node_started_before_its_hub_joins_when_the_hub_comes():
    directory = short_tempdir()
    address = directory / "later"  # does not exist yet
    with Node("early", environ={"EGOSEEK_HUB": str(address)}, handle_signals=False) as node:
        node.publisher("chatter", String)
        with HubProcess(address) as hub:
            # Its first register (sent before publisher() and queued until the hub bound) may
            # arrive without the topic; the node re-registers at once, so wait for the full entry.
            def announced(graph: dict) -> bool:
                early = [n for n in graph["nodes"] if n["name"] == "early"]
                return bool(early) and early[0]["publishes"] == {"chatter": "egoseek/String"}

            hub.wait_for(announced)
    shutil.rmtree(directory, ignore_errors=True)
