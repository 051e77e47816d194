"""launch/sim.yaml as the launcher reads it: arguments reach the right nodes, bad ones are refused,
and a log that cannot be written stops the launch (real launcher, real processes)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from egoseek.motion.graph import nominal

CORE = ("head", "camera", "policy", "motion", "replanner")


def egoseek(*args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "egoseek", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip


def resolved(*arguments: str) -> dict:
    result = egoseek("launch", "sim", "--print", "--json", *arguments)
    assert result.returncode == 0, result.stderr
    return {node["name"]: node for node in json.loads(result.stdout)["nodes"]}


def test_arguments_reach_the_nodes_that_use_them():
    nodes = resolved("character:=fetch", "head:=dynamixel", "port:=/dev/ttyUSB7", "baud:=57600",
                     "T:=12", "M:=4", "episodes:=2", "scene_seed:=5", "max_steps:=40",
                     "record:=r.mcap", "video:=v.mp4", "policy:=random", "body_radius:=0.31")  # fmt: skip
    assert list(nodes) == ["recorder", "viewer", *CORE]  # the recorder subscribes first
    assert nodes["head"]["params"] | {"driver": "dynamixel", "port": "/dev/ttyUSB7",
                                      "baud": 57600} == nodes["head"]["params"]  # fmt: skip
    assert nodes["motion"]["params"]["character"] == nodes["replanner"]["params"]["character"]
    assert (
        nodes["replanner"]["params"] | {"T": 12, "M": 4, "episodes": 2, "scene_seed": 5}
        == (nodes["replanner"]["params"])
    )
    for name in ("viewer", "motion"):  # the motion node: pfnn keeps out of the same furniture
        assert nodes[name]["params"]["scene_seed"] == nodes["camera"]["params"]["scene_seed"] == 5
    assert nodes["camera"]["params"]["max_steps"] == 40
    assert nodes["camera"]["params"]["body_radius"] == 0.31
    widest = max(nominal(character)[0] for character in ("fetch", "biped", "pfnn"))
    plain = resolved()
    assert plain["camera"]["params"]["body_radius"] == widest  # fits every character
    assert plain["policy"]["params"]["policy"] == "search"  # the shipped learned searcher
    assert nodes["policy"]["params"] == {"policy": "random", "stream": False, "seed": 0}
    assert nodes["recorder"]["params"]["path"] == "r.mcap"
    assert "recorder" not in resolved("policy:=random")  # no record:=, no recorder
    assert nodes["viewer"]["params"]["video"] == "v.mp4"
    assert all(nodes[name]["required"] for name in (*CORE, "recorder"))
    assert not nodes["viewer"]["required"]


@pytest.mark.parametrize(("argument", "words"), [
    ("character:=robot", "must be one of fetch, biped, pfnn"),
    ("head:=usb", "must be one of sim, dynamixel"),
    ("episodes:=many", "must be an integer"),
    ("epsiodes:=3", "did you mean 'episodes'"),
])  # fmt: skip
def test_bad_arguments_are_refused_before_anything_starts(argument, words):
    result = egoseek("launch", "sim", argument)
    assert result.returncode == 2 and words in result.stderr, result.stderr
    assert "started" not in result.stderr


def test_a_log_that_cannot_be_written_stops_the_launch(tmp_path):
    existing = tmp_path / "old.mcap"
    existing.write_bytes(b"a previous run")
    result = egoseek("launch", "sim", "--isolated", "policy:=random", "episodes:=1",
                     "max_steps:=5", f"record:={existing}", timeout=120)  # fmt: skip
    output = result.stdout + result.stderr
    assert result.returncode == 1, output
    assert "already exists" in output and "required node recorder failed" in output
    assert existing.read_bytes() == b"a previous run"  # nothing recorded is lost
