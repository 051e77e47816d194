"""CURVE on tcp: a keyed graph works across key folders, and a stranger (no key, or a key the
graph does not list) delivers no message, reads none, gets no service call answered and takes
no name. tcp without keys refuses to start unless --insecure. Real hub process, real nodes,
bare pyzmq for the strangers."""

import os
import subprocess
import sys
import threading
import time

import msgpack
import pytest
import zmq

from egoseek.messages import String, to_frames
from egoseek.runtime import Node, keys
from egoseek.runtime.address import parse_hub_address
from egoseek.runtime.security import SecurityError
from egoseek.runtime.testing import HubProcess, free_tcp_port, key_folders


def _env(address: str, folder) -> dict:
    return {"EGOSEEK_HUB": address, "EGOSEEK_KEYS": str(folder)}


def _stranger(kind: int, endpoint: str, curve: tuple | None) -> zmq.Socket:
    """A bare pyzmq socket, as someone on the network would open one."""
    sock = zmq.Context.instance().socket(kind)
    sock.linger = 0
    if curve is not None:  # a key pair of its own, and the server's public key
        sock.curve_publickey, sock.curve_secretkey, sock.curve_serverkey = curve
    sock.connect(endpoint)
    return sock


def _drain(sock: zmq.Socket) -> int:
    count = 0
    while sock.poll(0):
        sock.recv_multipart()
        count += 1
    return count


def test_a_keyed_graph_admits_its_machines_and_nobody_else(tmp_path, caplog):
    folders = key_folders(tmp_path, "robot", "station")
    stranger = keys.generate(tmp_path / "stranger", "stranger")  # a key the graph does not list
    keys.authorize(stranger.directory, folders["robot"] / "robot.key", hub=True)
    robot = keys.load(folders["robot"])
    address = f"tcp://127.0.0.1:{free_tcp_port()}"
    hub_address = parse_hub_address(address)
    with (
        HubProcess(address, keys=folders["robot"]) as hub,
        Node("head", environ=_env(address, folders["robot"]), handle_signals=False) as head,
        Node("station", environ=_env(address, folders["station"]), handle_signals=False) as st,
    ):
        commands, calls = [], []
        head.subscribe("head/command", String, commands.append)
        head.service("head/set", String, String, lambda r: calls.append(r.data) or String("ok"))
        state = head.publisher("head/state", String)
        command = st.publisher("head/command", String)
        # across key folders: the station's command reaches the head, its call is answered
        assert head.spin_until(lambda: command.publish(String("station")) or commands, 10)
        client, replies = st.client("head/set", String, String), []
        caller = threading.Thread(target=lambda: replies.append(client.call(String("go"), 10)))
        caller.start()
        head.spin_until(lambda: not caller.is_alive(), timeout=15)
        assert replies == [String("ok")] and calls == ["go"]
        graph = hub.graph()
        head_entry = next(n for n in graph["nodes"] if n["name"] == "head")
        assert head_entry["key"] == robot.public.decode()
        service = graph["services"]["head/set"]
        # strangers: without a key, then with one the graph does not list
        evil = to_frames(String("stranger"), 0, "stranger")
        for curve in (None, (stranger.public, stranger.secret, robot.public)):
            writer = _stranger(zmq.PUB, hub_address.publish, curve)  # into the hub's proxy
            readers = [
                _stranger(zmq.SUB, head_entry["endpoint"], curve),  # the head's publisher
                _stranger(zmq.SUB, hub_address.subscribe, curve),  # the hub's proxy
            ]
            for reader in readers:
                reader.subscribe(b"")
            registrar = _stranger(zmq.DEALER, hub_address.registry, curve)
            caller = _stranger(zmq.DEALER, service["endpoint"], curve)
            registrar.send(
                msgpack.packb(
                    {"op": "register", "id": 1, "node": {"name": "head", "pid": 1, "endpoint": ""}}
                )
            )
            registrar.send(msgpack.packb({"op": "graph", "id": 2}))
            caller.send_multipart([b"", b"\x01" * 8, *evil])
            deadline = time.monotonic() + 1.5
            while time.monotonic() < deadline:
                writer.send_multipart([b"head/command", *evil])
                state.publish(String("state"))
                command.publish(String("station"))
                head.spin_once(0.02)
            heard = [_drain(reader) for reader in readers]
            answered = _drain(registrar) + _drain(caller)
            for sock in (writer, *readers, registrar, caller):
                sock.close()
            assert heard == [0, 0], f"a stranger ({'key' if curve else 'no key'}) read messages"
            assert answered == 0, "a stranger got an answer from the hub or a service"
        assert {c.data for c in commands} == {"station"}, "a stranger's command reached the head"
        assert calls == ["go"], "a stranger's service call was answered"
        names = {n["name"]: n["pid"] for n in hub.graph()["nodes"]}
        assert names == {"head": os.getpid(), "station": os.getpid()}, "a stranger took a name"
        # the refusals are logged with the key's fingerprint and the peer's address
        refused = f"refused a peer at 127.0.0.1 with CURVE key {stranger.fingerprint}"
        assert refused in hub.output()
        keyless = "refused a connection from 127.0.0.1:"
        assert _knock_until_logged(hub, hub_address.registry, keyless), hub.output()
        assert any(refused in r.getMessage() for r in caplog.records if r.name == "head")
        # and the stranger is told why, in one line
        cli = _topic_list(address, stranger.directory)
        assert cli.returncode == 2
        assert f"refused this machine's key stranger ({stranger.fingerprint})" in cli.stderr
        assert len(cli.stderr.strip().splitlines()) == 1, cli.stderr
        # authorizing a key admits it without a restart; deleting it refuses it again
        admitted, _ = keys.authorize(folders["robot"], stranger.directory / "stranger.key")
        assert _topic_list(address, stranger.directory).returncode == 0
        admitted.unlink()
        assert _topic_list(address, stranger.directory).returncode == 2


