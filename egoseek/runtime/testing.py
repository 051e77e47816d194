"""Real graphs for tests and benchmarks: a hub process, node processes, in-process nodes.

``tests/conftest.py`` wraps these in the ``hub``, ``spawn_node`` and ``make_node`` fixtures::

    def test_talker(hub, spawn_node, make_node):
        talker = spawn_node("egoseek.nodes.talker", name="talker", params={"rate": 30.0})
        listener = make_node("listener")
        got = []
        listener.subscribe("chatter", String, got.append)
        assert listener.spin_until(lambda: len(got) >= 3, timeout=10), talker.output()

Everything here starts real processes with real sockets; nothing is mocked.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from .params import HUB_ENV, NAME_ENV, PARAMS_ENV, REMAP_ENV, SIM_TIME_ENV
from .registry import HubUnavailable, graph_info, hub_ping
from .security import INSECURE_ENV, KEYS_ENV, Transport

_NODE_VARIABLES = (NAME_ENV, PARAMS_ENV, REMAP_ENV, SIM_TIME_ENV)


def short_tempdir(prefix: str = "eg-") -> Path:
    """A fresh directory under /tmp with a short path (unix socket paths max out at 107 bytes)."""
    return Path(tempfile.mkdtemp(prefix=prefix, dir="/tmp"))


def _stop_process(proc: subprocess.Popen, sig: int, timeout: float) -> int:
    """Send ``sig``, wait ``timeout`` s, then SIGKILL; returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


