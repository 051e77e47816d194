"""Read egoseek MCAP logs, complete or cut short by a crash, and summarise them.

A complete file (footer and summary present) is read through mcap's SeekingReader in log-time
order. A file whose writer was killed has no footer: it is streamed record by record and
every complete chunk is recovered; the first incomplete record ends the stream, and
:attr:`LogReader.truncated` says so. Every chunk is checked against its CRC (:mod:`.verify`): a
damaged chunk of a complete file is named by :meth:`LogReader.damaged` and ``info()``, and
left out of ``messages()``, so it is never replayed. Anything that is not MCAP at all raises :class:`LogError`
with a one-line explanation.
"""

from __future__ import annotations

import dataclasses
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from egoseek.messages import Header as WireHeader
from egoseek.messages import message_type, split

from .verify import DamagedChunk, damaged_chunks
from .writer import MESSAGE_ENCODING, RECORDING_METADATA

MAGIC = bytes([137, 77, 67, 65, 80, 48, 13, 10])
# What a damaged file can throw while we parse it; all of them mean "stop here".
_PARSE_ERRORS = (
    McapError, struct.error, zlib.error, ValueError, KeyError, EOFError, MemoryError,
    OverflowError, IndexError, RuntimeError,  # lz4 raises RuntimeError for a bad frame
)  # fmt: skip
try:
    import zstandard

    _PARSE_ERRORS += (zstandard.ZstdError,)
except ImportError:  # pragma: no cover
    pass


class LogError(ValueError):
    """A file that cannot be read as an MCAP log; the message names the file and the problem."""


@dataclasses.dataclass(frozen=True)
class LogMessage:
    """One recorded message, undecoded."""

    topic: str
    type: str
    schema_hash: str
    log_time_ns: int  # when the recorder received it
    publish_time_ns: int  # the sender's stamp
    sequence: int
    data: bytes  # egoseek.messages.join(body, arrays) when encoding is egoseek-msgpack
    encoding: str = MESSAGE_ENCODING

    @property
    def playable(self) -> bool:
        """Whether this is one of ours (logs written by other tools can only be inspected)."""
        return self.encoding == MESSAGE_ENCODING

    @property
    def log_time(self) -> float:
        return self.log_time_ns * 1e-9

    def wire(self, sender: str = "") -> tuple[WireHeader, bytes, list[bytes]]:
        """``(header, body, arrays)`` as the original publisher sent them (for ``publish_raw``)."""
        body, arrays = split(self.data)
        header = WireHeader(
            type=self.type,
            hash=self.schema_hash,
            seq=self.sequence,
            stamp=self.publish_time_ns / 10**9,  # exact inverse of writer.stamp_to_ns
            sender=sender,
        )
        return header, body, arrays

    def decode(self):
        """The message object (raises KeyError for a type this build does not know)."""
        from egoseek.messages import decode

        body, arrays = split(self.data)
        return decode(message_type(self.type), body, arrays)


@dataclasses.dataclass
class TopicInfo:
    type: str
    count: int = 0


@dataclasses.dataclass
class LogInfo:
    """Summary of a log, as ``egoseek log info --json`` prints it."""

    path: str
    size_bytes: int
    truncated: bool
    message_count: int
    start_s: float | None  # unix time of the first message (log time)
    end_s: float | None
    compression: list[str]
    chunk_count: int
    topics: dict[str, TopicInfo]
    flush_interval_s: float | None  # the recorder's bound on what a crash loses
    library: str = ""
    damage: str = ""  # a truncated file: the damaged record that ended reading, if not just EOF
    damaged_chunks: list[DamagedChunk] = dataclasses.field(default_factory=list)

    @property
    def duration_s(self) -> float:
        if self.start_s is None or self.end_s is None:
            return 0.0
        return self.end_s - self.start_s

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "duration_s": round(self.duration_s, 6),
            "start_s": self.start_s,
            "end_s": self.end_s,
            "message_count": self.message_count,
            "topics": {name: dataclasses.asdict(t) for name, t in sorted(self.topics.items())},
            "size_bytes": self.size_bytes,
            "compression": self.compression,
            "chunk_count": self.chunk_count,
            "truncated": self.truncated,
            "flush_interval_s": self.flush_interval_s,
            "library": self.library,
            **({"damage": self.damage} if self.damage else {}),
            "damaged_chunks": [c.to_dict() for c in self.damaged_chunks],
        }


