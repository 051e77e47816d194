"""Per-subscription queues: how many messages (and bytes) a subscriber holds, and what it drops.

Like a ROS 2 QoS history, every subscription has its own queue policy: ``keep_last: N``
messages and at most ``max_bytes`` bytes (a queue always keeps the newest message, however
big). A node moves every message off its socket into these queues as soon as it arrives, also
while one of its callbacks is busy (a guard thread takes over the socket then), and drops the
*oldest* message of a full queue. So a slow subscriber acts on data at most its queue old,
holds at most its queue in memory, and counts every drop; fast subscribers never wait for it.

Defaults: a message class may name its own (``QUEUE = "latest"`` on ``egoseek/DepthImage``:
a frame is worth only while it is new, to a live controller); otherwise ``keep_last: 10`` and
64 MiB. A subscriber that must act on *every* message, not the newest, says so where it
subscribes with :data:`EVERY_MESSAGE` (the policy node pairs each frame with its pose; a test or
bench that counts what arrives), or a deeper queue of its own (the recorder).
"""

from __future__ import annotations

import dataclasses
import re
import time
from collections import deque
from collections.abc import Callable
from typing import Any

DEFAULT_KEEP_LAST = 10
DEFAULT_MAX_BYTES = 64 * 2**20
_SIZE = re.compile(r"\s*(\d+(?:\.\d+)?)\s*(B|KB|KiB|MB|MiB|GB|GiB)?\s*", re.IGNORECASE)
_UNITS = {"b": 1, "kb": 1e3, "kib": 2**10, "mb": 1e6, "mib": 2**20, "gb": 1e9, "gib": 2**30}
POLICY_HELP = (
    'use "latest", a number of messages (keep_last), or '
    "{keep_last: N, max_bytes: SIZE} with SIZE e.g. 8MiB"
)


class QueueError(ValueError):
    """A queue policy that cannot be used; the message says what to write instead."""


@dataclasses.dataclass(frozen=True)
class QueuePolicy:
    """Keep the last ``keep_last`` messages, and no more than ``max_bytes`` of them."""

    keep_last: int = DEFAULT_KEEP_LAST
    max_bytes: int = DEFAULT_MAX_BYTES

    def __post_init__(self) -> None:
        for name in ("keep_last", "max_bytes"):
            value = getattr(self, name)
            if type(value) is not int or value < 1:
                raise QueueError(f"queue {name} must be an integer >= 1, got {value!r}")

    @classmethod
    def parse(cls, value: Any, default: QueuePolicy | None = None) -> QueuePolicy:
        """``None`` (the default), ``"latest"``, ``N`` (keep_last), ``"keep_last: N"``, or a
        mapping ``{"keep_last": N, "max_bytes": SIZE}``; raises QueueError otherwise."""
        base = default or cls()
        if value is None:
            return base
        if isinstance(value, QueuePolicy):
            return value
        if isinstance(value, bool):
            raise QueueError(f"queue {value!r} is not a policy: {POLICY_HELP}")
        if isinstance(value, int):
            return cls(value, base.max_bytes)
        if isinstance(value, str):
            word = value.strip().lower()
            if word == "latest":
                return cls(1, base.max_bytes)
            match = re.fullmatch(r"keep_last\s*[:=]?\s*(\d+)", word)
            if match:
                return cls(int(match.group(1)), base.max_bytes)
            raise QueueError(f"queue {value!r} is not a policy: {POLICY_HELP}")
        if isinstance(value, dict):
            unknown = set(value) - {"keep_last", "max_bytes", "latest"}
            if unknown:
                raise QueueError(
                    f"queue has unknown key(s) {sorted(map(str, unknown))}: {POLICY_HELP}"
                )
            keep = 1 if value.get("latest") is True else value.get("keep_last", base.keep_last)
            size = parse_size(value.get("max_bytes", base.max_bytes))
            return cls(keep, size)
        raise QueueError(f"queue {value!r} is not a policy: {POLICY_HELP}")

    def to_dict(self) -> dict[str, int]:
        return {"keep_last": self.keep_last, "max_bytes": self.max_bytes}

    def describe(self) -> str:
        """``latest`` or ``keep_last 10``, with the byte bound: for people."""
        depth = "latest" if self.keep_last == 1 else f"keep_last {self.keep_last}"
        return f"{depth}, {format_size(self.max_bytes)}"


# For a subscriber that acts on every message it gets (see module docs): deep enough to ride out
# a busy core for seconds of frames; past it the oldest are dropped and counted, as always.
EVERY_MESSAGE = QueuePolicy(keep_last=1000, max_bytes=256 * 2**20)


def parse_size(value: Any) -> int:
    """Bytes from an int or a text such as ``8MiB``, ``500 KB``, ``1024``."""
    if type(value) is int:
        return value
    if isinstance(value, str):
        match = _SIZE.fullmatch(value)
        if match:
            unit = (match.group(2) or "b").lower()
            return int(float(match.group(1)) * _UNITS[unit])
    raise QueueError(f"queue max_bytes must be a size such as 8MiB or 1048576, got {value!r}")


def format_size(n: int) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:g} {unit}"
    return f"{n} B"


def default_policy(msg_type: type | None) -> QueuePolicy:
    """The policy a message class asks for with ``QUEUE`` (see module docs), or the default."""
    return QueuePolicy.parse(getattr(msg_type, "QUEUE", None))


