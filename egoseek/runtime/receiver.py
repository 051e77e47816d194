"""The receiving side of a node: its SUB socket, the publishers it follows, the subscriptions'
bounded queues, and the guard thread that keeps the socket drained while a callback is busy.

Threads: the spin thread reads the socket while it waits for work (holding :attr:`lock`) and
runs callbacks without it. The heartbeat thread connects new publishers when the lock is free.
The guard thread takes the lock only while one user callback (or timer, or service handler)
has been running for longer than ``GUARD_PERIOD``: it moves what arrives meanwhile into the
queues, so that a slow callback leaves ZeroMQ nothing to pile up and finds the news, not a
backlog, when it returns. See :mod:`egoseek.runtime.queues` for the queues themselves.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import zmq

from .queues import Inbox
from .security import SecurityError, Transport
from .topics import Dispatcher, Subscription, recv_parts

GUARD_PERIOD = 0.05  # s: a callback busy this long has the guard thread drain the socket
DRAIN_BATCH = 10_000  # messages moved off the socket in one go, at most


class Receiver:
    """Owns the use of one SUB socket (created and closed by the node)."""

    def __init__(
        self,
        sock: zmq.Socket,
        transport: Transport,
        log: logging.Logger,
        stopping: threading.Event,
        wake: Callable[[], None],
        name: str,
    ) -> None:
        self.sock, self.transport = sock, transport
        self.lock = threading.RLock()  # whoever reads or configures the socket holds it
        self.dispatcher = Dispatcher(log)
        self.inbox = Inbox(self.dispatcher.prepare)
        self.busy_since = 0.0  # monotonic start of the user callback running now (0: none)
        self.closed = False
        self._stopping, self._wake, self._name = stopping, wake, name
        self._guard: threading.Thread | None = None
        # publishers the SUB is connected to, endpoint -> CURVE key ("" without CURVE), and
        # what the hub last said (heartbeat thread)
        self._peers: dict[str, str] = {}
        self._wanted: dict[str, str] = {}
        # publishers not connected because their key is not authorized here, and the
        # authorized/ version then: tried again when keys are added or removed
        self._declined: dict[str, str] = {}
        self._declined_version = 0
        self._peers_lock = threading.Lock()

    # -- subscriptions ------------------------------------------------------------------------

    def add(self, sub: Subscription, key: bytes) -> None:
        """Receive ``key`` (a topic, or b"" for every topic) for ``sub``."""
        with self.dispatcher.lock:
            table = self.dispatcher.typed if sub.msg_type is not None else self.dispatcher.raw
            table.setdefault(key, []).append(sub)
            self.inbox.add(sub, key if key or sub.msg_type is not None else None)
        with self.lock:
            self.sock.setsockopt(zmq.SUBSCRIBE, key)
        if self._guard is None:  # the first subscription: keep the socket drained from now on
            self._guard = threading.Thread(
                target=self._guard_loop, name=f"{self._name}-guard", daemon=True
            )
            self._guard.start()

    def stats(self) -> dict[str, Any]:
        return {
            "subscriptions": [sub.stats() for sub in self.inbox.subscriptions],
            "dropped": {"malformed": self.inbox.malformed},
        }

    # -- publishers ---------------------------------------------------------------------------

    @property
    def peers_changed(self) -> bool:
        return self._wanted is not self._peers

    def follow(self, peers: dict[str, str]) -> None:
        """Connect to the hub's list of publishers (``{endpoint: CURVE key}``): now, if the
        socket is free, else at the start of the next spin (the SUB socket must not be used by
        two threads at once)."""
        with self._peers_lock:
            if peers != self._wanted or self._declined_may_pass():
                self._wanted = dict(peers)  # a new object: the SUB socket follows it
        if self.closed:
            return
        if self.lock.acquire(blocking=False):
            try:
                if self.peers_changed and not self.closed:
                    self.connect_peers()
            finally:
                self.lock.release()
            return
        self._wake()

    def retry_follow(self) -> None:
        """A connect that had to wait for the spin thread: try again (heartbeat thread)."""
        if self.peers_changed:
            self.follow(self._wanted)

    def connect_peers(self) -> None:
        """Follow the hub's list of publishers (caller holds :attr:`lock`)."""
        with self._peers_lock:
            wanted = self._wanted
        connected = self._peers.items() - self._declined.items()
        for endpoint, _ in connected - wanted.items():
            try:
                self.sock.disconnect(endpoint)
            except zmq.ZMQError:
                pass  # already gone
        declined, version = {}, self.transport.authorized_version()
        for endpoint, key in wanted.items() - connected:
            try:
                self.transport.connect(self.sock, endpoint, key)
            except SecurityError as exc:
                declined[endpoint] = key
                self.dispatcher.problems.warning(("peer", endpoint), str(exc))
            except zmq.ZMQError as exc:  # the hub passed on an endpoint nobody can connect to
                declined[endpoint] = key
                self.dispatcher.problems.warning(
                    ("peer", endpoint), f"cannot connect to publisher {endpoint!r}: {exc}"
                )
        self._declined, self._declined_version = declined, version
        self._peers = wanted  # the same object: nothing looks new until the hub speaks

    def _declined_may_pass(self) -> bool:
        """Whether a publisher declined for its key should be tried again: keys were added to
        or removed from authorized/ since."""
        return bool(self._declined) and (
            self.transport.authorized_version() != self._declined_version
        )

    # -- receiving and delivering -------------------------------------------------------------

    def drain(self) -> None:
        """Move every message waiting on the socket into the subscriptions' queues, checked
        and decoded (the caller holds :attr:`lock`)."""
        sock, push = self.sock, self.inbox.push
        for _ in range(DRAIN_BATCH):
            frames = recv_parts(sock)
            if not push(frames):
                self.dispatcher.malformed(len(frames))
            if not sock.get(zmq.EVENTS) & zmq.POLLIN:  # cheaper than a NOBLOCK recv raising Again
                return

    def run_user(self, fn: Callable[..., None], *args: Any) -> None:
        """Run a callback, a timer or a service handler, marked busy for the guard thread."""
        outer = self.busy_since
        self.busy_since = time.monotonic()
        try:
            fn(*args)
        finally:
            self.busy_since = outer

    def deliver_queued(self, batch: int = 100) -> None:
        """Hand queued messages to their callbacks, oldest first; before each, move what has
        arrived meanwhile into the queues, so a full queue drops its oldest, not the news.
        Bounded, so that timers and services are not starved."""
        inbox, sock = self.inbox, self.sock
        for _ in range(batch):
            with self.lock:
                if self.closed:
                    return
                if sock.get(zmq.EVENTS) & zmq.POLLIN:
                    self.drain()
                queued = inbox.pop()
            if queued is None:
                return
            subscription, (_, arrival, (args, stamp), _) = queued
            subscription.queue.delivered_one(arrival, stamp)
            self.run_user(self.dispatcher.call, subscription, args)

    def _guard_loop(self) -> None:
        while not self._stopping.wait(GUARD_PERIOD):
            started = self.busy_since
            if not started or time.monotonic() - started < GUARD_PERIOD:
                continue
            while self.busy_since == started and not self._stopping.is_set():
                if not self.lock.acquire(timeout=GUARD_PERIOD):
                    continue
                try:
                    if self.closed:
                        return
                    if self.sock.poll(10, zmq.POLLIN):
                        self.drain()
                finally:
                    self.lock.release()

    def close(self) -> None:
        """Stop using the socket (the node closes it afterwards)."""
        with self.lock:
            self.closed = True
        if self._guard is not None:
            self._guard.join(timeout=2.0)