class LogReader:
    """Read one log file.

    >>> log = LogReader("run.mcap")                         # doctest: +SKIP
    >>> for msg in log.messages(topics=["camera/depth"]):  # doctest: +SKIP
    ...     print(msg.topic, msg.log_time)
    >>> log.truncated                                         # doctest: +SKIP
    False
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.size_bytes = _check_is_mcap(self.path)
        self.complete = _has_footer(self.path, self.size_bytes) and self._summary_readable()
        self.truncated = not self.complete
        self.stop_reason = ""  # why streaming a truncated file stopped
        self._info: LogInfo | None = None
        self._damaged: list[DamagedChunk] | None = None
        if self.truncated:
            _check_header_record(self.path)

    def messages(
        self, topics: list[str] | None = None, start_ns: int | None = None
    ) -> Iterator[LogMessage]:
        """Messages in log-time order (a truncated file: in file order, the recorder's order)."""
        if self.complete:
            yield from self._indexed_messages(topics, start_ns)
        else:
            wanted = set(topics) if topics is not None else None
            for msg in self._streamed_messages():
                if wanted is not None and msg.topic not in wanted:
                    continue
                if start_ns is not None and msg.log_time_ns < start_ns:
                    continue
                yield msg

    def info(self) -> LogInfo:
        """Topics, counts, times, compression; streams the file when it has no summary."""
        if self._info is None:
            self._info = (self._indexed_info() if self.complete else None) or self._streamed_info()
        return self._info

    def damaged(self) -> list[DamagedChunk]:
        """The chunks of a complete file that fail their CRC or do not decompress (read once,
        then remembered). A truncated file's reading stops at its first damaged record
        instead (``info().damage``)."""
        if self._damaged is None:
            self._damaged = []
            if self.complete:
                with open(self.path, "rb") as f:
                    summary = SeekingReader(f).get_summary()
                    self._damaged = damaged_chunks(f, summary.chunk_indexes, _PARSE_ERRORS)
        return self._damaged

    # -- complete files ------------------------------------------------------------------------

    def _summary_readable(self) -> bool:
        with open(self.path, "rb") as f:
            try:
                return SeekingReader(f).get_summary() is not None
            except _PARSE_ERRORS:
                return False

    def _indexed_messages(self, topics, start_ns) -> Iterator[LogMessage]:
        with open(self.path, "rb") as f:
            reader = SeekingReader(f)
            damaged = {c.offset for c in self.damaged()}
            if damaged:  # the reader walks the summary's chunk index: leave those out of it
                summary = reader.get_summary()
                summary.chunk_indexes = [
                    c for c in summary.chunk_indexes if c.chunk_start_offset not in damaged
                ]
            try:
                for schema, channel, message in reader.iter_messages(
                    topics=topics, starting_at=start_ns, log_time_order=True
                ):
                    yield _log_message(schema, channel, message)
            except _PARSE_ERRORS as exc:
                raise LogError(f"{self.path}: damaged log ({_describe(exc)})") from None

    def _indexed_info(self) -> LogInfo | None:
        with open(self.path, "rb") as f:
            reader = SeekingReader(f)
            try:
                summary = reader.get_summary()
                header = reader.get_header()
                metadata = {m.name: m.metadata for m in reader.iter_metadata()}
            except _PARSE_ERRORS:
                return None
        if summary is None or summary.statistics is None:
            return None
        stats = summary.statistics
        topics: dict[str, TopicInfo] = {}
        for channel_id, count in stats.channel_message_counts.items():
            channel = summary.channels[channel_id]
            schema = summary.schemas.get(channel.schema_id)
            _add_topic(topics, channel, schema, count)
        for channel in summary.channels.values():  # channels that never got a message
            topics.setdefault(channel.topic, TopicInfo(_channel_type(channel, None)))
        empty = stats.message_count == 0
        return LogInfo(
            path=str(self.path),
            size_bytes=self.size_bytes,
            truncated=False,
            message_count=stats.message_count,
            start_s=None if empty else stats.message_start_time * 1e-9,
            end_s=None if empty else stats.message_end_time * 1e-9,
            compression=sorted({c.compression or "none" for c in summary.chunk_indexes}),
            chunk_count=stats.chunk_count,
            topics=topics,
            flush_interval_s=_flush_interval(metadata),
            library=header.library,
            damaged_chunks=self.damaged(),
        )

    # -- truncated files -----------------------------------------------------------------------

    def _scan(self) -> Iterator[tuple[Any, Chunk | None]]:
        """Every record of the data section as ``(record, chunk it came from or None)``.

        Stops quietly at the first incomplete or damaged record, noting why in ``stop_reason``.
        """
        with open(self.path, "rb") as f:
            records = StreamReader(f, emit_chunks=True).records
            while True:
                try:
                    record = next(records)
                    if isinstance(record, Chunk):
                        inner = [(r, record) for r in breakup_chunk(record, validate_crc=True)]
                    else:
                        inner = [(record, None)]
                except StopIteration:
                    return
                except _PARSE_ERRORS as exc:
                    self.stop_reason = _describe(exc)
                    return
                yield from inner

    def _streamed_messages(self) -> Iterator[LogMessage]:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for record, _ in self._scan():
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                channel = channels[record.channel_id]
                yield _log_message(schemas.get(channel.schema_id), channel, record)

    def _streamed_info(self) -> LogInfo:
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        topics: dict[str, TopicInfo] = {}
        metadata: dict[str, dict[str, str]] = {}
        compression: set[str] = set()
        last_chunk, chunk_count = None, 0
        count, start, end, library = 0, None, None, ""
        for record, chunk in self._scan():
            if chunk is not None and chunk is not last_chunk:
                last_chunk, chunk_count = chunk, chunk_count + 1
                compression.add(chunk.compression or "none")
            if isinstance(record, Header):
                library = record.library
            elif isinstance(record, Metadata):
                metadata[record.name] = record.metadata
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                topics.setdefault(record.topic, TopicInfo(_channel_type(record, None)))
            elif isinstance(record, Message) and record.channel_id in channels:
                channel = channels[record.channel_id]
                _add_topic(topics, channel, schemas.get(channel.schema_id), 1)
                count += 1
                start = record.log_time if start is None else min(start, record.log_time)
                end = record.log_time if end is None else max(end, record.log_time)
        return LogInfo(
            path=str(self.path),
            size_bytes=self.size_bytes,
            truncated=True,
            message_count=count,
            start_s=None if start is None else start * 1e-9,
            end_s=None if end is None else end * 1e-9,
            compression=sorted(compression),
            chunk_count=chunk_count,
            topics=topics,
            flush_interval_s=_flush_interval(metadata),
            library=library,
            damage="" if self.stop_reason in ("", "EndOfFile") else self.stop_reason,
        )


def truncation_warning(info: LogInfo) -> str:
    """One line for a truncated log: what was recovered and what was (at most) lost."""
    bound = (
        f"at most the last ~{info.flush_interval_s:g} s of the recording was lost"
        if info.flush_interval_s
        else "the messages of the last, unfinished chunk were lost"
    )
    damage = f" (reading stopped at a damaged record: {info.damage})" if info.damage else ""
    return (
        f"warning: {info.path} is truncated (no footer: its recorder was killed or the disk "
        f"filled): {info.message_count} messages recovered, up to "
        f"{info.duration_s:.2f} s into the recording; {bound}{damage}"
    )


def damage_warning(info: LogInfo) -> str:
    """One line for a log with damaged chunks: which, where, and how many messages they held
    (those are left out of reading and replay)."""
    chunks = info.damaged_chunks
    held = sum(c.messages for c in chunks if c.messages > 0)
    return (
        f"warning: {info.path} is damaged: {len(chunks)} of {info.chunk_count} chunks fail their "
        f"CRC check, {held} messages not readable (left out of play): "
        + "; ".join(c.describe() for c in chunks)
    )


def _check_is_mcap(path: Path) -> int:
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(MAGIC))
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{path} is a directory, not an MCAP file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot read ({exc.strerror})") from None
    if size == 0:
        raise LogError(f"{path} is empty: nothing was ever written to it")
    if head != MAGIC[: len(head)] or len(head) < len(MAGIC):
        raise LogError(
            f"{path} is not an MCAP file (it does not start with the MCAP magic bytes); "
            "record one with `egoseek record -o FILE.mcap`"
        )
    return size