class SubscriptionQueue:
    """One subscription's bounded queue and its counters (see :meth:`stats`)."""

    __slots__ = (
        "policy", "items", "bytes", "received", "delivered", "dropped_overflow", "dropped_bad",
        "peak", "peak_bytes", "age_s", "max_age_s", "wait_s", "max_wait_s",
    )  # fmt: skip

    def __init__(self, policy: QueuePolicy) -> None:
        self.policy = policy
        # (arrival order, arrival time, (callback args, sender's stamp), bytes)
        self.items: deque[tuple[int, float, tuple, int]] = deque()
        self.bytes = 0
        self.received = self.delivered = self.dropped_overflow = self.dropped_bad = 0
        self.peak = self.peak_bytes = 0
        self.age_s: float | None = None  # delivery time - the sender's stamp, last message
        self.max_age_s = 0.0
        self.wait_s: float | None = None  # time the last delivered message spent queued here
        self.max_wait_s = 0.0

    def push(self, order: int, arrival: float, prepared: tuple, size: int) -> int:
        """Queue one message; returns how many old ones were dropped to make room."""
        items = self.items
        items.append((order, arrival, prepared, size))
        self.received += 1
        self.bytes += size
        dropped = 0
        limit, max_bytes = self.policy.keep_last, self.policy.max_bytes
        while len(items) > limit or (self.bytes > max_bytes and len(items) > 1):
            self.bytes -= items.popleft()[3]
            dropped += 1
        if dropped:
            self.dropped_overflow += dropped
        if len(items) > self.peak:
            self.peak = len(items)
        if self.bytes > self.peak_bytes:
            self.peak_bytes = self.bytes
        return dropped

    def pop(self) -> tuple[int, float, tuple, int]:
        item = self.items.popleft()
        self.bytes -= item[3]
        return item

    def delivered_one(self, arrival: float, stamp: float | None) -> None:
        self.delivered += 1
        wait = time.monotonic() - arrival
        self.wait_s = wait
        if wait > self.max_wait_s:
            self.max_wait_s = wait
        if stamp:
            age = time.time() - stamp
            self.age_s = age
            if age > self.max_age_s:
                self.max_age_s = age

    def stats(self) -> dict[str, Any]:
        """Counters for ``egoseek node list --json`` and ``topic info``."""
        return {
            "queue": self.policy.to_dict(),
            "received": self.received,
            "delivered": self.delivered,
            "dropped": self.dropped_overflow,
            "dropped_bad": self.dropped_bad,
            "queued": len(self.items),
            "queued_bytes": self.bytes,
            "peak_queued": self.peak,
            "peak_queued_bytes": self.peak_bytes,
            "age_s": _rounded(self.age_s),
            "max_age_s": _rounded(self.max_age_s),
            "wait_s": _rounded(self.wait_s),
            "max_wait_s": _rounded(self.max_wait_s),
        }


def _rounded(value: float | None) -> float | None:
    return None if value is None else round(value, 4)


class Inbox:
    """The queues of one node's subscriptions, filled from its SUB socket in arrival order.

    :meth:`push` files a received multipart under every subscription of its topic (and every
    all-topics one); :meth:`pop` hands back the oldest queued message of any subscription, so
    messages are delivered in the order they arrived across topics. Subscriptions are added
    copy-on-write, so a push never sees a list change under it.
    """

    def __init__(self, prepare: Callable[[Any, list], tuple | None]) -> None:
        self.prepare = prepare  # (subscription, frames) -> (callback args, stamp) or None
        self.by_topic: dict[bytes, list] = {}  # topic frame -> subscriptions
        self.everything: list = []  # subscriptions of every topic (raw, topic None)
        self.subscriptions: list = []
        self.pending = 0  # queued messages in all queues
        self.malformed = 0  # multiparts without topic, header and body
        self._order = 0

    def add(self, subscription: Any, topic: bytes | None) -> None:
        if topic is None:
            self.everything = [*self.everything, subscription]
        else:
            self.by_topic[topic] = [*self.by_topic.get(topic, ()), subscription]
        self.subscriptions = [*self.subscriptions, subscription]

    def push(self, frames: list) -> bool:
        """Queue a received multipart; False when it is malformed (fewer than 3 frames)."""
        if len(frames) < 3:
            self.malformed += 1
            return False
        targets = self.by_topic.get(frames[0], ())
        if self.everything:
            targets = [*targets, *self.everything]
        if not targets:
            return True  # a longer topic name that matched one of ours as a prefix
        size = sum(len(f) for f in frames)
        arrival = time.monotonic()
        self._order += 1
        for sub in targets:
            prepared = self.prepare(sub, frames)
            if prepared is not None:
                self.pending += 1 - sub.queue.push(self._order, arrival, prepared, size)
        return True

    def pop(self) -> tuple[Any, tuple] | None:
        """The oldest queued message over all subscriptions, or None."""
        if not self.pending:
            return None
        best, best_order = None, None
        for sub in self.subscriptions:
            items = sub.queue.items
            if items and (best_order is None or items[0][0] < best_order):
                best, best_order = sub, items[0][0]
        if best is None:  # pragma: no cover - pending is kept exact
            self.pending = 0
            return None
        self.pending -= 1
        return best, best.queue.pop()