class HubProcess:
    """``python -m egoseek.runtime.hub`` at ``address``: a directory (a fresh short one by
    default) or ``tcp://HOST:PORT``, with CURVE ``keys`` (a key folder) or ``insecure``. ``env``
    is os.environ with EGOSEEK_HUB (and EGOSEEK_KEYS / EGOSEEK_INSECURE) set to match."""

    def __init__(
        self,
        address: str | os.PathLike | None = None,
        heartbeat_timeout: float = 3.0,
        hwm: int = 1000,
        keys: str | os.PathLike | None = None,
        insecure: bool = False,
    ) -> None:
        self._owns_dir = address is None
        is_tcp = str(address).startswith("tcp://")
        self.directory = None if is_tcp else short_tempdir() if address is None else Path(address)
        self.address = str(address) if is_tcp else str(self.directory)
        self.heartbeat_timeout = heartbeat_timeout
        self.hwm = hwm
        self.log_path = Path(tempfile.mkstemp(prefix="eg-hub-", suffix=".log")[1])
        self.proc: subprocess.Popen | None = None
        self.env: dict[str, str] = {k: v for k, v in os.environ.items() if k not in _NODE_VARIABLES}
        self.env.update({HUB_ENV: self.address, "PYTHONUNBUFFERED": "1"})
        self.env.pop(KEYS_ENV, None)
        self.env.pop(INSECURE_ENV, None)
        if keys is not None:
            self.env[KEYS_ENV] = str(keys)
        if insecure:
            self.env[INSECURE_ENV] = "1"
        self._transport: Transport | None = None

    @property
    def transport(self) -> Transport:
        """How this process reaches the hub (the same keys as ``env``)."""
        if self._transport is None:
            self._transport = Transport.from_environ(self.address, self.env)
        return self._transport

    def start(self, timeout: float = 15.0) -> HubProcess:
        """Start the hub and wait until its registry answers."""
        with open(self.log_path, "ab") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "egoseek.runtime.hub", "--address", self.address,
                 "--heartbeat-timeout", str(self.heartbeat_timeout), "--hwm", str(self.hwm)],
                env=self.env, stdout=log, stderr=subprocess.STDOUT,
            )  # fmt: skip
        deadline = time.monotonic() + timeout
        while (hub_ping(self.address, 0.2, self.transport) or {}).get("pid") != self.proc.pid:
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"hub at {self.address} did not start:\n{self.output()}")
            time.sleep(0.05)
        return self

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int | None:
        """Stop the hub (SIGTERM, then SIGKILL after ``timeout``); returns its exit code."""
        if self.proc is None:
            return None
        return _stop_process(self.proc, sig, timeout)

    def kill(self) -> None:
        """SIGKILL, as a crash would: the hub gets no chance to clean up."""
        self.stop(signal.SIGKILL)

    def restart(self) -> HubProcess:
        self.stop()
        return self.start()

    def output(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def graph(self, timeout: float = 1.0) -> dict:
        return graph_info(self.address, timeout, self.transport)

    def wait_for(self, done: Callable[[dict], bool], timeout: float = 10.0) -> dict:
        """Poll the graph until ``done(graph)``; returns that graph or raises TimeoutError."""
        deadline = time.monotonic() + timeout
        graph: dict = {}
        while time.monotonic() < deadline:
            try:
                graph = self.graph()
                if done(graph):
                    return graph
            except HubUnavailable:
                pass
            time.sleep(0.05)
        raise TimeoutError(f"graph never reached the expected state; last: {json.dumps(graph)}")

    def wait_for_node(self, name: str, timeout: float = 10.0) -> dict:
        """Wait until node ``name`` is registered; returns its graph entry."""
        graph = self.wait_for(lambda g: any(n["name"] == name for n in g["nodes"]), timeout)
        return next(n for n in graph["nodes"] if n["name"] == name)

    def close(self) -> None:
        self.stop()
        if self._owns_dir:
            shutil.rmtree(self.directory, ignore_errors=True)
        self.log_path.unlink(missing_ok=True)

    def __enter__(self) -> HubProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


def key_folders(root: str | os.PathLike, *names: str, hub: str | None = None) -> dict[str, Path]:
    """A CURVE key folder per name under ``root`` (``egoseek keys generate``), each authorizing
    every other's public key; the machine ``hub`` (default: the first) runs the hub, so the
    others get its key as ``hub.key``. Returns ``{name: folder}``."""
    from . import keys

    folders = {name: Path(root) / name for name in names}
    for name, folder in folders.items():
        keys.generate(folder, name)
    hub = hub or names[0]
    for name, folder in folders.items():
        for other, other_folder in folders.items():
            if other != name:
                keys.authorize(folder, other_folder / f"{other}.key", hub=other == hub)
    return folders


def free_tcp_port(host: str = "127.0.0.1", span: int = 3) -> int:
    """A port with ``span`` free ports from it (a hub takes PORT..PORT+2); a clash between
    asking and binding just fails to start."""
    import socket

    while True:
        with socket.socket() as probe:
            probe.bind((host, 0))
            port = probe.getsockname()[1]
        if port + span <= 65535:
            return port


def node_environment(
    base: Mapping[str, str],
    name: str | None = None,
    params: Mapping[str, Any] | None = None,
    remap: Mapping[str, str] | None = None,
    use_sim_time: bool = False,
) -> dict[str, str]:
    """The environment the launcher gives a node (docs/contracts.md), on top of ``base``."""
    env = {k: v for k, v in base.items() if k not in _NODE_VARIABLES}
    if name:
        env[NAME_ENV] = name
    if params:
        env[PARAMS_ENV] = json.dumps(dict(params))
    if remap:
        env[REMAP_ENV] = json.dumps(dict(remap))
    if use_sim_time:
        env[SIM_TIME_ENV] = "1"
    return env


class NodeProcess:
    """A node started as its own process; stdout and stderr go to a file read by output()."""

    def __init__(self, target: str, env: Mapping[str, str], log_path: Path, args=()) -> None:
        """``target``: a module (``egoseek.nodes.camera``, run with -m) or a path to a .py file."""
        is_script = target.endswith(".py") or os.sep in target
        command = [sys.executable, *([target] if is_script else ["-m", target]), *args]
        self.target, self.log_path = target, log_path
        with open(log_path, "ab") as log:
            self.proc = subprocess.Popen(
                command, env=dict(env), stdout=log, stderr=subprocess.STDOUT
            )
        self.pid = self.proc.pid

    def output(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def wait_for_output(self, text: str, timeout: float = 10.0) -> str:
        """Wait until ``text`` appears in the output; returns the output or raises TimeoutError."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            out = self.output()
            if text in out:
                return out
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        out = self.output()
        if text in out:
            return out
        raise TimeoutError(
            f"{self.target} (exit code {self.proc.poll()}) never printed {text!r}:\n{out}"
        )

    def send_signal(self, sig: int) -> None:
        self.proc.send_signal(sig)

    def wait(self, timeout: float = 10.0) -> int:
        return self.proc.wait(timeout)

    def poll(self) -> int | None:
        return self.proc.poll()

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int:
        return _stop_process(self.proc, sig, timeout)
