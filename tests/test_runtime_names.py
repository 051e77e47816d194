"""Node names belong to the process that registered them, with real hub and node processes: a
newcomer (or a forged register message) cannot take a live node's name, a respawned node takes
its name back at once, a name is freed when its owner goes, and a node that lost its name while
it was stalled takes it back once the name is free again."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import msgpack
import zmq

from egoseek.runtime import parse_hub_address
from egoseek.runtime.testing import HubProcess, NodeProcess, node_environment

TALKER = str(Path(__file__).parent / "nodes_for_tests" / "talker.py")


def pids(graph: dict, name: str = "talker") -> list[int]:
    return [n["pid"] for n in graph["nodes"] if n["name"] == name]


def registry_request(address: str, **request) -> dict:
    sock = zmq.Context.instance().socket(zmq.DEALER)
    sock.linger = 0
    sock.connect(parse_hub_address(address).registry)
    try:
        sock.send(msgpack.packb({"id": 1, **request}))
        assert sock.poll(5000), "the hub did not answer"
        return msgpack.unpackb(sock.recv())
    finally:
        sock.close()


def forged_register(address: str, name: str, pid: int, host: str) -> dict:
    node = {"name": name, "pid": pid, "host": host, "endpoint": "ipc:///tmp/nowhere",
            "publishes": {"chatter": ["egoseek/String", "0" * 16]}}  # fmt: skip
    return registry_request(address, op="register", node=node, token="f" * 32)


def test_a_live_name_cannot_be_taken_and_is_freed_when_its_owner_goes(hub, spawn_node):
    first = spawn_node(TALKER, name="talker")
    first_pid = hub.wait_for_node("talker")["pid"]
    reply = forged_register(hub.address, "talker", os.getpid(), "elsewhere")
    assert "belongs to a running node" in reply["error"], reply
    # a forged heartbeat or unregister (right name and pid, no token) changes nothing either
    for op in ("heartbeat", "unregister"):
        registry_request(hub.address, op=op, name="talker", pid=first_pid, token="0" * 32)
    second = spawn_node(TALKER, name="talker")
    second.wait_for_output("the name 'talker' belongs to a running node", timeout=15)
    assert pids(hub.graph()) == [first_pid]
    assert first.poll() is None and second.poll() is None

    first.stop(signal.SIGTERM)  # it unregisters on the way out: the name is free
    hub.wait_for(lambda g: pids(g) == [second.pid], timeout=15)
    second.wait_for_output("registered as 'talker' at last", timeout=15)


def test_a_respawned_node_takes_its_name_at_once(hub, spawn_node):
    first = spawn_node(TALKER, name="talker")
    hub.wait_for_node("talker")
    first.stop(signal.SIGKILL)  # no unregister: the hub still lists it until its heartbeats expire
    second = spawn_node(TALKER, name="talker")
    hub.wait_for(lambda g: pids(g) == [second.pid], timeout=15)
    assert "takes the name from pid" in hub.output()
    assert "belongs to a running node" not in second.output()


def test_a_forged_name_is_freed_when_its_sender_goes_silent():
    with HubProcess(heartbeat_timeout=1.0) as hub:
        # an outsider takes "talker" before the talker starts (one message, no heartbeats)
        assert forged_register(hub.address, "talker", 1, "elsewhere")["known"] is True
        env = node_environment(hub.env, name="talker")
        talker = NodeProcess(TALKER, env, hub.log_path.with_suffix(".talker.log"))
        try:
            hub.wait_for(lambda g: pids(g) == [talker.pid], timeout=15)
        finally:
            talker.stop()
            talker.log_path.unlink(missing_ok=True)


def test_a_stalled_node_that_lost_its_name_takes_it_back_when_it_is_free():
    """The first talker is stopped (SIGSTOP) past the heartbeat timeout, so the hub drops it and
    gives the name to the second; woken, the first is refused while the second lives, and takes
    the name back once the second has gone."""
    with HubProcess(heartbeat_timeout=1.0) as hub:
        env = node_environment(hub.env, name="talker")
        logs = hub.log_path.with_suffix("")
        first = NodeProcess(TALKER, env, Path(f"{logs}.first.log"))
        second = None
        try:
            hub.wait_for(lambda g: pids(g) == [first.pid], timeout=15)
            first.send_signal(signal.SIGSTOP)
            second = NodeProcess(TALKER, env, Path(f"{logs}.second.log"))
            hub.wait_for(lambda g: pids(g) == [second.pid], timeout=15)
            first.send_signal(signal.SIGCONT)
            first.wait_for_output("belongs to a running node", timeout=15)
            assert pids(hub.graph()) == [second.pid]
            second.stop(signal.SIGTERM)
            hub.wait_for(lambda g: pids(g) == [first.pid], timeout=15)
            assert first.poll() is None
        finally:
            first.send_signal(signal.SIGCONT)
            for process in (first, second):
                if process is not None:
                    process.stop()
                    process.log_path.unlink(missing_ok=True)
