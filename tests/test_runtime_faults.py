"""Bad input and faults, with real processes: bad frames, wrong types, dead servers, hub restarts,
signals, silent nodes. Each test says which bullet of issue 2 it covers."""

import signal
import threading
from pathlib import Path

import msgpack
import pytest
import zmq

from egoseek.messages import Scalar, String
from egoseek.runtime import ServiceError, parse_hub_address
from egoseek.runtime.testing import HubProcess, NodeProcess, node_environment

NODES = Path(__file__).parent / "nodes_for_tests"
TALKER, LISTENER = str(NODES / "talker.py"), str(NODES / "listener.py")


def publish_until_heard(node, pub, process, make_msg, text, timeout=15.0):
    """Publish (the first messages after connecting are lost by design) until ``process``
    prints ``text``."""
    for _ in range(int(timeout / 0.05)):
        pub.publish(make_msg())
        node.spin_once(0.05)
        if text in process.output():
            return
    raise AssertionError(f"never heard {text!r}:\n{process.output()}")


def raw_socket(address: str) -> zmq.Socket:
    sock = zmq.Context.instance().socket(zmq.PUB)
    sock.linger = 0
    sock.connect(parse_hub_address(address).publish)
    return sock


def test_bad_frames_and_wrong_type_are_rejected_and_the_node_keeps_receiving(
    hub, spawn_node, make_node
):
    listener = spawn_node(LISTENER, name="listener")
    good = make_node("good")
    pub = good.publisher("chatter", String)
    liar = make_node("liar").publisher("chatter", Scalar)
    raw = raw_socket(hub.address)  # connected now, so it has the subscriptions when we send
    publish_until_heard(good, pub, listener, lambda: String("before"), "heard: before")
    for _ in range(30):
        liar.publish(Scalar(value=1.0))
        raw.send_multipart([b"chatter"])  # too few frames
        raw.send_multipart([b"chatter", b"\xc1not msgpack", b""])  # garbage header
        header = msgpack.packb({"type": String.TYPE, "hash": String.SCHEMA_HASH})
        raw.send_multipart([b"chatter", header, b"\xc1"])  # good header, garbage body
        stale = msgpack.packb({"type": String.TYPE, "hash": "0123456789abcdef", "sender": "old"})
        raw.send_multipart([b"chatter", stale, b"\x80"])  # the right type, an old schema
    publish_until_heard(good, pub, listener, lambda: String("after"), "heard: after")

    out = listener.output()
    wrong_type = [line for line in out.splitlines() if "egoseek/Scalar" in line]
    assert len(wrong_type) == 1, out  # one line, however many bad messages came
    assert "expected egoseek/String" in wrong_type[0] and "from liar" in wrong_type[0]
    assert out.count("header frame is not an egoseek header") == 1, out
    old_schema = [line for line in out.splitlines() if "0123456789abcdef" in line]
    assert (
        len(old_schema) == 1
        and f"expected egoseek/String (schema {String.SCHEMA_HASH})" in (old_schema[0])
        and "from old" in old_schema[0]
    )
    assert out.count("malformed body frame") == 1, out
    assert "1 frame(s)" in out
    assert listener.poll() is None
    assert sorted(hub.graph()["topics"]["chatter"]["types"]) == ["egoseek/Scalar", "egoseek/String"]


def test_service_calls_errors_and_a_dead_server(hub, spawn_node, make_node):
    talker = spawn_node(TALKER, name="talker")
    caller = make_node("caller")
    echo = caller.client("echo", String, String)
    assert echo.wait_for_service(timeout=15)
    assert echo.call(String("a"), timeout=5.0) == String("echo: a")

    with pytest.raises(TypeError, match="takes egoseek/String"):
        echo.call(Scalar(), timeout=1.0)
    wrong = caller.client("echo", Scalar, Scalar)
    with pytest.raises(ServiceError, match="takes egoseek/String -> egoseek/String") as info:
        wrong.call(Scalar(), timeout=2.0)
    assert info.value.reason == "types"
    with pytest.raises(ServiceError, match="no node serves 'nothing'") as info:
        caller.client("nothing", String, String).call(String(), timeout=0.3)
    assert info.value.reason == "no_server"

    talker.stop(signal.SIGKILL)
    for _ in range(2):  # the caller lives and can call again
        with pytest.raises(ServiceError, match="did not answer within 0.5 s|no node serves"):
            echo.call(String("b"), timeout=0.5)

    spawn_node(TALKER, name="talker")  # a new server at a new endpoint
    assert echo.wait_for_service(timeout=15)
    for _ in range(40):  # the hub may still list the dead one until its heartbeats expire
        try:
            assert echo.call(String("c"), timeout=0.5) == String("echo: c")
            break
        except ServiceError:
            continue
    else:
        pytest.fail("the restarted server never answered")


