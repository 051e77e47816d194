"""Checking a complete log's chunks against their CRCs, so damage is named, never replayed.

An MCAP chunk carries the CRC-32 of its uncompressed records. A flipped byte in a chunk either
breaks its decompression or changes its CRC; mcap's readers check neither unless asked, so a
damaged file used to read back as "fine" and replay silently corrupted messages. The mcap
library does the checking (``get_chunk_data_stream(chunk, validate_crc=True)``); this module
walks the summary's chunk index, names each chunk that fails, and counts the messages it held
from its message index records (which lie outside the chunk and survive its damage).
"""

from __future__ import annotations

import dataclasses
import io
from typing import Any, BinaryIO

from mcap.data_stream import ReadDataStream
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.stream_reader import get_chunk_data_stream

RECORD_PREFIX = 1 + 8  # opcode and length before every record's content


@dataclasses.dataclass
class DamagedChunk:
    """One chunk that fails its check: where it is, what it held, what is wrong."""

    number: int  # 1-based, in file order
    offset: int  # byte offset of the chunk record in the file
    start_s: float  # log time of its first and last message (from the index)
    end_s: float
    messages: int  # messages it held (from its message indexes; -1 when unreadable too)
    problem: str

    def describe(self) -> str:
        held = "an unknown number of" if self.messages < 0 else str(self.messages)
        return (
            f"chunk {self.number} at byte {self.offset} ({held} messages, log time "
            f"{self.start_s:.3f}-{self.end_s:.3f} s): {self.problem}"
        )

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def damaged_chunks(
    f: BinaryIO, chunk_indexes: list[ChunkIndex], errors: tuple
) -> list[DamagedChunk]:
    """The chunks of ``chunk_indexes`` (a summary's, in any order) whose records do not read
    back intact; ``errors`` are the exceptions that mean damage."""
    out = []
    ordered = sorted(chunk_indexes, key=lambda c: c.chunk_start_offset)
    for number, index in enumerate(ordered, start=1):
        problem = _chunk_problem(f, index, errors)
        if problem:
            out.append(
                DamagedChunk(
                    number=number,
                    offset=index.chunk_start_offset,
                    start_s=index.message_start_time * 1e-9,
                    end_s=index.message_end_time * 1e-9,
                    messages=_messages_held(f, index, errors),
                    problem=problem,
                )
            )
    return out


def _chunk_problem(f: BinaryIO, index: ChunkIndex, errors: tuple) -> str:
    try:
        f.seek(index.chunk_start_offset + RECORD_PREFIX)
        chunk = Chunk.read(ReadDataStream(f))
        if not chunk.uncompressed_crc:
            return ""  # written without a CRC: nothing to check against
        get_chunk_data_stream(chunk, validate_crc=True)
    except (*errors, OSError) as exc:  # OSError: an offset from a damaged index
        text = str(exc).strip()
        return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
    return ""


def _messages_held(f: BinaryIO, index: ChunkIndex, errors: tuple) -> int:
    count = 0
    try:
        for offset in index.message_index_offsets.values():
            f.seek(offset + RECORD_PREFIX)
            length = index.message_index_length
            count += len(MessageIndex.read(ReadDataStream(io.BytesIO(f.read(length)))).records)
    except (*errors, OSError):
        return -1
    return count
