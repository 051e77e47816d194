"""A Foxglove viewer stand-in: a WebSocket client that speaks Foxglove's subprotocol (the
``websockets`` package, in a thread of its own), and decoding with the foxglove-sdk's protobuf
schemas. ``egoseek bench pipeline --foxglove`` watches the bridge with it; the tests read what
the bridge and the player send with it."""

from __future__ import annotations

import asyncio
import json
import struct
import threading
import time
from collections.abc import Callable

import foxglove.messages
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"
_CLASSES: dict[str, type] = {}


def sdk_schema(name: str):
    """The SDK's schema for ``foxglove.RawImage`` and the like."""
    return getattr(foxglove.messages, name.removeprefix("foxglove.")).get_schema()


def decoder(name: str) -> Callable[[bytes], object]:
    """``decode(data) -> protobuf message`` for a Foxglove schema, built from the SDK's own
    FileDescriptorSet (not from the file being checked)."""
    if name not in _CLASSES:
        files = descriptor_pb2.FileDescriptorSet.FromString(sdk_schema(name).data)
        pool = descriptor_pool.DescriptorPool()
        for file in files.file:
            pool.Add(file)
        _CLASSES[name] = message_factory.GetMessageClass(pool.FindMessageTypeByName(name))
    return _CLASSES[name].FromString


def stamp(timestamp) -> float:
    return timestamp.seconds + timestamp.nanos * 1e-9


class FoxgloveClient:
    """Connects to ``ws://127.0.0.1:PORT``, subscribes to ``topics`` (None: every channel) once
    advertised, and keeps every message as ``(log_time_ns, payload)`` per topic (only a count
    with ``keep=False``). ``read_delay`` makes it a slow reader (it sleeps before each receive);
    setting ``stalled`` one that stops reading altogether."""

    def __init__(
        self,
        port: int,
        topics: list[str] | None = None,
        read_delay: float = 0.0,
        keep: bool = True,
    ) -> None:
        self.port, self.read_delay, self.keep = port, read_delay, keep
        self.topics = None if topics is None else set(topics)
        self.counts: dict[str, int] = {}
        self.channels: dict[str, dict] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.connected = threading.Event()
        self.stalled = threading.Event()
        self.error: BaseException | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def __enter__(self) -> FoxgloveClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def wait_for(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            if self.error is not None:
                raise self.error
            time.sleep(0.05)
        return predicate()

    def decoded(self, topic: str, last: int = 0) -> list[tuple[int, object]]:
        """``(log_time_ns, message)`` of every message kept on ``topic`` (the ``last`` ones)."""
        decode = decoder(self.channels[topic]["schemaName"])
        kept = list(self.messages.get(topic, []))
        return [(t, decode(data)) for t, data in (kept[-last:] if last else kept)]

    def _run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as exc:  # noqa: BLE001 - reported to the test through .error
            if not self._stop.is_set():
                self.error = exc

    async def _main(self) -> None:
        import websockets

        for _ in range(100):  # the server may still be starting
            try:
                # close_timeout: a stalled client's closing handshake waits behind the
                # server's backlog to it; a viewer stand-in need not wait for it
                ws = await websockets.connect(f"ws://127.0.0.1:{self.port}", close_timeout=0.5,
                                              subprotocols=[SUBPROTOCOL], max_size=None)  # fmt: skip
                break
            except OSError:
                await asyncio.sleep(0.1)
        else:
            raise ConnectionError(f"no Foxglove server on port {self.port}")
        async with ws:
            assert ws.subprotocol == SUBPROTOCOL
            self.connected.set()
            subscriptions: dict[int, str] = {}
            while not self._stop.is_set():
                if self.stalled.is_set():
                    await asyncio.sleep(0.05)
                    continue
                if self.read_delay:
                    await asyncio.sleep(self.read_delay)
                try:
                    frame = await asyncio.wait_for(ws.recv(), 0.1)
                except asyncio.TimeoutError:
                    continue
                if isinstance(frame, str):
                    await self._control(ws, json.loads(frame), subscriptions)
                elif frame[0] == 1:  # message data: u32 subscription, u64 log time, payload
                    sub, log_time = struct.unpack_from("<IQ", frame, 1)
                    topic = subscriptions[sub]
                    self.counts[topic] = self.counts.get(topic, 0) + 1
                    if self.keep:
                        self.messages.setdefault(topic, []).append((log_time, frame[13:]))

    async def _control(self, ws, message: dict, subscriptions: dict[int, str]) -> None:
        if message["op"] != "advertise":
            return
        wanted = []
        for channel in message["channels"]:
            self.channels[channel["topic"]] = channel
            if self.topics is None or channel["topic"] in self.topics:
                sub = len(subscriptions) + 1
                subscriptions[sub] = channel["topic"]
                wanted.append({"id": sub, "channelId": channel["id"]})
        if wanted:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": wanted}))
