"""Node API details: parameters and their type checks, remaps, sim time from /clock, timers."""

import socket
import threading

import pytest

from egoseek.messages import (
    Clock,
    String,
)
from egoseek.runtime import Node, ParamError, parse_hub_address
from egoseek.runtime.address import AddressError, default_hub_dir
from egoseek.runtime.params import check_param
from egoseek.runtime.testing import HubProcess


def test_params_come_from_the_environment_and_are_type_checked(make_node):
    node = make_node("p", params={"rate": 30, "name": "cam", "flag": True, "sizes": [1, 2]})
    assert node.param("rate", 10.0) == 30.0 and isinstance(node.param("rate", 10.0), float)
    assert node.param("name", "x") == "cam"
    assert node.param("flag", False) is True
    assert node.param("sizes", (0,)) == (1, 2)
    assert node.param("missing", 5) == 5
    with pytest.raises(ParamError, match="parameter 'name' expects float .* given str 'cam'"):
        node.param("name", 1.0)
    with pytest.raises(ParamError, match="parameter 'flag' expects int"):
        node.param("flag", 3)


@pytest.mark.parametrize(
    "default, value, ok",
    [(1.0, 2, True), (1, 2.5, False), (True, 1, False), (1.0, True, False), ("a", 1, False),
     (None, {"x": 1}, True), ([1], "ab", False)],
)  # fmt: skip
def test_check_param_table(default, value, ok):
    if ok:
        check_param("n", "p", default, value)
    else:
        with pytest.raises(ParamError):
            check_param("n", "p", default, value)


def test_remaps_apply_to_topics_and_services(make_node):
    node = make_node("r", remap={"chatter": "speech", "echo": "talk/echo"})
    node.publisher("chatter", String)
    node.service("echo", String, String, lambda req: req)
    node.subscribe("other", String, lambda msg: None)
    info = node.describe()
    assert set(info["publishes"]) == {"speech"}
    assert set(info["services"]) == {"talk/echo"}
    assert set(info["subscribes"]) == {"other"}


def test_sim_time_follows_clock_and_timers_tick_on_it(make_node):
    clocked = make_node("clocked", use_sim_time=True)
    ticks: list[float] = []
    clocked.timer(10.0, lambda: ticks.append(clocked.now()))
    assert clocked.use_sim_time and clocked.now() == 0.0  # no /clock yet
    clock = make_node("player").publisher("/clock", Clock)
    stamp = 100.0
    for _ in range(200):  # the first messages are lost until the subscription is up
        clock.publish(Clock(stamp))
        if clocked.spin_until(lambda: clocked.now() > 0, timeout=0.05):
            break
    else:
        pytest.fail("/clock never arrived")
    start = clocked.now()
    for _ in range(40):  # 2 simulated seconds in 40 steps of 50 ms, as fast as we can
        stamp += 0.05
        clock.publish(Clock(stamp))
        clocked.spin_until(lambda s=stamp: clocked.now() >= s, timeout=2.0)
    assert clocked.now() == pytest.approx(stamp)
    assert 18 <= len(ticks) <= 21, ticks  # 10 Hz of simulated time, whatever the wall time
    assert all(t >= start for t in ticks)
    frozen = len(ticks)
    clocked.spin_until(lambda: False, timeout=0.3)  # the clock stands still: no ticks
    assert len(ticks) == frozen


def test_wall_timer_ticks(make_node):
    node = make_node("wall")
    ticks = []
    node.timer(100.0, lambda: ticks.append(node.now()))
    assert node.spin_until(lambda: len(ticks) >= 5, timeout=5)
    assert ticks == sorted(ticks)


def test_hub_addresses(monkeypatch, tmp_path):
    monkeypatch.delenv("EGOSEEK_HUB", raising=False)
    assert parse_hub_address().directory == default_hub_dir()
    tcp = parse_hub_address("tcp://10.0.0.2:7400")
    assert (tcp.registry, tcp.publish, tcp.subscribe) == (
        "tcp://10.0.0.2:7400", "tcp://10.0.0.2:7401", "tcp://10.0.0.2:7402"
    )  # fmt: skip
    assert parse_hub_address(tmp_path).registry == f"ipc://{tmp_path}/registry"
    with pytest.raises(AddressError, match="tcp://HOST:PORT"):
        parse_hub_address("tcp://nohost")
    with pytest.raises(AddressError, match="over the 100-byte limit"):
        assert parse_hub_address("/tmp/" + "x" * 120).registry


def test_tcp_graph(tmp_path):
    """The same API over tcp (nodes on other machines): pub/sub and a service. Without keys
    it needs --insecure (tests/test_security_curve.py has the keyed graph)."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # three ports from here; a clash just fails to start
    with HubProcess(f"tcp://127.0.0.1:{port}", insecure=True) as hub:
        assert "INSECURE" in hub.output()
        env = {"EGOSEEK_HUB": hub.address, "EGOSEEK_INSECURE": "1"}
        with (
            Node("a", environ=env, handle_signals=False) as a,
            Node("b", environ=env, handle_signals=False) as b,
        ):
            heard = []
            b.subscribe("t", String, heard.append)
            b.service("s", String, String, lambda r: String(r.data * 2))
            pub = a.publisher("t", String)
            assert b.spin_until(lambda: pub.publish(String("x")) or heard, timeout=10)
            client = a.client("s", String, String)
            replies = []
            caller = threading.Thread(target=lambda: replies.append(client.call(String("y"), 10)))
            caller.start()
            b.spin_until(lambda: not caller.is_alive(), timeout=15)
            assert replies == [String("yy")]
            assert hub.graph()["services"]["s"]["endpoint"].startswith("tcp://127.0.0.1:")
