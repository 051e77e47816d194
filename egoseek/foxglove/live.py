"""Foxglove live: the running graph (the bridge node) or a log (``egoseek play --foxglove``) on
the foxglove-sdk's WebSocket server, converted by :mod:`egoseek.foxglove.convert`.

The bridge never slows the graph. Its subscription callbacks only keep the newest message of
each topic (a message superseded before it was sent is dropped and counted; log records queue
up to ``max_logs``); a timer converts and sends what is pending at most ``rate`` times a
second, and only for channels a client is subscribed to, so an absent viewer costs the
receiving alone. The SDK's ``log`` never blocks: a client that reads slower than that loses
the oldest messages of its own queue (``backlog`` messages long), which the SDK reports as
"outbox ... full". The server binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

import foxglove
from foxglove.websocket import Capability, ServerListener

from egoseek.logs.writer import stamp_to_ns
from egoseek.messages import DecodeError, EpisodeStatus, Header, message_type
from egoseek.messages.codec import decode, join

from .convert import SOURCES, Converter, Output, load_scene_mesh, scene_output, scene_source
from .sink import FoxgloveSink

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
DEFAULT_BACKLOG = 256  # messages queued per client before the oldest are dropped


class ServeError(RuntimeError):
    """The server could not start (a port in use, a bad host); the message is one line."""


class Watchers(ServerListener):
    """What the server's clients subscribe to (the SDK calls this from its own threads)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.subscriptions = 0
        self.subscribed = threading.Event()  # set at the first subscription
        self.scene_wanted = threading.Event()  # a client (re)subscribed to /scene/home

    def on_subscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.subscriptions += 1
        self.subscribed.set()
        if channel.topic == "/scene/home":
            self.scene_wanted.set()

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        with self.lock:
            self.subscriptions = max(0, self.subscriptions - 1)


def serve(
    context: foxglove.Context,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    backlog: int = DEFAULT_BACKLOG,
    time_capability: bool = False,
) -> tuple[Any, Watchers]:
    """Start the SDK's WebSocket server for ``context``; ServeError names what went wrong."""
    watchers = Watchers()
    try:
        server = foxglove.start_server(
            name="egoseek", host=host, port=port, context=context, server_listener=watchers,
            message_backlog_size=backlog,
            capabilities=[Capability.Time] if time_capability else None,
        )  # fmt: skip
    except (RuntimeError, OverflowError, TypeError) as exc:
        text = str(exc).removeprefix("FoxgloveError: ")
        if "in use" in text:
            raise ServeError(
                f"port {port} on {host} is already in use (another Foxglove bridge, or "
                "`egoseek play --foxglove`?): choose another port"
            ) from None
        raise ServeError(f"cannot serve Foxglove on {host}:{port}: {text}") from None
    return server, watchers


def url(host: str, port: int) -> str:
    """The address to open in Foxglove."""
    return f"ws://{'localhost' if host in ('127.0.0.1', 'localhost', '::1') else host}:{port}"


# -- the bridge ---------------------------------------------------------------------------------


@dataclasses.dataclass
class BridgeStats:
    received: int = 0
    sent: int = 0  # Foxglove messages handed to the server
    dropped: dict[str, int] = dataclasses.field(default_factory=dict)  # superseded, per topic
    bad: dict[str, int] = dataclasses.field(default_factory=dict)  # refused by the conversions

    def line(self, subscriptions: int) -> str:
        dropped = sum(self.dropped.values())
        where = ", ".join(f"{t} {n}" for t, n in sorted(self.dropped.items()))
        text = (f"received {self.received}, sent {self.sent} Foxglove messages to "
                f"{subscriptions} subscriptions; dropped {dropped} superseded")  # fmt: skip
        text += f" ({where})" if dropped else ""
        if self.bad:
            text += "; refused " + ", ".join(f"{t} {n}" for t, n in sorted(self.bad.items()))
        return text


class Bridge:
    """The newest message of each topic -> the server (see the module docstring).

    ``take(topic, msg)`` from the subscription callbacks, ``flush()`` from a timer; both in the
    node's spin thread. The home's mesh is built (in a thread of its own) from the first
    ``episode/status`` and sent again whenever a client subscribes to ``/scene/home``.
    """

    def __init__(self, sink: FoxgloveSink, watchers: Watchers, log: Any, max_logs: int = 200):
        self.sink, self.watchers, self.log = sink, watchers, log
        self.converter = Converter()
        self.stats = BridgeStats()
        self._pending: dict[str, tuple[Any, int]] = {}
        self._logs: deque = deque()
        self.max_logs = max_logs
        self._scene: Output | None = None
        self._scene_asked = False
        self._warned: set[str] = set()

    def take(self, topic: str, msg: Any) -> None:
        now = time.time_ns()
        self.stats.received += 1
        if topic == "rosout":
            if len(self._logs) >= self.max_logs:
                self._logs.popleft()
                self._count(self.stats.dropped, topic)
            self._logs.append((msg, now))
            return
        if topic in self._pending:
            self._count(self.stats.dropped, topic)
        self._pending[topic] = (msg, now)
        if topic == "episode/status" and not self._scene_asked:
            self._scene_asked = True
            threading.Thread(target=self._build_scene, args=(msg, now), daemon=True).start()

    def flush(self) -> None:
        if self._scene is not None and self.watchers.scene_wanted.is_set():
            self.watchers.scene_wanted.clear()
            self._send(self._scene)
        pending, self._pending = self._pending, {}
        logs, self._logs = self._logs, deque()
        for topic, (msg, now) in [*pending.items(), *(("rosout", item) for item in logs)]:
            try:
                outputs = self.converter.convert(topic, msg, now, self.sink.wanted)
            except ValueError as exc:
                self._count(self.stats.bad, topic)
                if topic not in self._warned:  # once per topic: the stats line counts the rest
                    self._warned.add(topic)
                    self.log.warning("not shown: a %s message (%s)", topic, exc)
                continue
            for out in outputs:
                self._send(out)

    def _send(self, out: Output) -> None:
        self.sink.log(out)
        self.stats.sent += 1

    def _build_scene(self, status: EpisodeStatus, now: int) -> None:
        where = scene_source(status)
        if where is None:
            self.log.warning("episode/status names no scene: the 3D view has no home")
            return
        try:
            self._scene = scene_output(load_scene_mesh(where), now, status.scene)
        except Exception as exc:  # a mesh file that moved, say: everything else still shows
            self.log.warning("cannot build the scene %s: %s", where[1], exc)
            return
        self.watchers.scene_wanted.set()  # send it with the next flush

    @staticmethod
    def _count(counts: dict[str, int], topic: str) -> None:
        counts[topic] = counts.get(topic, 0) + 1


