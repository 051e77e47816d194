"""The Node API: publishers, subscriptions, services, timers, parameters, time, and spin().

A node owns one PUB socket (bound at its own endpoint), one SUB socket (connected to the
publishers the hub names, and to the hub's proxy), a ROUTER per service it offers, and a thread
that registers it with the hub, sends heartbeats and follows the hub's publisher lists.
Callbacks, timers and service handlers all run in the thread that calls :meth:`Node.spin`,
so node code needs no locks. See docs/runtime.md for the graph model.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import secrets
import socket
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import zmq

from egoseek.messages import Clock

from .address import parse_hub_address
from .node_params import read_params
from .params import NodeConfig, check_param
from .process import LIVE_NODES, configure_logging, install_signal_handlers
from .queues import QueuePolicy, default_policy
from .receiver import Receiver
from .registry import HubUnavailable, RegistryClient, graph_info
from .rosout import attach_rosout
from .security import Transport
from .service import Client, ServiceServer
from .topics import Publisher, RawCallback, Subscription, send_parts

HEARTBEAT_PERIOD = 0.25  # s; also how soon a subscriber learns of a new publisher
# (the hub drops a node after --heartbeat-timeout, 3 s, of silence)
STATS_PERIOD = 1.0  # s between the counters sent with heartbeats (when they changed)

P = TypeVar("P")  # a node's Params dataclass


class Timer:
    """Calls ``callback()`` every ``period`` seconds of the node's clock (wall or /clock)."""

    def __init__(self, period: float, callback: Callable[[], None], sim: bool) -> None:
        self.period, self.callback, self.sim = period, callback, sim
        self.next_due: float | None = None
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True

    def run_if_due(self, now: float) -> None:
        if self.next_due is None or now < self.next_due - 2 * self.period:
            self.next_due = now + self.period  # first tick, or the clock went back (a replay loop)
            return
        if now >= self.next_due:
            self.next_due += self.period
            if self.next_due <= now:  # fell more than a period behind: skip, do not burst
                self.next_due = now + self.period
            self.callback()


