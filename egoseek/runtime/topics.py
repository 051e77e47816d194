"""Topics on the wire: publishers, typed and raw subscriptions, and rejecting bad messages.

A topic message is the multipart ``[topic, header, body, *arrays]`` of
:mod:`egoseek.messages.codec`. Publishing sends the arrays' memory without copying it
(pyzmq copies frames under its 64 KiB ``copy_threshold`` itself, which is faster for small
ones); receiving uses ``copy=False`` so big arrays become numpy views on ZeroMQ's buffers.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import msgpack
import zmq

from egoseek.messages import DecodeError, Header, Message, check_header
from egoseek.messages.codec import decode, encode

from .queues import QueuePolicy, SubscriptionQueue, default_policy

RawCallback = Callable[[str, Header, memoryview, list], None]
_SNDMORE = int(zmq.SNDMORE)  # a plain int: enum arithmetic costs a microsecond a part


def send_parts(sock: zmq.Socket, parts: list) -> None:
    """``send_multipart`` without its per-part overhead: topic, header and body (small) are
    copied, the array frames go zero-copy (pyzmq still copies those under copy_threshold)."""
    last = len(parts) - 1
    for i, part in enumerate(parts):
        sock.send(part, _SNDMORE if i < last else 0, copy=i < 3)


def recv_parts(sock: zmq.Socket) -> list:
    """One multipart message: the first three parts as bytes, array parts as zmq.Frames
    (zero-copy views on ZeroMQ's buffers). ``Frame.more`` is read instead of asking the
    socket for RCVMORE after every part: a getsockopt costs more than the Frame."""
    frame = sock.recv(0, False)
    frames = [frame]
    while frame.more:
        frame = sock.recv(0, False)
        frames.append(frame)
    return [f.bytes for f in frames[:3]] + frames[3:]


class RateLimitedLog:
    """Logs the first of a kind of problem at once, then at most once per ``period`` seconds.

    Keys name the kind of problem (topic, field, type); since a sender chooses what it sends,
    at most ``max_keys`` new kinds are logged per period, and the rest are summed into one
    line, so a flood of distinct bad messages cannot flood the log either.
    """

    def __init__(self, log: logging.Logger, period: float = 5.0, max_keys: int = 20) -> None:
        self.log, self.period, self.max_keys = log, period, max_keys
        self._last: dict[Any, float] = {}
        self._suppressed: dict[Any, int] = {}

    def warning(self, key: Any, text: str, exc_info: bool = False) -> None:
        now = time.monotonic()
        last = self._last.get(key)
        if last is None and len(self._last) >= self.max_keys:
            self._forget(now)
            if len(self._last) >= self.max_keys:
                key, text = "(other kinds)", "dropped more bad messages of other kinds"
                last = self._last.get(key)
        if last is not None and now - last < self.period:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            return
        count = self._suppressed.pop(key, 0)
        self._last[key] = now
        more = f" ({count} more like it in the last {now - last:.0f} s)" if count else ""
        self.log.warning("%s%s", text, more, exc_info=exc_info)

    def _forget(self, now: float) -> None:
        for key, when in list(self._last.items()):
            if now - when >= self.period and not self._suppressed.get(key):
                del self._last[key]


class Publisher:
    """Publishes messages of one type on one topic; made by ``node.publisher(topic, Type)``."""

    def __init__(self, send: Callable[[list], None], topic: str, msg_type: type, sender: str):
        self.topic, self.msg_type = topic, msg_type
        self._send, self._topic_frame = send, topic.encode()
        self._header_fields = {"type": msg_type.TYPE, "hash": msg_type.SCHEMA_HASH}
        self._sender = sender
        self._seq = itertools.count()

    def publish(self, msg: Message) -> None:
        if type(msg) is not self.msg_type:
            raise TypeError(
                f"publisher of {self.topic!r} sends {self.msg_type.TYPE}, got {type(msg).__name__}"
            )
        body, frames = encode(msg)
        # the header packed by hand: same map as codec.Header.pack, without dataclass overhead
        header = msgpack.packb(
            {
                **self._header_fields,
                "seq": next(self._seq),
                "stamp": time.time(),
                "sender": self._sender,
            }
        )
        self._send([self._topic_frame, header, body, *frames])


class Subscription:
    """One callback on one topic, with its own bounded queue (:mod:`egoseek.runtime.queues`).

    ``msg_type`` None is a raw subscription: ``callback(topic, header, body, frames)`` gets the
    message undecoded (``topic`` None in :meth:`Node.subscribe_raw` is every topic)."""

    def __init__(
        self,
        topic: str | None,
        msg_type: type | None,
        callback: Callable[..., None],
        policy: QueuePolicy | None = None,
    ) -> None:
        self.topic, self.msg_type, self.callback = topic, msg_type, callback
        self.queue = SubscriptionQueue(policy or default_policy(msg_type))

    def stats(self) -> dict[str, Any]:
        """The queue's counters, with the topic and the type (``*`` for raw)."""
        type_name = self.msg_type.TYPE if self.msg_type is not None else "*"
        return {"topic": self.topic if self.topic is not None else "*", "type": type_name,
                **self.queue.stats()}  # fmt: skip


MAX_TOPIC_LEN = 256


def topic_name(frame: bytes) -> str:
    """The topic frame as a name; ValueError when it is not one (not UTF-8, spaces, too long)."""
    if len(frame) > MAX_TOPIC_LEN:
        raise ValueError(f"a topic frame of {len(frame)} bytes is not a topic name")
    try:
        name = frame.decode()
    except UnicodeDecodeError:
        raise ValueError(f"topic {frame[:40]!r} is not UTF-8 text") from None
    if not name or not name.isprintable() or any(c.isspace() for c in name):
        raise ValueError(f"topic {name[:40]!r} is not a topic name (empty, spaces or control)")
    return name


class Dispatcher:
    """Checks and decodes received messages and calls their subscriptions; survives every
    kind of bad message: each is dropped with one rate-limited log line and counted (the
    subscription's ``dropped_bad``)."""

    def __init__(self, log: logging.Logger) -> None:
        self.typed: dict[bytes, list[Subscription]] = {}
        self.raw: dict[bytes, list[Subscription]] = {}  # b"" = every topic
        self.problems = RateLimitedLog(log)
        self.log = log
        self.lock = threading.Lock()  # callbacks may be added from another thread

    def dispatch(self, frames: list) -> None:
        """Deliver one multipart straight away to every subscription of its topic (no queue:
        a test or a benchmark's direct path). ``frames`` as :func:`recv_parts` returns them."""
        if len(frames) < 3:
            self.malformed(len(frames))
            return
        subs = self.typed.get(frames[0], []) + self.raw.get(frames[0], []) + self.raw.get(b"", [])
        for sub in subs:
            prepared = self.prepare(sub, frames)
            if prepared is not None:
                self.call(sub, prepared[0])

    def malformed(self, count: int) -> None:
        self.problems.warning(
            ("frames", min(count, 3)),
            f"dropped a malformed message: {count} frame(s), need topic, header and body",
        )

    def prepare(self, sub: Subscription, frames: list) -> tuple[tuple, float] | None:
        """Check and decode one received multipart for ``sub``: ``(callback arguments, the
        sender's stamp)``, or None after counting and logging why it was dropped. Done when
        a message arrives, before it is queued, so a bad message never takes a good one's
        place in a queue."""
        try:
            header = Header.unpack(frames[1])
        except DecodeError as exc:
            sub.queue.dropped_bad += 1
            self.problems.warning(
                (sub.topic, "header"),
                f"dropped a malformed message on {_shown(frames[0])}: the header frame is not an "
                f"egoseek header ({str(exc).removeprefix('malformed header frame: ')}); is the "
                "sender an egoseek node?",
            )
            return None
        if sub.msg_type is None:
            return self._prepare_raw(sub, frames, header)
        cls = sub.msg_type
        if header.type != cls.TYPE or header.hash != cls.SCHEMA_HASH:
            sub.queue.dropped_bad += 1
            try:
                check_header(header, cls)
            except DecodeError as exc:
                self.problems.warning(
                    (sub.topic, "type", header.type, header.hash),
                    f"dropped a message on {sub.topic!r}: {exc}",
                )
            return None
        try:
            msg = decode(cls, frames[2], frames[3:])
        except DecodeError as exc:
            sub.queue.dropped_bad += 1
            self.problems.warning(
                (sub.topic, "body"),
                f"dropped a message on {sub.topic!r} from {header.sender or 'unknown'}: {exc}",
            )
            return None
        return (msg,), header.stamp

    def _prepare_raw(self, sub: Subscription, frames: list, header: Header) -> tuple | None:
        try:
            topic = topic_name(frames[0])
        except ValueError as exc:
            sub.queue.dropped_bad += 1
            self.problems.warning(("topic", sub.topic), f"dropped a message: {exc}")
            return None
        body, arrays = memoryview(frames[2]), [_buffer(f) for f in frames[3:]]
        return (topic, header, body, arrays), header.stamp

    def call(self, sub: Subscription, args: tuple) -> None:
        """``sub``'s callback with prepared arguments; an exception is logged, not raised."""
        try:
            sub.callback(*args)
        except Exception:  # a failing callback must not stop the node receiving
            self.problems.warning(
                (sub.topic, "callback"), f"callback for {sub.topic or 'every topic'!r} raised", True
            )


def _buffer(frame: Any) -> memoryview:
    return frame.buffer if hasattr(frame, "buffer") else memoryview(frame)


def _shown(topic_frame: bytes) -> str:
    return repr(topic_frame[:60].decode(errors="replace"))
