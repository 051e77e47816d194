"""A bad launch file gets one clear error -- file, line, fix -- before any process starts."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from egoseek.launch import LaunchError, load_launch
from egoseek.runtime.params import NodeConfig

GOOD_NODE = "  - {name: camera, node: example_camera}\n"

RATE_ARG = "arguments:\n  - {name: rate, default: 10.0}\nnodes:\n  - name: camera\n    node: camera\n    params: {rate: $(arg rate)}\n"  # fmt: skip
# (case id, launch file text, command-line arguments, line the error must name, words it must say)
CASES = [
    ("yaml-syntax", "nodes:\n  - name: camera\n    node: [example_camera\n", {}, 4, "YAML syntax error"),
    ("empty-file", "", {}, 1, "the launch file is empty"),
    ("top-level-key", "nodez:\n" + GOOD_NODE, {}, 1, "did you mean 'nodes'"),
    ("unknown-module", "nodes:\n  - name: camera\n    node: example_camra\n", {}, 3,
     "unknown node module 'example_camra'"),
    ("module-suggestion", "nodes:\n  - name: camera\n    node: example_camra\n", {}, 3,
     "did you mean 'example_camera'"),
    ("node-key", "nodes:\n  - name: camera\n    node: example_camera\n    respwn: true\n", {}, 4,
     "unknown key 'respwn' in a node"),
    ("node-and-command", "nodes:\n  - name: camera\n", {}, 2, "exactly one of `node:`"),
    ("duplicate-name", "nodes:\n" + GOOD_NODE + GOOD_NODE, {}, 3, "node name 'camera' is used twice"),
    ("param-type", "nodes:\n  - name: camera\n    node: example_camera\n    params:\n      rate: fast\n",
     {}, 5, "parameter 'rate' must be a number, got 'fast' (string)"),
    ("param-unknown", "nodes:\n  - name: camera\n    node: example_camera\n    params: {rat: 3.0}\n",
     {}, 4, "unknown parameter 'rat'"),
    ("param-int-not-bool", "nodes:\n  - name: camera\n    node: example_camera\n    params:\n"
     "      size: true\n", {}, 5, "parameter 'size' must be an integer"),
    ("respawn-word", "nodes:\n  - name: camera\n    node: example_camera\n    respawn: sometimes\n",
     {}, 4, "`respawn` must be true, false or a mapping"),
    ("respawn-negative", "nodes:\n  - name: camera\n    node: example_camera\n    respawn:\n"
     "      delay: -1\n", {}, 5, "respawn delay must be a number of seconds >= 0"),
    ("respawn-key", "nodes:\n  - name: camera\n    node: example_camera\n    respawn: {retries: 3}\n",
     {}, 4, "unknown respawn key 'retries'"),
    ("respawn-order", "nodes:\n  - name: camera\n    node: example_camera\n    respawn:\n"
     "      delay: 5\n      max_delay: 1\n", {}, 6, "max_delay (1) is below delay (5)"),
    ("undeclared-arg", "nodes:\n  - name: camera\n    node: example_camera\n    params: {rate: $(arg rate)}\n",
     {}, 4, "$(arg rate) names an argument this file does not declare"),
    ("bad-substitution", "nodes:\n  - name: camera\n    node: example_camera\n    env: {X: $(argh rate)}\n",
     {}, 4, "unknown substitution '$(argh rate)'"),
    ("condition-type", "nodes:\n  - name: camera\n    node: example_camera\n    if: maybe\n", {}, 4,
     "`if:` must be true or false, got 'maybe'"),
    ("arg-default-type", "arguments:\n  - {name: rate, type: float, default: fast}\n" "nodes: []\n",
     {}, 2, "argument 'rate' must be a number, got 'fast'"),
    ("arg-type-word", "arguments:\n  - {name: rate, type: double}\nnodes: []\n", {}, 2,
     "unknown type 'double'"),
    ("arg-declared-twice", "arguments:\n  - {name: a, default: 1}\n  - {name: a, default: 2}\nnodes: []\n",
     {}, 3, "argument 'a' is declared twice"),
    ("flag-type", "nodes:\n  - name: camera\n    node: example_camera\n    required: maybe\n", {}, 4,
     "`required` must be true or false, got 'maybe'"),
    ("remap-type", "nodes:\n  - name: camera\n    node: example_camera\n    remap: [a, b]\n", {}, 4,
     "`remap` must be a mapping of name -> name"),
    ("command-type", "nodes:\n  - name: job\n    command: []\n", {}, 3,
     "`command` must be a non-empty list of strings"),
    ("duplicate-key", "nodes:\n  - name: camera\n    name: other\n    node: example_camera\n", {}, 3,
     "duplicate key 'name'"),
    ("rate-negative", RATE_ARG, {"rate": "-1"}, 6, "parameter 'rate' must be in [0, inf), got -1.0"),
    ("rate-nan", RATE_ARG, {"rate": "nan"}, 6, "parameter 'rate' must be in [0, inf), got nan"),
    ("rate-inf", RATE_ARG, {"rate": "inf"}, 6, "parameter 'rate' must be in [0, inf), got inf"),
    ("rate-zero-player", "nodes:\n  - name: play\n    node: player\n    params: {rate: 0}\n", {}, 4,
     "parameter 'rate' must be in (0, inf), got 0.0"),
    ("queue-policy", "nodes:\n  - name: l\n    node: example_listener\n    queues:\n      camera/depth: newest\n",
     {}, 5, "queues: camera/depth: queue 'newest' is not a policy"),
    ("camera-range", "nodes:\n  - name: cam\n    node: camera\n    params: {body_radius: 0}\n", {}, 4,
     "node 'cam': parameter 'body_radius' must be in (0, inf), got 0.0"),
    ("camera-type", "nodes:\n  - name: cam\n    node: camera\n    params: {image_size: 84.5}\n", {}, 4,
     "node 'cam': parameter 'image_size' must be an integer, got 84.5"),
    ("camera-unknown", "nodes:\n  - name: cam\n    node: camera\n    params: {radius: 0.3}\n", {}, 4,
     "unknown parameter 'radius'"),
    ("unranged-nan", "nodes:\n  - name: t\n    node: example_transformer\n    params: {gain: .nan}\n",
     {}, 4, "parameter 'gain' must be a finite number, got nan"),
]  # fmt: skip

ARGUMENTS = "arguments:\n  - {name: rate, default: 30.0}\n  - {name: head, default: sim, choices: [sim, dynamixel]}\n  - {name: scene}\nnodes: []\n"
# (case id, command-line arguments, words the error must say, declaration line it must name)
ARGUMENT_CASES = [
    ("unknown", {"scene": "a", "rat": "3"}, "has no argument 'rat'", "did you mean 'rate'"),
    ("missing", {}, "missing argument 'scene'", "launch.yaml:4"),
    ("wrong-type", {"scene": "a", "rate": "fast"}, "argument 'rate' must be a number, got 'fast'", "launch.yaml:2"),
    ("not-a-choice", {"scene": "a", "head": "dynamxel"}, "must be one of sim, dynamixel, got 'dynamxel'", "launch.yaml:3"),
]  # fmt: skip


def write(tmp_path: Path, text: str, name: str = "launch.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


@pytest.mark.parametrize("text,given,line,words", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_each_mistake_names_file_line_and_fix(tmp_path, text, given, line, words):
    path = write(tmp_path, text)
    with pytest.raises(LaunchError) as caught:
        load_launch(path, given)
    message = str(caught.value)
    assert f"launch.yaml:{line}" in message, message
    assert words in message, message
    assert "Fix:" in message, message
    assert "\n" not in message, "one line"


@pytest.mark.parametrize("node,rate", [("camera", "0"), ("head", "0"), ("camera", "2.5")])
def test_a_rate_of_zero_is_accepted_where_the_node_gives_it_a_meaning(tmp_path, node, rate):
    text = f"arguments:\n  - {{name: rate, default: 1.0}}\nnodes:\n  - name: n\n    node: {node}\n    params: {{rate: $(arg rate)}}\n"  # fmt: skip
    graph = load_launch(write(tmp_path, text), {"rate": rate})
    assert graph.nodes[0].params["rate"] == float(rate)


def test_queues_reach_the_node_as_its_queue_overrides(tmp_path):
    from egoseek.launch.runner import node_environment

    text = "nodes:\n  - name: l\n    node: example_listener\n    queues: {camera/depth: 3, '*': latest}\n"
    node = load_launch(write(tmp_path, text)).nodes[0]
    env = node_environment(node, "ipc:///tmp/unused")
    assert json.loads(env["EGOSEEK_QUEUES"]) == {"camera/depth": 3, "*": "latest"}
    assert NodeConfig.from_environ(env).queues == {"camera/depth": 3, "*": "latest"}


def test_a_launch_file_that_is_not_utf8_is_one_line_naming_the_byte(tmp_path):
    path = tmp_path / "launch.yaml"
    path.write_bytes("nodes:\n  - name: caméra\n".encode("latin-1"))
    with pytest.raises(LaunchError) as caught:
        load_launch(path)
    message = str(caught.value)
    assert "launch.yaml:2" in message and "not UTF-8" in message, message
    assert "byte 0xe9 at offset 20" in message and "Fix:" in message and "\n" not in message


@pytest.mark.parametrize(
    "given,words,where", [c[1:] for c in ARGUMENT_CASES], ids=[c[0] for c in ARGUMENT_CASES]
)
def test_argument_mistakes_name_the_argument_and_the_fix(tmp_path, given, words, where):
    path = write(tmp_path, ARGUMENTS)
    with pytest.raises(LaunchError) as caught:
        load_launch(path, given)
    message = str(caught.value)
    assert message.startswith("command line:"), message
    assert words in message and where in message and "Fix:" in message, message


def test_mistakes_inside_an_included_file_name_that_file(tmp_path):
    write(
        tmp_path,
        "nodes:\n  - name: camera\n    node: example_camera\n    params: {rate: fast}\n",
        "inner.yaml",
    )
    outer = write(tmp_path, "include:\n  - file: inner.yaml\n")
    with pytest.raises(LaunchError, match=r"inner\.yaml:4: node 'camera': parameter 'rate'"):
        load_launch(outer)


def test_include_problems(tmp_path):
    write(tmp_path, "include:\n  - file: b.yaml\n", "a.yaml")
    write(tmp_path, "include:\n  - file: a.yaml\n", "b.yaml")
    with pytest.raises(LaunchError, match=r"include cycle .*a\.yaml -> .*b\.yaml -> .*a\.yaml"):
        load_launch(tmp_path / "a.yaml")
    missing = write(tmp_path, "nodes: []\ninclude:\n  - file: nowhere.yaml\n")
    with pytest.raises(
        LaunchError, match=r"launch\.yaml:3: included file 'nowhere\.yaml' not found"
    ):
        load_launch(missing)
    write(tmp_path, "arguments:\n  - {name: rate, type: float}\nnodes: []\n", "needs.yaml")
    caller = write(
        tmp_path, "include:\n  - {file: needs.yaml, arguments: {rat: 1}}\n", "caller.yaml"
    )
    with pytest.raises(
        LaunchError, match=r"caller\.yaml:2: .*has no argument 'rat'.*did you mean 'rate'"
    ):
        load_launch(caller)


def test_the_cli_fails_with_exit_2_and_starts_nothing(tmp_path):
    marker = tmp_path / "started"
    path = write(
        tmp_path,
        f"""\
        nodes:
          - name: first
            command: [python, -c, "open('{marker}', 'w')"]
          - name: camera
            node: example_camera
            params: {{rate: fast}}
        """,
    )
    hub_dir = tmp_path / "hub"
    result = subprocess.run(
        [sys.executable, "-m", "egoseek", "launch", str(path), "--hub", str(hub_dir)],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert result.returncode == 2, result.stderr
    assert result.stderr.startswith("error: ") and "launch.yaml:6: node 'camera'" in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    assert not marker.exists() and not hub_dir.exists(), "nothing may start"
