"""From a resolved :class:`LaunchGraph` to running processes: the hub, then the nodes.

Each node gets its configuration in the environment (docs/contracts.md): EGOSEEK_HUB,
EGOSEEK_NODE_NAME, EGOSEEK_PARAMS and EGOSEEK_REMAP as JSON, EGOSEEK_USE_SIM_TIME, and
EGOSEEK_ROSOUT=1 (their log records on `rosout`) unless the launcher's environment sets it.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any

from .graph import LaunchGraph, NodeSpec, Respawn
from .source import display_path
from .supervisor import ProcessSpec, Supervisor, Timeouts

NODE_VARIABLES = ("EGOSEEK_NODE_NAME", "EGOSEEK_PARAMS", "EGOSEEK_REMAP", "EGOSEEK_USE_SIM_TIME")
# the hub holds no state a node cannot give it again: restart it quickly, and give up only
# when it cannot start at all (an address in use, say)
HUB_RESPAWN = Respawn(delay=0.2, max_delay=2.0, max_retries=5)


def base_environment(hub: str) -> dict[str, str]:
    """The launcher's environment without node-specific variables, pointed at ``hub``."""
    env = {k: v for k, v in os.environ.items() if k not in NODE_VARIABLES}
    env.update(EGOSEEK_HUB=hub, PYTHONUNBUFFERED="1")
    env.setdefault("EGOSEEK_ROSOUT", "1")  # nodes publish their log records on `rosout`
    return env


def node_environment(node: NodeSpec, hub: str) -> dict[str, str]:
    env = base_environment(hub)
    env.update(node.env)
    env.update(
        EGOSEEK_NODE_NAME=node.name,
        EGOSEEK_PARAMS=json.dumps(node.params),
        EGOSEEK_REMAP=json.dumps(node.remap),
        EGOSEEK_USE_SIM_TIME="1" if node.use_sim_time else "0",
    )
    if node.queues:
        env["EGOSEEK_QUEUES"] = json.dumps(node.queues)
    return env


def hub_process(hub: str, heartbeat_timeout: float | None = None) -> ProcessSpec:
    """The hub as a supervised process: respawned when it dies, required for the graph."""
    from egoseek.runtime import hub_ping  # zmq: only when a hub is really started

    argv = [sys.executable, "-m", "egoseek.runtime.hub", "--address", hub]
    if heartbeat_timeout is not None:
        argv += ["--heartbeat-timeout", str(heartbeat_timeout)]
    spec = ProcessSpec("hub", argv, base_environment(hub), HUB_RESPAWN, required=True)

    def ready() -> bool:  # answers as *this* hub, not a stale socket file's ghost
        return hub_ping(hub, timeout=0.2) is not None

    spec.ready = ready
    spec.ready_timeout = 10.0
    return spec


def running_hub(hub: str, timeout: float = 1.0) -> dict[str, Any] | None:
    """``{"pid": ...}`` of a hub already answering at ``hub``, else None.

    Returns at once when an ipc directory has no hub socket; the timeout only applies to a
    socket file that may be stale (a launch that was killed), or to tcp.
    """
    from egoseek.runtime import hub_ping

    return hub_ping(hub, timeout=timeout)


def make_supervisor(
    graph: LaunchGraph,
    hub: str,
    *,
    start_hub: bool = True,
    duration: float | None = None,
    timeouts: Timeouts | None = None,
    color: bool | None = None,
) -> Supervisor:
    nodes = [
        ProcessSpec(n.name, n.argv, node_environment(n, hub), n.respawn, n.required)
        for n in graph.nodes
    ]
    return Supervisor(
        nodes,
        hub_process(hub) if start_hub else None,
        duration=duration,
        timeouts=timeouts,
        color=color,
    )


def describe(graph: LaunchGraph, hub: str, start_hub: bool) -> dict[str, Any]:
    """The resolved graph as JSON-able data (``egoseek launch --print --json``)."""
    data = graph.to_json()
    data["hub"] = {"address": hub, "started_by_launcher": start_hub}
    return data


def format_graph(graph: LaunchGraph, hub: str, start_hub: bool) -> str:
    """The resolved graph for a person to read (``egoseek launch --print``)."""
    how = "started by the launcher" if start_hub else "an existing hub (--no-hub)"
    lines = [display_path(graph.file), f"hub: {hub} ({how})"]
    if graph.arguments:
        values = " ".join(f"{k}:={json.dumps(v)}" for k, v in graph.arguments.items())
        lines.append(f"arguments: {values}")
    lines.append("nodes:")
    for node in graph.nodes:
        run = f"python -m {node.module}" if node.module else " ".join(node.argv)
        lines.append(f"  {node.name}: {run}    ({node.where})")
        if node.params:
            lines.append(f"      params: {json.dumps(node.params)}")
        if node.remap:
            lines.append(f"      remap: {json.dumps(node.remap)}")
        if node.queues:
            lines.append(f"      queues: {json.dumps(node.queues)}")
        flags = []
        if node.respawn:
            r = node.respawn
            retries = "no limit" if r.max_retries is None else f"at most {r.max_retries}"
            flags.append(f"respawn (delay {r.delay:g} s doubling to {r.max_delay:g} s, {retries})")
        if node.required:
            flags.append("required")
        if node.use_sim_time:
            flags.append("use_sim_time")
        if flags:
            lines.append(f"      {', '.join(flags)}")
    for skipped in graph.skipped:
        lines.append(f"  skipped by its condition: {skipped}")
    return "\n".join(lines)
