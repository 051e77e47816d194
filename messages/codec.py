"""Wire codec: a message becomes a small msgpack header, a msgpack body and raw array frames.

On a ZeroMQ socket a message is the multipart ``[topic, header, body, *frames]``:

- ``header``: msgpack map ``{"type", "hash", "seq", "stamp", "sender"}``;
- ``body``: msgpack map of the non-array fields; each array field holds
  ``{"__nd__": i, "dtype": ..., "shape": [...]}`` pointing at frame ``i``;
- ``frames``: the arrays' bytes, sent without copies (C-contiguous buffers).

In an MCAP log, ``body`` and ``frames`` are joined into one record with :func:`join`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Any

import msgpack
import numpy as np

from .core import ArraySpec, Message, message_type, type_hints
from .validate import Check, checker, describe, header_fields


class DecodeError(ValueError):
    """A frame that is not a valid egoseek message, or not of the expected type."""


@dataclasses.dataclass(frozen=True)
class Header:
    type: str
    hash: str
    seq: int = 0
    stamp: float = 0.0
    sender: str = ""

    def pack(self) -> bytes:
        return msgpack.packb(dataclasses.asdict(self))

    @classmethod
    def unpack(cls, data: bytes | memoryview) -> Header:
        """The header frame, every field checked: raises DecodeError naming what is wrong."""
        try:
            raw = msgpack.unpackb(data)
        except Exception as exc:  # msgpack raises many kinds
            raise DecodeError(f"malformed header frame: not msgpack ({_what(exc)})") from None
        return cls.from_map(raw)

    @classmethod
    def from_map(cls, raw: Any) -> Header:
        """A header from an unpacked header map (DecodeError when a field has the wrong type)."""
        try:
            return cls(*header_fields(raw))
        except ValueError as exc:
            raise DecodeError(f"malformed header frame: {exc}") from None


def _what(exc: BaseException) -> str:
    """An exception as ``Name: text`` (msgpack's often have no text)."""
    text = str(exc).strip()[:120]
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


_PLAIN = (int, float, str, bool, type(None))


@dataclasses.dataclass(frozen=True)
class _FieldPlan:
    """What the codec needs to know about a message class, computed once per class."""

    fields: tuple[tuple[str, bool], ...]  # (name, is an array) in declaration order
    names: frozenset[str]
    nested: dict[str, type]  # fields holding another message class
    direct: bool  # no nested messages, no __post_init__: decode without calling __init__
    arrays: tuple[tuple[str, ArraySpec, str], ...]  # (name, spec, dtype as an encoder writes it)
    checks: tuple[tuple[str, Check], ...]  # the other fields' type checks


@functools.cache
def _plan(cls: type) -> _FieldPlan:
    fields = tuple((f.name, f.name in cls.ARRAY_FIELDS) for f in dataclasses.fields(cls))
    names = frozenset(name for name, _ in fields)
    hints = type_hints(cls)
    nested = {
        name: hint
        for name, hint in hints.items()
        if name in names and isinstance(hint, type) and issubclass(hint, Message)
    }
    arrays = tuple(
        (name, spec, np.dtype(spec.dtype).str) for name, spec in cls.ARRAY_FIELDS.items()
    )
    checks = tuple(
        (name, checker(hints.get(name, Any), Message, _build_nested))
        for name, is_array in fields
        if not is_array
    )
    direct = not nested and not hasattr(cls, "__post_init__")
    return _FieldPlan(fields, names, nested, direct, arrays, checks)


def _pack_value(value: Any) -> Any:
    if type(value) in _PLAIN:
        return value
    if isinstance(value, Message):
        return {f.name: _pack_value(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_pack_value(v) for v in value]
    if isinstance(value, dict):
        return {k: _pack_value(v) for k, v in value.items()}
    return value


def encode(msg: Message) -> tuple[bytes, list[memoryview]]:
    """Encode a message into ``(body, frames)``; frames reference the arrays' memory."""
    fields: dict[str, Any] = {}
    frames: list[memoryview] = []
    for name, is_array in _plan(type(msg)).fields:
        value = getattr(msg, name)
        if is_array:
            if not value.flags.c_contiguous:
                value = np.ascontiguousarray(value)
            fields[name] = {"__nd__": len(frames), "dtype": value.dtype.str, "shape": value.shape}
            frames.append(memoryview(value).cast("B") if value.size else memoryview(b""))
        else:
            fields[name] = _pack_value(value)
    return msgpack.packb(fields), frames


def decode(cls: type, body: bytes | memoryview, frames: list) -> Message:
    """Rebuild a message of class ``cls``; arrays are views on the frames (read-only when the
    frames are, as off a socket). Raises DecodeError naming what does not fit the schema."""
    try:
        fields = msgpack.unpackb(body)
    except Exception as exc:
        raise DecodeError(f"{cls.TYPE}: malformed body frame ({_what(exc)})") from None
    if not isinstance(fields, dict):
        raise DecodeError(f"{cls.TYPE}: body is not a map")
    plan = _plan(cls)
    try:
        for name, spec, wire_dtype in plan.arrays:
            fields[name] = _array(name, spec, wire_dtype, fields.get(name), frames)
        unknown = fields.keys() - plan.names
        if unknown:
            shown = sorted(str(k)[:40] for k in unknown)[:5]
            raise ValueError(f"unknown field(s) {shown}; fields are {sorted(plan.names)}")
        _check_values(plan, fields)
        if plan.direct and len(fields) == len(plan.names):
            # Every field present and checked: fill the frozen dataclass without __init__,
            # which would check (and possibly copy) the arrays again.
            msg = object.__new__(cls)
            for name, value in fields.items():
                object.__setattr__(msg, name, value)
            return msg
        for name, sub in plan.nested.items():
            if isinstance(fields.get(name), dict):
                fields[name] = sub.from_dict(fields[name])
        return cls(**fields)  # defaults for missing fields, nested messages
    except Exception as exc:
        raise DecodeError(f"{cls.TYPE}: body does not match the schema ({exc})") from None


def check_fields(cls: type, fields: dict) -> dict:
    """``fields`` (a body map without arrays) with every field's type checked; ValueError names
    the first field that does not fit."""
    plan = _plan(cls)
    unknown = fields.keys() - plan.names
    if unknown:
        raise ValueError(f"unknown field(s) {sorted(map(str, unknown))[:5]}")
    _check_values(plan, fields)
    return fields


def _build_nested(cls: type, fields: dict) -> Message:
    """A nested message field from its map, every field checked (validate.checker calls this)."""
    return cls.from_dict(check_fields(cls, fields))


def _check_values(plan: _FieldPlan, fields: dict) -> None:
    for name, check in plan.checks:
        if name in fields:
            try:
                fields[name] = check(fields[name])
            except ValueError as exc:
                raise ValueError(f"field {name!r} {exc}") from None


MAX_DIMS = 32


def _array(name: str, spec: ArraySpec, wire_dtype: str, ref: Any, frames: list) -> np.ndarray:
    """The array field ``name`` from its body entry ``{"__nd__", "dtype", "shape"}``."""
    if not isinstance(ref, dict):
        raise ValueError(f"field {name!r} must be an array reference, got {describe(ref)}")
    index, dtype, shape = ref.get("__nd__"), ref.get("dtype"), ref.get("shape")
    if type(index) is not int or not 0 <= index < len(frames):
        raise ValueError(
            f"field {name!r}: array frame {describe(index)} does not exist ({len(frames)} sent)"
        )
    if dtype != wire_dtype:
        try:
            same = isinstance(dtype, str) and len(dtype) < 16 and np.dtype(dtype) == spec.dtype
        except Exception:  # numpy rejects the text in many ways
            same = False
        if not same:
            raise ValueError(f"field {name!r}: dtype {describe(dtype)} is not {spec.dtype}")
    if (
        not isinstance(shape, (list, tuple))
        or len(shape) > MAX_DIMS
        or not all(type(n) is int and n >= 0 for n in shape)
    ):
        raise ValueError(f"field {name!r}: shape must be a list of sizes, got {describe(shape)}")
    buf = frames[index]
    buf = buf.buffer if hasattr(buf, "buffer") else buf  # zmq.Frame
    array = np.frombuffer(buf, dtype=spec.dtype)
    if array.size != math.prod(shape):
        raise ValueError(f"field {name!r}: {array.size} values sent for shape {list(shape)}")
    return _checked(name, spec, array.reshape(shape))


def _checked(name: str, spec: ArraySpec, array: np.ndarray) -> np.ndarray:
    """ArraySpec.check without converting: an egoseek sender converts before sending, so a
    frame of another dtype is a sender of another schema, and an error here."""
    if array.dtype != np.dtype(spec.dtype):
        raise ValueError(f"field {name!r}: dtype {array.dtype} is not {spec.dtype}")
    shape = spec.shape
    if shape is not None and (
        array.ndim != len(shape)
        or any(w is not None and w != g for w, g in zip(shape, array.shape, strict=True))
    ):
        raise ValueError(f"field {name!r}: shape {array.shape} does not match {shape}")
    return array


def header_for(msg: Message, seq: int = 0, sender: str = "", stamp: float | None = None) -> Header:
    return Header(
        type=msg.TYPE,
        hash=msg.SCHEMA_HASH,
        seq=seq,
        stamp=time.time() if stamp is None else stamp,
        sender=sender,
    )


def check_header(header: Header, cls: type) -> None:
    """Raise DecodeError naming both types when the header is not of ``cls``."""
    if header.type != cls.TYPE or header.hash != cls.SCHEMA_HASH:
        raise DecodeError(
            f"expected {cls.TYPE} (schema {cls.SCHEMA_HASH}) but got {header.type} "
            f"(schema {header.hash}) from {header.sender or 'unknown sender'}"
        )


def to_frames(msg: Message, seq: int = 0, sender: str = "") -> list:
    """``[header, body, *frames]`` ready to follow a topic frame on a socket."""
    body, frames = encode(msg)
    return [header_for(msg, seq, sender).pack(), body, *frames]


def from_frames(frames: list, cls: type | None = None) -> tuple[Header, Message]:
    """Inverse of :func:`to_frames` (without the topic); ``cls=None`` looks the type up."""
    if len(frames) < 2:
        raise DecodeError(f"malformed message: {len(frames)} frame(s), need header and body")
    header = Header.unpack(frames[0])
    if cls is None:
        try:
            cls = message_type(header.type)
        except KeyError as exc:
            raise DecodeError(str(exc)) from None
    check_header(header, cls)
    return header, decode(cls, frames[1], list(frames[2:]))


def join(body: bytes, frames: list) -> bytes:
    """One byte string for a log record: msgpack array ``[body, *frames]``."""
    return msgpack.packb([bytes(body), *[bytes(f) for f in frames]])


def split(data: bytes) -> tuple[bytes, list[bytes]]:
    """Inverse of :func:`join`."""
    try:
        parts = msgpack.unpackb(data)
    except Exception as exc:
        raise DecodeError(f"malformed log record ({exc})") from None
    if not isinstance(parts, list) or not parts or not all(isinstance(p, bytes) for p in parts):
        raise DecodeError("malformed log record: not a list of byte strings")
    return parts[0], parts[1:]
