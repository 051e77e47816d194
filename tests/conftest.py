"""Graph fixtures for every area's tests: a real hub process and real node processes.

- ``hub``: a hub in a fresh temporary directory; ``hub.env`` (os.environ plus EGOSEEK_HUB) is
  what a node process needs, ``hub.address`` the address itself; ``hub.graph()``,
  ``hub.wait_for_node(name)``, ``hub.kill()``, ``hub.start()``, ``hub.output()``.
- ``spawn_node(target, name=None, params=None, remap=None, use_sim_time=False, args=())``:
  starts ``python -m target`` (or ``python target`` for a .py path) in the hub's environment,
  the way the launcher does; returns a NodeProcess (``.output()``, ``.wait_for_output(text)``,
  ``.send_signal(sig)``, ``.stop()``); every process is stopped at teardown.
- ``make_node(name, params=None, remap=None, use_sim_time=False)``: an in-test Node bound to the
  hub (no signal handlers); drive it with ``node.spin_until(cond, timeout)``; closed at teardown.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from egoseek.runtime import Node
from egoseek.runtime.testing import HubProcess, NodeProcess, node_environment


@pytest.fixture
def hub():
    with HubProcess() as running:
        yield running


@pytest.fixture
def spawn_node(hub, tmp_path: Path):
    processes: list[NodeProcess] = []
    counter = itertools.count()

    def spawn(
        target: str,
        name: str | None = None,
        params: dict | None = None,
        remap: dict | None = None,
        use_sim_time: bool = False,
        args: tuple | list = (),
        env: dict | None = None,
    ) -> NodeProcess:
        environ = node_environment(hub.env, name, params, remap, use_sim_time)
        environ.update(env or {})
        label = (name or Path(target).stem).replace("/", "_")
        log_path = tmp_path / f"node-{next(counter)}-{label}.log"
        process = NodeProcess(target, environ, log_path, args)
        processes.append(process)
        return process

    yield spawn
    for process in processes:
        process.stop()


@pytest.fixture
def make_node(hub):
    nodes: list[Node] = []

    def make(
        name: str,
        params: dict | None = None,
        remap: dict | None = None,
        use_sim_time: bool = False,
    ) -> Node:
        environ = node_environment(hub.env, None, params, remap, use_sim_time)
        node = Node(name, environ=environ, handle_signals=False)
        nodes.append(node)
        return node

    yield make
    for node in nodes:
        node.close()


@pytest.fixture(autouse=True)
def no_leftover_cli_processes():
    """A test that fails before its ``egoseek`` subprocess finishes leaves none behind."""
    yield
    from test_logs_graph import Cli

    Cli.kill_leftovers()

