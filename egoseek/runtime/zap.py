"""The ZAP handler of CURVE servers: pyzmq's ``zmq.auth.ThreadAuthenticator``, one per ZeroMQ
context, with one ZAP domain per key folder. A client whose public key is not in the folder's
``authorized/`` is refused during the handshake, so nothing it sends reaches a socket; the
refusal is logged (rate-limited) with the key's fingerprint and the peer's address.
"""

from __future__ import annotations

import hashlib
import logging
import threading
from collections.abc import Awaitable

import zmq
from zmq.auth.thread import ThreadAuthenticator

from . import keys as keyfiles
from .topics import RateLimitedLog


class _Gatekeeper(ThreadAuthenticator):
    """pyzmq's ZAP handler for one context. Each key folder is one ZAP domain, admitted by its
    :class:`_Admission`; the peer's address is kept for the refusal's log line."""

    def __init__(self, context: zmq.Context) -> None:
        super().__init__(context, log=logging.getLogger("egoseek.zap"))  # its own lines: debug
        self.peer = "?"
        self.domains: dict[str, _Admission] = {}

    def handle_zap_message(self, msg: list[bytes]) -> Awaitable[None]:  # pyzmq's coroutine
        self.peer = msg[3].decode(errors="replace") if len(msg) > 3 else "?"
        return super().handle_zap_message(msg)

    def admit(self, keys: keyfiles.Keys, node_log: logging.Logger) -> str:
        """The ZAP domain that admits ``keys.authorized`` (configured once per folder)."""
        domain = "egoseek-" + hashlib.sha256(str(keys.directory).encode()).hexdigest()[:16]
        with _GATES_LOCK:
            if domain not in self.domains:
                self.domains[domain] = _Admission(self, keys, node_log)
                self.configure_curve_callback(domain, self.domains[domain])
        return domain


class _Admission:
    """pyzmq's credentials provider for one key folder: admits the keys in its authorized/
    (read again when files are added or removed), logs every refusal (rate-limited)."""

    def __init__(self, gate: _Gatekeeper, keys: keyfiles.Keys, node_log: logging.Logger) -> None:
        self.gate, self.keys = gate, keys
        self.refusals = RateLimitedLog(node_log)

    def callback(self, domain: str, client_key: bytes) -> bool:
        try:
            self.keys = self.keys.refreshed()
        except keyfiles.KeysError as exc:
            self.refusals.warning("reload", f"kept the authorized keys read before: {exc}")
        if self.keys.is_authorized(client_key):
            return True
        folder = self.keys.directory / keyfiles.AUTHORIZED
        self.refusals.warning(
            ("refused", client_key, self.gate.peer),
            f"refused a peer at {self.gate.peer} with CURVE key "
            f"{keyfiles.fingerprint(client_key)}: not in {folder}; nothing it sends is accepted "
            f"(if it belongs to the graph: `egoseek keys authorize {self.keys.directory} ITS.key`)",
        )
        return False


_GATES: dict[int, _Gatekeeper] = {}
_GATES_LOCK = threading.RLock()


def gatekeeper(context: zmq.Context) -> _Gatekeeper:
    """The running ZAP handler of ``context`` (started before any CURVE server socket binds:
    without one, libzmq would admit every key)."""
    with _GATES_LOCK:
        gate = _GATES.get(id(context))
        if gate is None or gate.context is not context:
            gate = _GATES[id(context)] = _Gatekeeper(context)
            gate.start()
        return gate


def stop_gatekeeper(context: zmq.Context) -> None:
    """Stop ``context``'s ZAP handler, before ``context.term()`` (the hub does at exit)."""
    with _GATES_LOCK:
        gate = _GATES.pop(id(context), None)
    if gate is not None:
        gate.stop()


class HandshakeWatch:
    """Logs the connections a CURVE server refused before the ZAP handler saw a key: a peer
    without keys, or one that took another server's key. libzmq does not say who it was; the
    peer's address is read from the connection when its ACCEPTED event comes, which the OS
    may already have closed (then: "address unknown"). One thread, for the hub's sockets."""

    FAILED = zmq.EVENT_HANDSHAKE_FAILED_PROTOCOL | zmq.EVENT_HANDSHAKE_FAILED_NO_DETAIL
    EVENTS = zmq.EVENT_ACCEPTED | zmq.EVENT_DISCONNECTED | FAILED

    def __init__(self, sockets: dict[str, zmq.Socket], log: logging.Logger) -> None:
        self._monitors = {
            sock.get_monitor_socket(self.EVENTS): (name, sock) for name, sock in sockets.items()
        }
        self._refusals = RateLimitedLog(log)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hub-handshakes", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from zmq.utils.monitor import recv_monitor_message

        poller = zmq.Poller()
        for monitor in self._monitors:
            poller.register(monitor, zmq.POLLIN)
        addresses: dict[int, str] = {}  # fd -> peer, while the connection lasts
        failed: set[zmq.Socket] = set()  # monitors whose latest handshake failed
        while not self._stopping.is_set():
            for monitor, _ in poller.poll(200):
                event = recv_monitor_message(monitor)
                kind, fd = event["event"], int(event["value"])
                if kind == zmq.EVENT_ACCEPTED:
                    addresses[fd] = _peer_address(fd)
                elif kind & self.FAILED:
                    failed.add(monitor)
                elif kind == zmq.EVENT_DISCONNECTED:
                    peer = addresses.pop(fd, "address unknown")
                    if monitor in failed:
                        failed.discard(monitor)
                        endpoint = event["endpoint"].decode(errors="replace")
                        self._refusals.warning(
                            ("keyless", peer.rsplit(":", 1)[0]),
                            f"refused a connection from {peer} on {endpoint}: it did not "
                            "complete the CURVE handshake (no keys, or not this hub's key: "
                            "that process needs --keys with this hub's public key as hub.key)",
                        )

    def close(self) -> None:
        """Stop watching (before the sockets close)."""
        self._stopping.set()
        self._thread.join(timeout=2.0)
        for monitor, (_, sock) in self._monitors.items():
            sock.disable_monitor()
            monitor.close(linger=0)


def _peer_address(fd: int) -> str:
    import os
    import socket

    try:
        with socket.socket(fileno=os.dup(fd)) as peer:
            host, port = peer.getpeername()[:2]
        return f"{host}:{port}"
    except OSError:
        return "address unknown"
