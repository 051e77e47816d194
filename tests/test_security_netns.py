"""Two machines, tested on one: Linux network namespaces joined by veth pairs.

``robot`` (10.77.1.1) runs ``egoseek launch rig-robot``: the hub, the head (sim), the camera and
the motion generator. ``station`` (10.77.1.2) runs ``egoseek launch rig-station --no-hub``: the
policy, the replanner and a recorder. Each has its own CURVE key folder; they trade public keys
as docs/security.md says. An episode runs across the link. ``stranger`` (10.77.2.2, routed
through the robot) has no key: for the whole episode it publishes head commands into the hub,
reads every publisher, asks the registry for a name and calls every service, and gets nothing.
Needs root (``ip netns``); skipped, saying why, where that is not permitted.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from egoseek.logs import LogReader
from egoseek.runtime.testing import key_folders

HUB = "tcp://10.77.1.1:7400"
STRANGER = Path(__file__).parent / "nodes_for_tests" / "stranger.py"
STEPS = 6


def _ip(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)


def _netns_problem() -> str | None:
    if shutil.which("ip") is None:
        return "no `ip` command (install iproute2)"
    if os.geteuid() != 0:
        return "needs root for `ip netns`"
    probe = f"egprobe{os.getpid()}"
    made = _ip("netns", "add", probe)
    _ip("netns", "del", probe)
    return None if made.returncode == 0 else f"`ip netns add` not permitted: {made.stderr.strip()}"


@pytest.fixture
def namespaces():
    """robot <-> station on 10.77.1.0/24; stranger <-> robot on 10.77.2.0/24, forwarded."""
    problem = _netns_problem()
    if problem:
        pytest.skip(problem)
    tag = os.getpid() % 100000
    ns = {"robot": f"egrobot{tag}", "station": f"egstation{tag}", "stranger": f"egstranger{tag}"}
    steps = [
        *(["netns", "add", name] for name in ns.values()),
        ["link", "add", f"egs{tag}a", "type", "veth", "peer", "name", f"egs{tag}b"],
        ["link", "add", f"egx{tag}a", "type", "veth", "peer", "name", f"egx{tag}b"],
        ["link", "set", f"egs{tag}a", "netns", ns["robot"]],
        ["link", "set", f"egs{tag}b", "netns", ns["station"]],
        ["link", "set", f"egx{tag}a", "netns", ns["robot"]],
        ["link", "set", f"egx{tag}b", "netns", ns["stranger"]],
    ]
    inside = {
        "robot": [["addr", "add", "10.77.1.1/24", "dev", f"egs{tag}a"],
                  ["addr", "add", "10.77.2.1/24", "dev", f"egx{tag}a"],
                  ["link", "set", f"egs{tag}a", "up"], ["link", "set", f"egx{tag}a", "up"]],
        "station": [["addr", "add", "10.77.1.2/24", "dev", f"egs{tag}b"],
                    ["link", "set", f"egs{tag}b", "up"],
                    ["route", "add", "10.77.2.0/24", "via", "10.77.1.1"]],
        "stranger": [["addr", "add", "10.77.2.2/24", "dev", f"egx{tag}b"],
                     ["link", "set", f"egx{tag}b", "up"],
                     ["route", "add", "10.77.1.0/24", "via", "10.77.2.1"]],
    }  # fmt: skip
    try:
        for step in steps:
            done = _ip(*step)
            assert done.returncode == 0, (step, done.stderr)
        for role, commands in inside.items():
            for step in [["link", "set", "lo", "up"], *commands]:
                done = _ip("netns", "exec", ns[role], "ip", *step)
                assert done.returncode == 0, (role, step, done.stderr)
        forward = ["sysctl", "-qw", "net.ipv4.ip_forward=1"]
        assert _ip("netns", "exec", ns["robot"], *forward).returncode == 0
        yield ns
    finally:
        for name in ns.values():
            _ip("netns", "del", name)


def _in(ns: str, *argv: str) -> list[str]:
    return ["ip", "netns", "exec", ns, *argv]


def _egoseek(ns: str, *args: str) -> list[str]:
    return _in(ns, sys.executable, "-m", "egoseek", *args)


def test_robot_and_station_run_episodes_and_a_keyless_stranger_gets_nothing(namespaces, tmp_path):
    folders = key_folders(tmp_path / "keys", "robot", "station")  # the robot runs the hub
    log = tmp_path / "station.mcap"
    outputs = {name: tmp_path / f"{name}.out" for name in ("robot", "station")}
    env = {k: v for k, v in os.environ.items() if not k.startswith("EGOSEEK_")}
    robot = subprocess.Popen(
        _egoseek(namespaces["robot"], "launch", "rig-robot", "--hub", HUB,
                 "--keys", str(folders["robot"]), "head:=sim", f"max_steps:={STEPS}", "rate:=0"),
        env=env, stdout=outputs["robot"].open("w"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    station = None
    try:
        graph = _wait_for_graph(namespaces, folders, {"head", "camera", "motion"}, robot)
        station = subprocess.Popen(
            _egoseek(namespaces["station"], "launch", "rig-station", "--hub", HUB, "--no-hub",
                     "--keys", str(folders["station"]), "policy:=random", "episodes:=1",
                     "rate:=0", f"record:={log}"),
            env=env, stdout=outputs["station"].open("w"), stderr=subprocess.STDOUT,
        )  # fmt: skip
        graph = _wait_for_graph(namespaces, folders, {"policy", "replanner", "recorder"}, station)
        endpoints = {
            "hub": HUB,
            "publishers": sorted({n["endpoint"] for n in graph["nodes"]}),
            "services": sorted({s["endpoint"] for s in graph["services"].values()}),
        }
        assert any(e.startswith("tcp://10.77.1.2:") for e in endpoints["publishers"]), graph
        stranger = subprocess.run(
            _in(namespaces["stranger"], sys.executable, str(STRANGER), json.dumps(endpoints), "6"),
            env=env, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        station.wait(timeout=120)
    finally:
        for launcher in (station, robot):
            if launcher is not None and launcher.poll() is None:
                launcher.send_signal(signal.SIGINT)
        for launcher in (station, robot):
            if launcher is not None:
                try:
                    launcher.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    launcher.kill()
                    launcher.wait()
    station_out, robot_out = (outputs[n].read_text(errors="replace") for n in ("station", "robot"))
    # the episode ran across the link, and both launches ended cleanly
    assert station.returncode == 0, station_out
    assert re.search(r"episode 1: (timeout|success) after \d+ steps", station_out), station_out
    assert robot.returncode == 0, robot_out
    # the stranger could reach the sockets (so the refusal is CURVE's, not the network's)
    assert stranger.returncode == 0, stranger.stderr
    result = json.loads(stranger.stdout)
    assert result["sockets"] >= 8 and result["read"] == 0 and result["answers"] == 0, result
    # what crossed the link was the graph's own: the station's log holds the robot's topics,
    # and none of the stranger's head commands
    topics, strangers = set(), 0
    for record in LogReader(log).messages():
        topics.add(record.topic)
        if record.topic == "head/command":
            strangers += record.decode().stamp == 4242.0
    assert {"camera/depth", "head/state", "body/pose", "head/command"} <= topics, topics
    assert strangers == 0
    assert "(pid 1)" not in robot_out  # the stranger's registration as "camera" never arrived
    # the hub logged the keyless stranger's connections by address
    assert "refused a connection from 10.77.2.2:" in robot_out, robot_out


def _wait_for_graph(namespaces, folders, names: set[str], launcher) -> dict:
    """The hub's graph (asked from the station, with its keys) once ``names`` are registered."""
    deadline, graph = time.monotonic() + 90, {}
    while time.monotonic() < deadline and launcher.poll() is None:
        listing = subprocess.run(
            _egoseek(namespaces["station"], "node", "list", "--json", "--hub", HUB,
                     "--keys", str(folders["station"])),
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        if listing.returncode == 0:
            graph = json.loads(listing.stdout)
            if names <= {n["name"] for n in graph["nodes"]}:
                services = subprocess.run(
                    _egoseek(namespaces["station"], "service", "list", "--json", "--hub", HUB,
                             "--keys", str(folders["station"])),
                    capture_output=True, text=True, timeout=60,
                )  # fmt: skip
                graph["services"] = json.loads(services.stdout)["services"]
                return graph
        time.sleep(0.5)
    raise AssertionError(
        f"{names} never joined the graph (launcher exit {launcher.poll()}): {graph}"
    )