def run_bridge(
    node: Any,
    host: str = DEFAULT_HOST,
    port: int = DEFAULT_PORT,
    rate: float = 30.0,
    backlog: int = DEFAULT_BACKLOG,
    stats_period: float = 10.0,
) -> BridgeStats:
    """Subscribe ``node`` to the converted topics, serve them until the node is shut down."""
    context = foxglove.Context()
    server, watchers = serve(context, host, port, backlog)  # ServeError: before subscribing
    bridge = Bridge(FoxgloveSink(context, eager=True), watchers, node.log)
    for topic, cls in SOURCES.items():
        node.subscribe(topic, cls, lambda msg, topic=topic: bridge.take(topic, msg))
    node.timer(rate, bridge.flush)
    last = [None]

    def report() -> None:
        line = bridge.stats.line(watchers.subscriptions)
        if line != last[0]:
            node.log.info("%s", line)
            last[0] = line

    if stats_period > 0:
        node.timer(1.0 / stats_period, report)
    node.log.info("Foxglove: open %s (layout: %s)", url(host, port), layout_hint())
    try:
        node.spin()
    finally:
        server.stop()
    node.log.info("stopped: %s", bridge.stats.line(watchers.subscriptions))
    return bridge.stats


def layout_hint() -> str:
    from .layout import LAYOUT_PATH

    return str(LAYOUT_PATH)


# -- a log, played to Foxglove -----------------------------------------------------------------


class LogToFoxglove:
    """A :class:`egoseek.logs.Player` ``publish`` that converts each message and sends it to
    the server: the converted topics as Foxglove schemas, every other topic raw, each only
    while a client is subscribed to it. Log times are the recorded ones (the publish times the
    player gives), and the server's time (Foxglove's "now") follows them. ``scene`` (an Output
    of :func:`scene_output`) goes out first, and again whenever a client subscribes to it."""

    def __init__(
        self, sink: FoxgloveSink, server: Any, watchers: Watchers, scene: Output | None = None
    ) -> None:
        self.sink, self.server, self.watchers, self.scene = sink, server, watchers, scene
        self.converter = Converter()
        self.sent = 0
        self.bad: dict[str, int] = {}
        self._next_time = 0.0
        self._scene_sent = False

    def __call__(self, topic: str, header: Header, body: bytes, arrays: list) -> None:
        log_time = stamp_to_ns(header.stamp)
        if time.monotonic() >= self._next_time:
            self.server.broadcast_time(log_time)
            self._next_time = time.monotonic() + 0.05
        if self.scene is not None and (not self._scene_sent or self.watchers.scene_wanted.is_set()):
            self.watchers.scene_wanted.clear()
            self._scene_sent = True
            self.sink.log(Output(self.scene.topic, self.scene.message, log_time))
            self.sent += 1
        expected = SOURCES.get(topic)
        if expected is None or header.type != expected.TYPE:
            self._raw(topic, header, body, arrays, log_time)
            return
        try:
            msg = decode(message_type(header.type), body, arrays)
            outputs = self.converter.convert(topic, msg, log_time, self.sink.wanted)
        except (DecodeError, KeyError, ValueError):
            self.bad[topic] = self.bad.get(topic, 0) + 1
            return
        for out in outputs:
            self.sink.log(out)
            self.sent += 1

    def _raw(self, topic: str, header: Header, body: bytes, arrays: list, log_time: int) -> None:
        if self.sink.raw_wanted(topic, header.type, header.hash):
            self.sink.log_raw(topic, header.type, header.hash, join(body, arrays), log_time)
            self.sent += 1


def wait_for_client(watchers: Watchers, stop: threading.Event, say: Callable[[str], None]) -> bool:
    """Block until a client subscribes to something (True) or ``stop`` is set (False)."""
    say("waiting for a Foxglove client (Ctrl-C to stop)")
    while not stop.is_set():
        if watchers.subscribed.wait(0.1):
            return True
    return False
