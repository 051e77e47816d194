"""The registry protocol between nodes (and the CLI) and the hub.

Each request is one msgpack map on a DEALER socket, ``{"op": ..., "id": n, ...}``; the hub's
ROUTER answers with a map carrying the same ``id`` (stale replies are skipped by id, so a
timed-out request never confuses the next one). Operations:

- ``register``: a node's full description (name, pid, host, publications, subscriptions,
  services); also sent again whenever a heartbeat is answered with ``known: false``;
- ``heartbeat``: ``{"name", "pid"}`` -> ``{"known": bool}``;
- ``unregister``: ``{"name", "pid"}`` when a node shuts down;
- ``lookup``: ``{"service"}`` -> ``{"service": {...}}`` or ``{"service": None}``;
- ``graph``: the whole graph (see :func:`graph_info`);
- ``ping``: ``{"pid", "address"}`` of the hub.

The hub also pushes, unasked, ``{"op": "push", "peers": [[endpoint, key], ...]}`` (``key``: the
publisher's CURVE public key, "" without CURVE) to a node whenever the set of
publishers it should connect to changes (a publisher came or went), so a new publisher is
found in milliseconds rather than at the next heartbeat. :meth:`RegistryClient.listen` and
:meth:`RegistryClient.request` hand those to ``on_push``.
"""

from __future__ import annotations

import itertools
import os
import threading
import time
from collections.abc import Callable
from typing import Any

import msgpack
import zmq

from .address import HubAddress, parse_hub_address
from .security import Transport

# client-side handshake failures that say why a hub does not answer (wrong or missing keys)
_REFUSALS = (
    zmq.EVENT_HANDSHAKE_FAILED_AUTH
    | zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL
    | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
)


class HubUnavailable(RuntimeError):
    """No hub answered at the given address."""


def no_hub_message(address: HubAddress, why: str | None = None, keys: bool = True) -> str:
    if why:
        return f"no answer from the hub: {why}"
    text = (
        f"no hub at {address}: start a graph with `egoseek launch FILE.yaml` (or set EGOSEEK_HUB)"
    )
    if not keys:
        text += "; if that hub uses CURVE keys, this process needs them too (--keys DIR)"
    return text


