"""Checking what arrives off the wire before anything uses it: header fields and body fields.

A sender outside egoseek (or a broken one) can put anything in a msgpack map. Every field a
receiver reads is checked against what the schema says it is, once per message, so a node gets
either a message whose fields have their declared types or a :class:`ValueError` that names the
field, what it should be and what it was (``field 'seq' must be an integer, got str 'abc'``).
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Callable
from typing import Any

Check = Callable[[Any], Any]  # returns the value (an int for a float field becomes a float)

MAX_TYPE_LEN = 200  # type names, schema hashes and sender names are short
MAX_HASH_LEN = 64
MAX_NAME_LEN = 200


def describe(value: Any) -> str:
    """``str 'abc'``, ``list [1, 2]``: the type and a short repr, for error messages."""
    text = repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{type(value).__name__} {text}"


def _number(value: Any) -> float:
    if type(value) is float:
        return value
    if type(value) is int:
        return float(value)
    raise ValueError(f"must be a number, got {describe(value)}")


def _integer(value: Any) -> int:
    if type(value) is int:
        return value
    raise ValueError(f"must be an integer, got {describe(value)}")


def _boolean(value: Any) -> bool:
    if type(value) is bool:
        return value
    raise ValueError(f"must be true or false, got {describe(value)}")


def _string(value: Any) -> str:
    if type(value) is str:
        return value
    raise ValueError(f"must be a string, got {describe(value)}")


def _bytes(value: Any) -> bytes:
    if type(value) is bytes:
        return value
    raise ValueError(f"must be bytes, got {describe(value)}")


def _anything(value: Any) -> Any:
    return value


_SIMPLE: dict[Any, Check] = {
    float: _number,
    int: _integer,
    bool: _boolean,
    str: _string,
    bytes: _bytes,
    Any: _anything,
    type(None): lambda v: v if v is None else _fail(f"must be null, got {describe(v)}"),
}


def _fail(text: str) -> Any:
    raise ValueError(text)


Build = Callable[[type, dict], Any]  # a nested message from its checked-and-built field map


def checker(hint: Any, message_base: type, build: Build) -> Check:
    """A check for one field's type hint (``float``, ``list[str]``, ``dict[str, int]``, a
    message class, a union); unknown hints accept anything, as the codec always did.

    A nested message is made by ``build`` (the codec's), passed in rather than imported so that
    this module stays below the codec that uses it."""
    if hint in _SIMPLE:
        return _SIMPLE[hint]
    if isinstance(hint, type) and issubclass(hint, message_base):
        return lambda value: _nested(hint, value, build)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (list, tuple):
        items = [a for a in args if a is not Ellipsis]
        item = checker(items[0], message_base, build) if items else _anything
        return lambda value: _sequence(value, item)
    if origin is dict:
        key = checker(args[0], message_base, build) if args else _anything
        val = checker(args[1], message_base, build) if len(args) > 1 else _anything
        return lambda value: _mapping(value, key, val)
    if origin in (typing.Union, types.UnionType):
        options = [checker(a, message_base, build) for a in args]
        return lambda value: _union(value, options, hint)
    return _anything


def _sequence(value: Any, item: Check) -> list:
    if not isinstance(value, (list, tuple)):
        raise ValueError(f"must be a list, got {describe(value)}")
    out = []
    for i, element in enumerate(value):
        try:
            out.append(item(element))
        except ValueError as exc:
            raise ValueError(f"item {i} {exc}") from None
    return out


def _mapping(value: Any, key: Check, val: Check) -> dict:
    if not isinstance(value, dict):
        raise ValueError(f"must be a map, got {describe(value)}")
    out = {}
    for k, v in value.items():
        try:
            out[key(k)] = val(v)
        except ValueError as exc:
            raise ValueError(f"entry {k!r} {exc}") from None
    return out


def _union(value: Any, options: list[Check], hint: Any) -> Any:
    for option in options:
        try:
            return option(value)
        except ValueError:
            continue
    raise ValueError(f"must be {hint}, got {describe(value)}")


def _nested(cls: type, value: Any, build: Build) -> Any:
    if isinstance(value, cls):
        return value
    if not isinstance(value, dict):
        raise ValueError(f"must be a {cls.TYPE} map, got {describe(value)}")
    return build(cls, value)


def text(value: Any, field: str, limit: int, default: str | None = None) -> str:
    """A header string field: a str of at most ``limit`` characters."""
    if value is None and default is not None:
        return default
    if type(value) is not str:
        raise ValueError(f"header field {field!r} must be a string, got {describe(value)}")
    if len(value) > limit:
        raise ValueError(
            f"header field {field!r} is {len(value)} characters long (at most {limit})"
        )
    return value


def header_fields(raw: Any) -> tuple[str, str, int, float, str]:
    """``(type, hash, seq, stamp, sender)`` from an unpacked header map, each checked."""
    if not isinstance(raw, dict):
        raise ValueError(f"the header is not a map but {describe(raw)}")
    type_name = text(raw.get("type"), "type", MAX_TYPE_LEN)
    if not type_name:
        raise ValueError("header field 'type' is empty")
    schema_hash = text(raw.get("hash"), "hash", MAX_HASH_LEN)
    seq = raw.get("seq", 0)
    if type(seq) is not int or not 0 <= seq < 2**64:
        raise ValueError(f"header field 'seq' must be an integer >= 0, got {describe(seq)}")
    stamp = raw.get("stamp", 0.0)
    if type(stamp) not in (int, float) or not math.isfinite(stamp):
        raise ValueError(f"header field 'stamp' must be a finite number, got {describe(stamp)}")
    sender = text(raw.get("sender"), "sender", MAX_NAME_LEN, default="")
    return type_name, schema_hash, seq, float(stamp), sender
