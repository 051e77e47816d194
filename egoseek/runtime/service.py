"""Services: request/reply between two nodes, straight from client to server.

A server binds its own ROUTER socket (an ipc file in the hub's directory, or a tcp port) and
registers the endpoint with the hub; a client looks the endpoint up once and then talks to the
server directly, with a DEALER socket and a request id in every call. That avoids REQ's stuck
state: a call to a dead server times out, the socket is thrown away with whatever it had
queued, and the next call starts clean (the ZeroMQ guide's "lazy pirate").

Frames, client -> server: ``[b"", request_id, header, body, *arrays]``; server -> client:
``[b"", request_id, b"ok", header, body, *arrays]`` or ``[b"", request_id, b"error", text]``.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zmq

from egoseek.messages import DecodeError, Message, from_frames, to_frames

from .registry import HubUnavailable, RegistryClient
from .security import SecurityError, Transport
from .topics import RateLimitedLog

OK, ERROR = b"ok", b"error"
MAX_REQUEST_ID = 64  # bytes; egoseek clients send 8


class ServiceError(RuntimeError):
    """A service call that did not produce a reply: ``reason`` is one of ``"timeout"``,
    ``"no_server"``, ``"failed"`` (the handler raised), ``"bad_reply"`` or ``"types"``."""

    def __init__(self, message: str, reason: str) -> None:
        super().__init__(message)
        self.reason = reason


class ServiceServer:
    """One service of a node: owns the bound ROUTER socket; :meth:`serve` answers one request."""

    def __init__(
        self,
        context: zmq.Context,
        transport: Transport,
        name: str,
        unique: str,
        request_type: type,
        reply_type: type,
        handler: Callable[[Any], Any],
        sender: str,
        log: logging.Logger,
    ) -> None:
        self.name, self.request_type, self.reply_type = name, request_type, reply_type
        self.handler, self.sender, self.log = handler, sender, log
        self.socket = context.socket(zmq.ROUTER)
        self.socket.linger = 0
        self.endpoint = transport.bind(self.socket, f"srv-{unique}")
        self.key = transport.public_key
        self._seq = itertools.count()
        self.problems = RateLimitedLog(log)
        self.calls = self.bad_requests = self.failed = 0

    def spec(self) -> dict[str, str]:
        """What the hub records for this service."""
        return {
            "endpoint": self.endpoint,
            "key": self.key,
            "request": self.request_type.TYPE,
            "reply": self.reply_type.TYPE,
            "request_hash": self.request_type.SCHEMA_HASH,
            "reply_hash": self.reply_type.SCHEMA_HASH,
        }

    def serve(self) -> None:
        """Answer one waiting request; a bad request or a failing handler gets an error reply.

        A malformed request (too few frames, a request id that is not 8 bytes) gets no reply,
        since it cannot be routed back to a caller that would understand one; a request that
        does not decode as the request type gets ``error``. Both are counted and logged at
        most every 5 s per kind."""
        frames = self.socket.recv_multipart(copy=False)
        if len(frames) < 5 or frames[1].bytes != b"" or len(frames[2].bytes) > MAX_REQUEST_ID:
            self.bad_requests += 1
            self.problems.warning(
                "frames",
                f"service {self.name!r}: dropped a malformed request ({len(frames)} frames; "
                "a request is [b'', request id, header, body, *arrays])",
            )
            return
        route = [frames[0].bytes, b"", frames[2].bytes]
        self.calls += 1
        try:
            _, request = from_frames(frames[3:], self.request_type)
        except DecodeError as exc:
            self.bad_requests += 1
            self._error(route, f"bad request: {exc}", "request")
            return
        try:
            reply = self.handler(request)
        except Exception as exc:  # the server node survives its handler's failures
            self.failed += 1
            text = f"handler raised {type(exc).__name__}: {exc}"
            self.problems.warning("handler", f"service {self.name!r}: {text}", exc_info=True)
            self.socket.send_multipart([*route, ERROR, text.encode()])
            return
        if not isinstance(reply, self.reply_type):
            self.failed += 1
            self._error(
                route,
                f"handler returned {type(reply).__name__}, expected {self.reply_type.TYPE}",
                "reply",
            )
            return
        self.socket.send_multipart(
            [*route, OK, *to_frames(reply, next(self._seq), self.sender)], copy=False
        )

    def _error(self, route: list[bytes], text: str, kind: str) -> None:
        self.problems.warning(kind, f"service {self.name!r}: {text}")
        self.socket.send_multipart([*route, ERROR, text.encode()])

    def stats(self) -> dict[str, int]:
        """Requests answered, refused as malformed or undecodable, and failed in the handler."""
        return {"calls": self.calls, "bad_requests": self.bad_requests, "failed": self.failed}

    def close(self) -> None:
        self.socket.close(linger=0)
        if self.endpoint.startswith("ipc://"):  # libzmq may leave the socket file behind
            Path(self.endpoint[len("ipc://") :]).unlink(missing_ok=True)


class Client:
    """Calls one service; thread-safe (calls are serialised). Made by ``node.client(...)``."""

    def __init__(
        self,
        context: zmq.Context,
        registry: RegistryClient,
        name: str,
        request_type: type,
        reply_type: type,
        sender: str,
    ) -> None:
        self.name, self.request_type, self.reply_type = name, request_type, reply_type
        self._context, self._registry, self._sender = context, registry, sender
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._socket: zmq.Socket | None = None
        self._server: dict[str, Any] | None = None

    def wait_for_service(self, timeout: float = 5.0) -> bool:
        """True once a node serves this name (within ``timeout`` seconds)."""
        with self._lock:
            try:
                self._resolve(time.monotonic() + timeout)
                return True
            except ServiceError:
                return False

    def call(self, request: Message, timeout: float = 2.0) -> Any:
        """Send ``request`` and return the reply; raises :class:`ServiceError` on any failure."""
        if not isinstance(request, self.request_type):
            raise TypeError(
                f"service {self.name!r} takes {self.request_type.TYPE}, "
                f"got {type(request).__name__}"
            )
        deadline = time.monotonic() + timeout
        with self._lock:
            server = self._resolve(deadline)
            sock = self._connect(server)
            request_id = next(self._ids).to_bytes(8, "little")
            sock.send_multipart([b"", request_id, *to_frames(request, 0, self._sender)], copy=False)
            while True:
                remaining_ms = int((deadline - time.monotonic()) * 1000)
                if remaining_ms <= 0 or not sock.poll(remaining_ms, zmq.POLLIN):
                    self._forget_server()
                    raise ServiceError(
                        f"service {self.name!r} (node {server['node']!r} at {server['endpoint']}) "
                        f"did not answer within {timeout:g} s; is that node alive and spinning?",
                        "timeout",
                    )
                frames = sock.recv_multipart(copy=False)
                if len(frames) >= 4 and frames[1].bytes == request_id:
                    return self._reply(frames[2:], server)
                # else: the late reply to an earlier, timed-out call; skip it

    def _reply(self, frames: list, server: dict[str, Any]) -> Any:
        status = frames[0].bytes
        if status == ERROR:
            raise ServiceError(
                f"service {self.name!r} failed in node {server['node']!r}: "
                f"{frames[1].bytes.decode(errors='replace')}",
                "failed",
            )
        try:
            return from_frames(frames[1:], self.reply_type)[1]
        except DecodeError as exc:
            raise ServiceError(f"service {self.name!r}: bad reply ({exc})", "bad_reply") from None

    def _resolve(self, deadline: float) -> dict[str, Any]:
        """The server's registry entry; waits for one to appear until ``deadline``."""
        if self._server is not None:
            return self._server
        while True:
            remaining = deadline - time.monotonic()
            try:
                server = self._registry.request(
                    "lookup", timeout=max(remaining, 0.05), service=self.name
                )["service"]
            except HubUnavailable as exc:
                raise ServiceError(f"service {self.name!r}: {exc}", "no_server") from None
            if server is not None:
                break
            if time.monotonic() + 0.05 >= deadline:
                raise ServiceError(
                    f"no node serves {self.name!r} (hub at {self._registry.address}); "
                    "check the server node is running, or the name and remaps",
                    "no_server",
                )
            time.sleep(0.05)
        if (server["request"], server["reply"]) != (
            self.request_type.TYPE,
            self.reply_type.TYPE,
        ) or (
            server["request_hash"],
            server["reply_hash"],
        ) != (self.request_type.SCHEMA_HASH, self.reply_type.SCHEMA_HASH):
            raise ServiceError(
                f"service {self.name!r} of node {server['node']!r} takes {server['request']} -> "
                f"{server['reply']} (schemas {server['request_hash']}/{server['reply_hash']}), "
                f"but this client uses {self.request_type.TYPE} -> {self.reply_type.TYPE} "
                f"({self.request_type.SCHEMA_HASH}/{self.reply_type.SCHEMA_HASH})",
                "types",
            )
        self._server = server
        return server

    def _connect(self, server: dict[str, Any]) -> zmq.Socket:
        if self._socket is None:
            sock = self._context.socket(zmq.DEALER)
            sock.linger = 0
            try:
                self._registry.transport.connect(sock, server["endpoint"], server.get("key", ""))
            except SecurityError as exc:
                sock.close(linger=0)
                self._server = None
                raise ServiceError(f"service {self.name!r}: {exc}", "no_server") from None
            self._socket = sock
        return self._socket

    def _forget_server(self) -> None:
        """After a timeout: drop the socket (and its queued request) and look the server up anew."""
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None
        self._server = None

    def close(self) -> None:
        with self._lock:
            self._forget_server()