def _check_header_record(path: Path) -> None:
    """A file without footer must at least begin with a whole MCAP Header record."""
    with open(path, "rb") as f:
        try:
            first = next(StreamReader(f).records)
        except (StopIteration, *_PARSE_ERRORS):
            first = None
    if not isinstance(first, Header):
        raise LogError(
            f"{path} starts with the MCAP magic bytes but not with a valid MCAP header record: "
            "it was cut off or damaged before anything was recorded; nothing can be recovered"
        )


def _has_footer(path: Path, size: int) -> bool:
    if size < 2 * len(MAGIC):
        return False
    with open(path, "rb") as f:
        f.seek(-len(MAGIC), os.SEEK_END)
        return f.read() == MAGIC


def _log_message(schema: Schema | None, channel: Channel, message: Message) -> LogMessage:
    return LogMessage(
        topic=channel.topic,
        type=_channel_type(channel, schema),
        schema_hash=channel.metadata.get("schema_hash", ""),
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
        sequence=message.sequence,
        data=message.data,
        encoding=channel.message_encoding,
    )


def _channel_type(channel: Channel, schema: Schema | None) -> str:
    if "type" in channel.metadata:
        return channel.metadata["type"]
    if schema is not None and schema.name:
        return schema.name
    return f"({channel.message_encoding or 'unknown encoding'})"


def _add_topic(topics: dict[str, TopicInfo], channel: Channel, schema, count: int) -> None:
    entry = topics.setdefault(channel.topic, TopicInfo(_channel_type(channel, schema)))
    entry.count += count


def _flush_interval(metadata: dict[str, dict[str, str]]) -> float | None:
    try:
        return float(metadata[RECORDING_METADATA]["flush_interval_s"])
    except (KeyError, ValueError):
        return None


def _describe(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