class Node:
    """One participant of the graph. ``Node("camera")``; see docs/contracts.md for the API.

    ``environ`` is where the launcher's variables are read (default ``os.environ``):
    EGOSEEK_HUB, EGOSEEK_NODE_NAME (overrides ``name``), EGOSEEK_PARAMS, EGOSEEK_REMAP,
    EGOSEEK_USE_SIM_TIME, EGOSEEK_QUEUES, and for tcp EGOSEEK_KEYS, EGOSEEK_INSECURE,
    EGOSEEK_BIND, EGOSEEK_HOST (:mod:`egoseek.runtime.security`). ``handle_signals`` makes
    SIGINT/SIGTERM shut the node down (only possible in the main thread).
    """

    def __init__(
        self,
        name: str,
        *,
        environ: Mapping[str, str] | None = None,
        handle_signals: bool = True,
    ) -> None:
        config = NodeConfig.from_environ(environ)
        self.name = config.name or name
        self.address = parse_hub_address(config.hub)
        self._params, self._remap = config.params, config.remap
        self.log = logging.getLogger(self.name)
        configure_logging()
        self._hwm = config.hwm
        self._context = zmq.Context.instance()
        self.transport = Transport.from_environ(self.address, environ, self.log)
        self._registry = RegistryClient(self.address, self._context, self.transport)
        self._registry.on_push = lambda push: self._receiver.follow(_peer_keys(push))
        self._pub, self.endpoint = self._bound_publisher()
        self._pub_lock = threading.Lock()
        self._sub = self._socket(zmq.SUB)
        # the hub's proxy: non-Node publishers
        self.transport.connect_hub(self._sub, self.address.subscribe)
        self._stopping = threading.Event()
        self._receiver = Receiver(
            self._sub, self.transport, self.log, self._stopping, self._wake_spin, self.name
        )
        self._queue_overrides = {
            self.resolve(topic): QueuePolicy.parse(policy)
            for topic, policy in config.queues.items()
        }
        self._token = secrets.token_hex(16)  # proves to the hub that this node owns its name
        self._servers: dict[zmq.Socket, ServiceServer] = {}
        self._clients: list[Client] = []
        self._timers: list[Timer] = []
        self._info_lock = threading.Lock()
        self._publishes: dict[str, list[str]] = {}
        self._subscribes: dict[str, list[str]] = {}
        self._subscribes_all = False
        self._unique = itertools.count()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        self._poller = zmq.Poller()
        self._poller.register(self._sub, zmq.POLLIN)
        self._poller.register(self._wake_r, zmq.POLLIN)
        self._closed = False
        self._spinning = False
        self._sim_now = 0.0
        self._registry_wake = threading.Event()  # set: (re-)register with the hub now
        self.use_sim_time = self.param("use_sim_time", False) or config.use_sim_time
        if self.use_sim_time:
            self.subscribe("/clock", Clock, self._on_clock)
        self._heartbeat = threading.Thread(
            target=self._heartbeat_loop, name=f"{self.name}-heartbeat", daemon=True
        )
        self._heartbeat.start()
        self._rosout = attach_rosout(self) if config.rosout else None  # the launcher's nodes
        LIVE_NODES.add(self)
        if handle_signals and threading.current_thread() is threading.main_thread():
            install_signal_handlers()

    def _socket(self, kind: int) -> zmq.Socket:
        sock = self._context.socket(kind)
        sock.linger = 0 if kind == zmq.SUB else 200  # let the last messages out on close
        sock.sndhwm = sock.rcvhwm = self._hwm
        return sock

    def _bound_publisher(self) -> tuple[zmq.Socket, str]:
        """This node's one PUB socket, bound at its own endpoint: subscribers connect to it
        directly (the hub tells them where), so messages make one hop, not two."""
        sock = self._socket(zmq.PUB)
        return sock, self.transport.bind(sock, f"pub-{os.getpid()}-{id(self):x}")

    # -- names, parameters, time ----------------------------------------------------------

    def resolve(self, name: str) -> str:
        """A topic or service name after this node's remaps."""
        if not isinstance(name, str) or not name or any(c.isspace() for c in name):
            raise ValueError(f"bad topic/service name {name!r}: use e.g. 'camera/depth'")
        return self._remap.get(name, name)

    def param(self, name: str, default: Any = None) -> Any:
        """The launch file's value of ``name``, type-checked against ``default``."""
        if name not in self._params:
            return default
        return check_param(self.name, name, default, self._params[name])

    def params(self, declared: type[P]) -> P:
        """Every parameter the node declares (a ``Params`` dataclass, runtime/node_params.py),
        each the launch file's value, type-checked, or its default; a given name ``declared``
        lacks is a ParamError (a typo would otherwise leave the default in force unseen)."""
        return read_params(declared, self._params, self.param)

    def now(self) -> float:
        """Seconds: wall time, or the last /clock stamp (0.0 before one) with use_sim_time."""
        return self._sim_now if self.use_sim_time else time.time()

    def _on_clock(self, msg: Clock) -> None:
        self._sim_now = msg.stamp

    # -- topics -------------------------------------------------------------------------

    def publisher(self, topic: str, msg_type: type) -> Publisher:
        topic = self.resolve(topic)
        self._note("publishes", topic, msg_type)
        return Publisher(self._send, topic, msg_type, self.name)

    def _send(self, frames: list) -> None:
        with self._pub_lock:
            send_parts(self._pub, frames)

    def publish_raw(self, topic: str, header: Any, body: bytes, frames: list = ()) -> None:
        """Send an already encoded message (the log player does): ``header`` is a codec Header."""
        topic = self.resolve(topic)
        if topic not in self._publishes:
            with self._info_lock:
                self._publishes[topic] = [header.type, header.hash]
            self._registry_wake.set()
        self._send([topic.encode(), header.pack(), body, *frames])

    def subscribe(
        self, topic: str, msg_type: type, callback: Callable[[Any], None], queue: Any = None
    ) -> Subscription:
        """Call ``callback(msg)`` in spin()'s thread for each ``msg_type`` message on ``topic``.

        ``queue`` is the subscription's queue policy (:class:`QueuePolicy`, ``"latest"``, a
        number of messages, or ``{"keep_last": N, "max_bytes": SIZE}``); the default is the
        message type's (``latest`` for DepthImage, else keep_last 10), and a launch file's
        ``queues:`` (EGOSEEK_QUEUES) overrides both."""
        topic = self.resolve(topic)
        sub = Subscription(topic, msg_type, callback, self._policy(topic, msg_type, queue))
        self._receiver.add(sub, topic.encode())
        self._note("subscribes", topic, msg_type)
        return sub

    def subscribe_raw(
        self, topic: str | None, callback: RawCallback, queue: Any = None
    ) -> Subscription:
        """``callback(topic, header, body, frames)`` for every message on ``topic`` (``None``:
        every topic), undecoded: ``header`` is a codec Header, ``body`` and ``frames`` are
        memoryviews valid during the call (``bytes(...)`` them to keep). The recorder uses it.
        ``queue`` as for :meth:`subscribe` (default keep_last 10)."""
        resolved = None if topic is None else self.resolve(topic)
        sub = Subscription(resolved, None, callback, self._policy(resolved, None, queue))
        self._receiver.add(sub, b"" if resolved is None else resolved.encode())
        with self._info_lock:
            if resolved is None:
                self._subscribes_all = True
            else:
                self._subscribes.setdefault(resolved, ["*", ""])
        self._registry_wake.set()
        return sub

    def _policy(self, topic: str | None, msg_type: type | None, queue: Any) -> QueuePolicy:
        override = self._queue_overrides.get(topic or "*")
        if override is not None:
            return override
        return QueuePolicy.parse(queue, default_policy(msg_type))

    def stats(self) -> dict[str, Any]:
        """Counters of every subscription's queue, of dropped malformed messages and of each
        service: what ``egoseek node list --json`` shows."""
        return {
            **self._receiver.stats(),
            "services": {s.name: s.stats() for s in list(self._servers.values())},
        }

    def _note(self, role: str, topic: str, msg_type: type) -> None:
        with self._info_lock:
            getattr(self, f"_{role}")[topic] = [msg_type.TYPE, msg_type.SCHEMA_HASH]
        self._registry_wake.set()

    # -- services and timers --------------------------------------------------------------

    def service(
        self, name: str, request_type: type, reply_type: type, handler: Callable[[Any], Any]
    ) -> ServiceServer:
        """Serve ``name``: ``handler(request) -> reply`` runs in spin()'s thread."""
        name = self.resolve(name)
        unique = f"{os.getpid()}-{next(self._unique)}"
        server = ServiceServer(
            self._context, self.transport, name, unique, request_type, reply_type, handler,
            self.name, self.log,
        )  # fmt: skip
        self._servers[server.socket] = server
        self._poller.register(server.socket, zmq.POLLIN)
        self._registry_wake.set()
        return server

    def client(self, name: str, request_type: type, reply_type: type) -> Client:
        """A caller of service ``name``: ``client.call(request, timeout=2.0) -> reply``."""
        client = Client(
            self._context, self._registry, self.resolve(name), request_type, reply_type, self.name
        )
        self._clients.append(client)
        return client

    def timer(self, hz: float, callback: Callable[[], None]) -> Timer:
        """Call ``callback()`` at ``hz`` in spin()'s thread (on /clock time with use_sim_time)."""
        if hz <= 0:
            raise ValueError(f"timer rate must be > 0 Hz, got {hz}")
        timer = Timer(1.0 / hz, callback, self.use_sim_time)
        self._timers.append(timer)
        return timer

    # -- the loop -----------------------------------------------------------------------

    def ok(self) -> bool:
        """False once shutdown was asked for (a signal, or :meth:`shutdown`)."""
        return not self._stopping.is_set()

    def spin(self) -> None:
        """Run callbacks, timers and services until SIGINT/SIGTERM or shutdown(); then close."""
        self._spinning = True
        try:
            while not self._stopping.is_set():
                self.spin_once(0.2)
        finally:
            self._spinning = False
            self.close()

    def spin_until(self, done: Callable[[], bool], timeout: float) -> bool:
        """Spin until ``done()`` is true (returns True) or ``timeout`` seconds pass (False)."""
        deadline = time.monotonic() + timeout
        while not done():
            remaining = deadline - time.monotonic()
            if remaining <= 0 or self._stopping.is_set():
                return done()
            self.spin_once(min(remaining, 0.05))
        return True

    def spin_once(self, timeout: float = 0.0) -> None:
        """Wait up to ``timeout`` s for work, do what is ready, run due timers. The wait holds
        the SUB socket; callbacks run without it (the guard thread's chance to drain it)."""
        receiver, ready = self._receiver, []
        with receiver.lock:
            if receiver.peers_changed:
                receiver.connect_peers()
            timers = [t for t in self._timers if not t.cancelled] if self._timers else ()
            wall_due = [t.next_due for t in timers if not t.sim and t.next_due is not None]
            if wall_due:
                timeout = min(timeout, max(0.0, min(wall_due) - time.monotonic()))
            if receiver.inbox.pending:
                timeout = 0.0
            for sock, _ in self._poller.poll(math.ceil(timeout * 1000)):
                if sock is self._sub:
                    receiver.drain()
                elif sock == self._wake_r:
                    _drain_pipe(self._wake_r)
                else:
                    ready.append(self._servers[sock])
        for server in ready:
            receiver.run_user(server.serve)
        receiver.deliver_queued()
        if timers:
            wall, sim = time.monotonic(), self.now()
            for timer in timers:
                receiver.run_user(timer.run_if_due, sim if timer.sim else wall)

    def shutdown(self) -> None:
        """Ask spin() to return (safe from any thread and from signal handlers)."""
        self._stopping.set()
        try:
            os.write(self._wake_w, b"x")
        except (BlockingIOError, OSError):
            pass

    def close(self) -> None:
        """Tell the hub we are leaving and close every socket (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._rosout is not None:
            self.log.removeHandler(self._rosout)
        self._stopping.set()
        self._registry_wake.set()
        self._heartbeat.join(timeout=2.0)
        self._receiver.close()
        try:
            self._registry.request(
                "unregister", timeout=0.3, name=self.name, pid=os.getpid(), token=self._token
            )
        except (HubUnavailable, RuntimeError):
            pass  # the hub will drop us when our heartbeats stop
        for client in self._clients:
            client.close()
        for server in self._servers.values():
            server.close()
        self._registry.close()
        self._pub.close()
        self._sub.close()
        if self.endpoint.startswith("ipc://"):  # libzmq may leave the socket file behind
            Path(self.endpoint[len("ipc://") :]).unlink(missing_ok=True)
        os.close(self._wake_r)
        os.close(self._wake_w)
        LIVE_NODES.discard(self)

    def __enter__(self) -> Node:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def graph(self, timeout: float = 1.0) -> dict:
        """:func:`graph_info` of this node's hub."""
        return graph_info(self.address, timeout)

    # -- registration ---------------------------------------------------------------------

    def describe(self) -> dict[str, Any]:
        """What the hub records for this node."""
        with self._info_lock:
            return {
                "name": self.name,
                "pid": os.getpid(),
                "endpoint": self.endpoint,
                "key": self.transport.public_key,
                "host": socket.gethostname(),
                "publishes": dict(self._publishes),
                "subscribes": dict(self._subscribes),
                "subscribes_all": self._subscribes_all,
                "services": {s.name: s.spec() for s in list(self._servers.values())},
            }

    def _heartbeat_loop(self) -> None:
        """Register, then heartbeat; register again whenever the hub does not know us
        (it was restarted) or our publications/subscriptions/services changed."""
        registered, warned = False, ""
        stats_due, last_stats = 0.0, None
        while not self._stopping.is_set():
            changed = self._registry_wake.is_set()
            self._registry_wake.clear()
            try:
                if changed or not registered:
                    reply = self._registry.request(
                        "register", node=self.describe(), token=self._token
                    )
                    registered = True
                else:
                    extra = {}
                    if time.monotonic() >= stats_due:
                        stats = self.stats()
                        if stats != last_stats:
                            extra["stats"] = last_stats = stats
                        stats_due = time.monotonic() + STATS_PERIOD
                    reply = self._registry.request(
                        "heartbeat", name=self.name, pid=os.getpid(), token=self._token, **extra
                    )
                    registered = reply.get("known") is True
                    if not registered:
                        last_stats = None  # a new hub has none of them
                        continue  # re-register right away
                self._receiver.follow(_peer_keys(reply))
                if warned:
                    self.log.info(
                        "hub at %s is back" if warned == "hub" else "registered as %r at last",
                        self.address if warned == "hub" else self.name,
                    )
                    warned = ""
            except HubUnavailable as exc:
                registered = False
                if not warned:
                    self.log.warning("%s; will keep trying", exc)
                    warned = "hub"
            except RuntimeError as exc:  # the hub refused us (a name another node owns)
                registered = False
                if warned != "refused":
                    self.log.warning("%s; will keep trying", exc)
                    warned = "refused"
            self._receiver.retry_follow()  # a connect that had to wait for the spin thread
            deadline = time.monotonic() + HEARTBEAT_PERIOD
            while not self._registry_wake.is_set():  # meanwhile, take the hub's pushes
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self._registry.listen(min(remaining, 0.05))

    def _wake_spin(self) -> None:
        try:
            os.write(self._wake_w, b"p")
        except (BlockingIOError, OSError):
            pass


def _peer_keys(reply: dict) -> dict[str, str]:
    """The hub's ``peers``, ``[[endpoint, CURVE key], ...]``, as ``{endpoint: key}`` (the key
    is "" without CURVE); an entry that is not an endpoint and a key is left out."""
    peers = reply.get("peers")
    if not isinstance(peers, list):
        return {}
    return {
        p[0]: p[1]
        for p in peers
        if isinstance(p, list) and len(p) == 2 and all(type(x) is str for x in p)
        and p[0].startswith(("ipc://", "tcp://"))
    }  # fmt: skip


def _drain_pipe(fd: int) -> None:
    try:
        os.read(fd, 4096)
    except BlockingIOError:
        pass
