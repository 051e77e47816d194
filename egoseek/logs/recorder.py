"""Record a live graph's topics into a crash-safe MCAP log.

:class:`Recorder` wires a node's raw subscription (every topic, including ones that appear
later, or a named few) to a :class:`~egoseek.logs.writer.LogWriter`. Messages are written
undecoded, exactly as they travelled. A thread of its own closes the open chunk on time even
when the graph goes quiet or the node follows a paused ``/clock``; that is what bounds what a
SIGKILL can lose.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

from egoseek.messages import DecodeError, Header, decode, message_type
from egoseek.runtime.queues import QueuePolicy
from egoseek.runtime.topics import RateLimitedLog

from .signals import stop_on_signals
from .writer import LogWriter

# A recorder should miss nothing: a deep queue rides out a slow disk or a busy core; past it the
# oldest messages are dropped, counted and reported at the end (never the file's contents).
RECORDER_QUEUE = QueuePolicy(keep_last=100_000, max_bytes=512 * 2**20)


class Recorder:
    """Subscribes ``node`` to ``topics`` (None: all) and writes what arrives to ``writer``.

    >>> recorder = Recorder(node, LogWriter("run.mcap"))   # doctest: +SKIP
    >>> recorder.run(duration_s=5.0)                       # doctest: +SKIP

    (or spin the node yourself and call :meth:`close` at the end).
    """

    def __init__(self, node: Any, writer: LogWriter, topics: list[str] | None = None) -> None:
        self.node = node
        self.writer = writer
        self.topics = list(topics) if topics else None
        self.started = time.monotonic()
        self.error: str | None = None
        self._stop = threading.Event()
        self.bad_bodies = 0  # messages of a known type whose body does not decode: not written
        self._problems = RateLimitedLog(node.log)
        self.subscriptions = [
            node.subscribe_raw(topic, self._on_message, queue=RECORDER_QUEUE)
            for topic in self.topics or [None]
        ]
        self._flusher = threading.Thread(target=self._flush_loop, name="log-flush", daemon=True)
        self._flusher.start()

    def _on_message(self, topic: str, header: Header, body: memoryview, arrays: list) -> None:
        if self.error is not None or not self._decodes(topic, header, body, arrays):
            return
        try:
            self.writer.write(topic, header, body, arrays)
        except OSError as exc:  # disk full, file gone: keep what is written, stop the node
            self.error = f"cannot write {self.writer.path}: {exc}"
            self.node.log.error("%s; stopping the recording", self.error)
            self.node.shutdown()

    def _decodes(self, topic: str, header: Header, body: memoryview, arrays: list) -> bool:
        """Whether a message of a type this build knows (same schema) decodes, as every reader
        of the log will decode it; one that does not is counted, logged and not written.
        Messages of other types or schema versions are written as they came."""
        try:
            cls = message_type(header.type)
        except KeyError:
            return True
        if cls.SCHEMA_HASH != header.hash:
            return True
        try:
            decode(cls, body, arrays)
        except DecodeError as exc:
            self.bad_bodies += 1
            self._problems.warning((topic, "body"), f"not recording a message on {topic!r}: {exc}")
            return False
        return True

    def _flush_loop(self) -> None:
        period = self.writer.flush_interval_s / 4
        while not self._stop.wait(period):
            try:
                self.writer.flush_if_due()
            except OSError as exc:
                self.error = f"cannot write {self.writer.path}: {exc}"
                self.node.shutdown()
                return

    @property
    def dropped(self) -> int:
        """Messages the recorder's queues dropped because it fell behind (not recorded)."""
        return sum(sub.queue.dropped_overflow for sub in self.subscriptions)

    @property
    def refused(self) -> int:
        """Malformed messages (a bad header, topic or body) that were not recorded."""
        return self.bad_bodies + sum(sub.queue.dropped_bad for sub in self.subscriptions)

    def progress(self) -> str:
        """One status line: messages, megabytes, topics, seconds (and drops, if any)."""
        stats = self.writer.stats
        line = (
            f"recording {self.writer.path}: {stats.messages} msgs, {stats.bytes / 1e6:.1f} MB, "
            f"{len(stats.topics)} topics, {time.monotonic() - self.started:.1f} s"
        )
        if self.dropped:
            line += f", {self.dropped} dropped (the recorder fell behind)"
        return line

    def run(
        self,
        duration_s: float | None = None,
        progress: Callable[[Recorder], None] | None = None,
        progress_period_s: float = 1.0,
    ) -> None:
        """Spin the node, recording, until ``duration_s`` passes, SIGINT/SIGTERM, or
        ``node.shutdown()``; then :meth:`close` (footer and summary) in every one of those
        cases. ``progress(self)`` is called about every ``progress_period_s``."""
        node = self.node
        deadline = None if duration_s is None else self.started + duration_s
        next_progress = self.started + progress_period_s
        with stop_on_signals(node.shutdown):
            try:
                while node.ok():
                    now = time.monotonic()
                    if deadline is not None and now >= deadline:
                        break
                    node.spin_once(0.05 if deadline is None else min(0.05, deadline - now))
                    if progress is not None and now >= next_progress:
                        progress(self)
                        next_progress = now + progress_period_s
                for _ in range(10):  # what already arrived is recorded too (a launch stops us
                    node.spin_once(0.0)  # all at once, e.g. right after a player's last message)
            finally:
                self.close()

    def close(self) -> None:
        """Stop flushing and finish the file (footer and summary)."""
        self._stop.set()
        self._flusher.join(timeout=2.0)
        self.writer.close()