def _knock_until_logged(hub: HubProcess, endpoint: str, expected: str, tries: int = 20) -> bool:
    """Connect without keys until the hub's log says ``expected``. libzmq refuses a keyless
    peer in well under a millisecond, so the hub may find the connection gone before it reads
    the address (it logs "address unknown" then); each try is a new connection."""
    for _ in range(tries):
        if expected in hub.output():
            return True
        knock = _stranger(zmq.DEALER, endpoint, None)
        time.sleep(0.2)
        knock.close()
    return expected in hub.output()


def _topic_list(address: str, folder) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "egoseek", "topic", "list"],
        env={**os.environ, **_env(address, folder)},
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_tcp_without_keys_refuses_to_start_unless_insecure(tmp_path):
    address = f"tcp://127.0.0.1:{free_tcp_port()}"
    env = {k: v for k, v in os.environ.items() if k not in ("EGOSEEK_KEYS", "EGOSEEK_INSECURE")}
    for argv in (
        [sys.executable, "-m", "egoseek.runtime.hub", "--address", address],
        [sys.executable, "-m", "egoseek", "launch", "example", "--hub", address],
        [sys.executable, "-m", "egoseek", "topic", "list", "--hub", address],
    ):
        run = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=60)
        assert run.returncode == 2, run
        assert "tcp needs CURVE keys" in run.stderr and "egoseek keys generate" in run.stderr
        assert "Traceback" not in run.stderr
    with pytest.raises(SecurityError, match="--insecure runs without them"):
        Node("n", environ={"EGOSEEK_HUB": address}, handle_signals=False)
    # keys that do not load are named, before anything starts
    (tmp_path / "empty").mkdir()
    with pytest.raises(keys.KeysError, match="exactly one secret key"):
        Node("n", environ=_env(address, tmp_path / "empty"), handle_signals=False)
    # --insecure starts, and says so (tests/test_runtime_node.py::test_tcp_graph runs a graph)
    run = subprocess.run(
        [sys.executable, "-m", "egoseek", "topic", "list", "--hub", address, "--insecure"],
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert run.returncode == 2 and "INSECURE" in run.stderr and "no hub at" in run.stderr


def test_a_publisher_declined_for_its_key_is_heard_once_that_key_is_authorized(tmp_path, caplog):
    """The hub's machine lists both, the listener's folder not the talker's: the listener does
    not connect to the talker; authorizing the talker's key there lets its messages in, no restart."""
    folders = key_folders(tmp_path, "robot", "listener", "talker")  # the robot runs the hub
    (folders["listener"] / "authorized" / "talker.key").unlink()
    address = f"tcp://127.0.0.1:{free_tcp_port()}"
    with (
        HubProcess(address, keys=folders["robot"]),
        Node("listener", environ=_env(address, folders["listener"]), handle_signals=False) as ear,
        Node("talker", environ=_env(address, folders["talker"]), handle_signals=False) as mouth,
    ):
        heard = []
        ear.subscribe("chat", String, heard.append)
        chat = mouth.publisher("chat", String)
        # the hub has told the listener where the talker is, and the listener declined it
        declined = f"not connecting to {mouth.endpoint}: its key"
        assert ear.spin_until(lambda: declined in caplog.text, 10), caplog.text
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            chat.publish(String("before"))
            ear.spin_once(0.02)
        assert heard == [], "a publisher whose key is not authorized was heard"
        keys.authorize(folders["listener"], folders["talker"] / "talker.key")
        assert ear.spin_until(lambda: chat.publish(String("after")) or heard, 10)
        assert {m.data for m in heard} == {"after"}