def test_a_failing_handler_gives_an_error_and_the_server_lives(hub, make_node):
    server = make_node("server")

    def handler(req: String) -> String:
        if req.data == "boom":
            raise ValueError("no booms here")
        return String(req.data.upper())

    server.service("shout", String, String, handler)
    client = make_node("client").client("shout", String, String)
    assert client.wait_for_service(timeout=10)
    results = []
    caller = threading.Thread(
        target=lambda: results.extend(_calls(client, ["boom", "ok"])), daemon=True
    )
    caller.start()
    server.spin_until(lambda: not caller.is_alive(), timeout=15)
    assert isinstance(results[0], ServiceError) and results[0].reason == "failed"
    assert "ValueError: no booms here" in str(results[0])
    assert results[1] == String("OK")


def _calls(client, texts):
    out = []
    for text in texts:
        try:
            out.append(client.call(String(text), timeout=5.0))
        except ServiceError as exc:
            out.append(exc)
    return out


def test_graph_recovers_when_the_hub_is_killed_and_restarted(hub, spawn_node, make_node):
    talker = spawn_node(TALKER, name="talker", params={"rate": 50.0})
    listener = spawn_node(LISTENER, name="listener")
    listener.wait_for_output("heard: hello", timeout=15)

    hub.kill()
    # topics flow straight from publisher to subscriber: a dead hub does not stop them
    heard_while_down = listener.output().count("heard:")
    caller = make_node("caller")
    assert caller.spin_until(lambda: listener.output().count("heard:") > heard_while_down + 3, 15)
    hub.start()  # same address; the nodes were not restarted
    heard_before = listener.output().count("heard:")
    hub.wait_for(lambda g: {"talker", "listener"} <= {n["name"] for n in g["nodes"]}, 15)
    assert caller.client("echo", String, String).call(String("x"), timeout=10.0).data == "echo: x"
    assert caller.spin_until(lambda: listener.output().count("heard:") > heard_before + 3, 15)
    assert talker.poll() is None and listener.poll() is None


@pytest.mark.parametrize(
    "script, sig, code",
    [("talker", signal.SIGINT, 0), ("talker", signal.SIGTERM, 0),  # inside spin()
     ("looper", signal.SIGTERM, 0), ("looper", signal.SIGINT, -signal.SIGINT)],  # own loop
)  # fmt: skip
def test_signals_shut_a_node_down_cleanly_and_it_leaves_the_hub(script, sig, code):
    """In spin(), both signals make it return. A node that loops by itself gets Python's
    usual behaviour: SIGTERM exits 0, SIGINT raises KeyboardInterrupt (uncaught, Python exits
    by SIGINT). Either way the node leaves the hub on the way out."""
    with HubProcess(heartbeat_timeout=600.0) as hub:  # only an unregister can remove a node
        env = node_environment(hub.env, name=script)
        node = NodeProcess(str(NODES / f"{script}.py"), env, hub.log_path.with_suffix(".node"))
        try:
            node.wait_for_output(f"{script} ready")
            hub.wait_for_node(script)
            node.send_signal(sig)
            assert node.wait(timeout=10) == code, node.output()
            assert f"{script} stopped cleanly" in node.output()
            hub.wait_for(lambda g: not g["nodes"], timeout=10)
        finally:
            node.stop()
            node.log_path.unlink(missing_ok=True)


def test_a_second_signal_does_not_cut_the_clean_up_short(spawn_node):
    node = spawn_node(str(NODES / "slow_cleanup.py"), name="slow_cleanup")
    node.wait_for_output("slow_cleanup ready")
    node.send_signal(signal.SIGTERM)
    node.wait_for_output("cleaning up")
    node.send_signal(signal.SIGTERM)  # as a killed launcher's guardian sends after the kernel's
    assert node.wait(timeout=10) == 0, node.output()
    assert "slow_cleanup stopped cleanly" in node.output()


def test_a_node_whose_heartbeats_stop_is_dropped():
    with HubProcess(heartbeat_timeout=1.0) as hub:
        env = node_environment(hub.env, name="talker")
        talker = NodeProcess(TALKER, env, Path(hub.log_path).with_suffix(".talker.log"))
        try:
            hub.wait_for_node("talker")
            talker.stop(signal.SIGKILL)  # no unregister, no more heartbeats
            hub.wait_for(lambda g: not g["nodes"], timeout=15)
            assert "dropped node 'talker'" in hub.output()
        finally:
            talker.stop()
            talker.log_path.unlink(missing_ok=True)


def test_a_bad_parameter_type_is_one_clear_error(spawn_node):
    talker = spawn_node(TALKER, name="talker", params={"rate": "fast"})
    assert talker.wait(timeout=15) == 2
    out = talker.output()
    assert "parameter 'rate' expects float (default 20.0) but was given str 'fast'" in out
    assert "Traceback" not in out


def test_a_second_hub_at_the_same_address_refuses(hub):
    second = HubProcess(hub.address)
    try:
        with pytest.raises(RuntimeError, match="already running"):
            second.start(timeout=15)
        assert second.proc.returncode == 2
        assert hub.proc.poll() is None
    finally:
        second.stop()
        second.log_path.unlink(missing_ok=True)
