"""Foxglove channels on one foxglove-sdk Context: an MCAP file, a WebSocket server, or both.

:class:`FoxgloveSink` owns the typed channels of ``convert.CHANNELS`` (created on first use, or
all at once with ``eager`` so that a server advertises them before any data) and raw channels:
a topic kept as it was recorded, egoseek's msgpack with the type's JSON Schema and the
``type``/``schema_hash`` channel metadata egoseek's own reader and player look for.
"""

from __future__ import annotations

import json
from typing import Any

import foxglove
from foxglove import channels as fc

from egoseek.logs.writer import MESSAGE_ENCODING, SCHEMA_ENCODING
from egoseek.messages import message_type

from .convert import CHANNELS, Output


class FoxgloveSink:
    """Log :class:`Output` and raw records to the sinks of ``context``."""

    def __init__(self, context: foxglove.Context, eager: bool = False) -> None:
        self.context = context
        self._typed: dict[str, Any] = {}
        self._raw: dict[tuple[str, str, str], Any] = {}
        self.counts: dict[str, int] = {}  # Foxglove topic -> messages logged
        self.raw_counts: dict[str, int] = {}
        if eager:
            for topic in CHANNELS:
                self._channel(topic)

    def _channel(self, topic: str) -> Any:
        channel = self._typed.get(topic)
        if channel is None:
            cls = CHANNELS[topic][0]
            channel = getattr(fc, f"{cls.__name__}Channel")(topic, context=self.context)
            self._typed[topic] = channel
        return channel

    def wanted(self, topic: str) -> bool:
        """Whether anything (a file, a subscribed client) takes ``topic``'s messages now."""
        return self._channel(topic).has_sinks()

    def log(self, out: Output) -> None:
        self._channel(out.topic).log(out.message, log_time=out.log_time_ns)
        self.counts[out.topic] = self.counts.get(out.topic, 0) + 1

    def raw_wanted(self, topic: str, type_name: str, schema_hash: str) -> bool:
        return self._raw_channel(topic, type_name, schema_hash).has_sinks()

    def log_raw(
        self, topic: str, type_name: str, schema_hash: str, data: bytes, log_time_ns: int
    ) -> None:
        """One record as recorded (``egoseek.messages.join(body, arrays)``)."""
        self._raw_channel(topic, type_name, schema_hash).log(data, log_time=log_time_ns)
        self.raw_counts[topic] = self.raw_counts.get(topic, 0) + 1

    def _raw_channel(self, topic: str, type_name: str, schema_hash: str) -> Any:
        key = (topic, type_name, schema_hash)
        channel = self._raw.get(key)
        if channel is None:
            channel = foxglove.Channel(
                topic,
                message_encoding=MESSAGE_ENCODING,
                schema=_json_schema(type_name, schema_hash),
                metadata={"type": type_name, "schema_hash": schema_hash},
                context=self.context,
            )
            self._raw[key] = channel
        return channel


def _json_schema(type_name: str, schema_hash: str) -> foxglove.Schema:
    """The type's JSON Schema when this build has that version of it, else the name alone."""
    try:
        cls = message_type(type_name)
        known = cls.SCHEMA_HASH == schema_hash
    except KeyError:
        known = False
    data = json.dumps(cls.SCHEMA, sort_keys=True).encode() if known else b""
    return foxglove.Schema(name=type_name, encoding=SCHEMA_ENCODING, data=data)