class RegistryClient:
    """Thread-safe request/reply client of the hub's registry. ``transport`` says how to
    connect (CURVE keys or not); by default it comes from the environment."""

    def __init__(
        self,
        address: HubAddress,
        context: zmq.Context | None = None,
        transport: Transport | None = None,
    ) -> None:
        self.address = address
        self.transport = transport or Transport.from_environ(address)
        self._context = context or zmq.Context.instance()
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._socket: zmq.Socket | None = None
        self._monitor: zmq.Socket | None = None  # tcp: handshake failures, to say why
        self.on_push: Callable[[dict], None] | None = None

    def _connect(self) -> zmq.Socket:
        if self._socket is None:
            sock = self._context.socket(zmq.DEALER)
            sock.linger = 0
            sock.sndhwm = 100
            if not self.address.is_ipc:
                self._monitor = sock.get_monitor_socket(_REFUSALS)
            self.transport.connect_hub(sock, self.address.registry)
            self._socket = sock
        return self._socket

    def _reset(self) -> None:
        """Drop a socket whose requests went unanswered, so they are never delivered late."""
        if self._socket is not None:
            if self._monitor is not None:
                self._socket.disable_monitor()
                self._monitor.close(linger=0)
                self._monitor = None
            self._socket.close(linger=0)
            self._socket = None

    def _unanswered(self) -> HubUnavailable:
        """The error for a request without a reply, naming a refused handshake if there was one."""
        from zmq.utils.monitor import recv_monitor_message  # imports asyncio: only here

        events = set()
        while self._monitor is not None and self._monitor.poll(0):
            events.add(recv_monitor_message(self._monitor)["event"])
        self._reset()
        why = self.transport.explain_refusal(events)
        keys = self.address.is_ipc or self.transport.curve
        return HubUnavailable(no_hub_message(self.address, why, keys))

    def request(self, op: str, timeout: float = 1.0, **fields: Any) -> dict:
        """Send one request and wait up to ``timeout`` seconds for its reply."""
        with self._lock:
            sock = self._connect()
            request_id = next(self._ids)
            try:
                sock.send(msgpack.packb({"op": op, "id": request_id, **fields}), zmq.NOBLOCK)
            except zmq.Again:
                raise self._unanswered() from None
            deadline_ms = int(timeout * 1000)
            while sock.poll(deadline_ms, zmq.POLLIN):
                reply = _unpack(sock.recv())
                if reply is None or self._pushed(reply):
                    continue
                if reply.get("id") == request_id:
                    if "error" in reply:
                        raise RuntimeError(f"hub at {self.address}: {reply['error']}")
                    return reply
                deadline_ms = 50  # a stale reply; the real one is usually right behind it
            raise self._unanswered()

    def listen(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for pushes from the hub (stale replies are dropped)."""
        with self._lock:
            sock = self._socket
            if sock is not None and sock.poll(int(timeout * 1000), zmq.POLLIN):
                while sock.poll(0, zmq.POLLIN):
                    message = _unpack(sock.recv())
                    if message is not None:
                        self._pushed(message)
                return
        if sock is None:
            time.sleep(timeout)

    def _pushed(self, message: dict) -> bool:
        if message.get("op") != "push":
            return False
        if self.on_push is not None:
            self.on_push(message)
        return True

    def close(self) -> None:
        with self._lock:
            self._reset()


def _unpack(data: bytes) -> dict | None:
    """A reply or push from the hub; None for anything that is not a msgpack map."""
    try:
        message = msgpack.unpackb(data, strict_map_key=False)
    except Exception:  # msgpack raises many kinds
        return None
    return message if isinstance(message, dict) else None


def hub_ping(
    address: str | HubAddress | None = None,
    timeout: float = 0.5,
    transport: Transport | None = None,
) -> dict | None:
    """The hub's ``{"pid", "address"}``, or ``None`` when none answers."""
    try:
        return require_hub(address, timeout, transport)
    except HubUnavailable:
        return None


def require_hub(
    address: str | HubAddress | None = None,
    timeout: float = 0.5,
    transport: Transport | None = None,
) -> dict:
    """The hub's ``{"pid", "address"}``; raises :class:`HubUnavailable` saying why there is
    none (nothing listens, or it refused this machine's keys)."""
    hub = parse_hub_address(address)
    transport = transport or Transport.from_environ(hub)  # refuses a folder others could use
    if hub.is_ipc and not os.path.exists(hub.directory / "registry"):
        raise HubUnavailable(no_hub_message(hub))  # no socket file: do not wait for a timeout
    client = RegistryClient(hub, transport=transport)
    try:
        return client.request("ping", timeout=timeout)
    finally:
        client.close()


def graph_info(
    address: str | HubAddress | None = None,
    timeout: float = 1.0,
    transport: Transport | None = None,
) -> dict:
    """The live graph as the hub knows it; raises :class:`HubUnavailable` with a clear message.

    ``{"hub": {"address", "pid"}, "nodes": [{"name", "pid", "host", "publishes": {topic: type},
    "subscribes": {topic: type}, "services": {name: {...}}, "age_s"}], "topics": {topic: {"type",
    "types", "schema_hash", "publishers", "subscribers"}}, "services": {name: {"node", "endpoint",
    "request", "reply", "request_hash", "reply_hash"}}}``
    """
    hub = parse_hub_address(address)
    transport = transport or Transport.from_environ(hub)  # refuses a folder others could use
    if hub.is_ipc and not os.path.exists(hub.directory / "registry"):
        raise HubUnavailable(no_hub_message(hub))
    client = RegistryClient(hub, transport=transport)
    try:
        reply = client.request("graph", timeout=timeout)
    finally:
        client.close()
    reply.pop("id", None)
    return reply
