"""Typed messages: frozen dataclasses with a stable type name, a JSON Schema and a schema hash.

A message class is declared with ``@message("egoseek/Name")`` on a dataclass. Fields may be
``float``, ``int``, ``bool``, ``str``, ``list[...]``/``tuple[...]`` of those, ``dict[str, ...]``,
another message class, or a numpy array declared with :func:`ndarray`::

    @message("egoseek/DepthImage")
    class DepthImage(Message):
        stamp: float
        depth: NDArray = ndarray("float32", (None, None))

Arrays travel as raw frames next to the msgpack body (see :mod:`egoseek.messages.codec`).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import types
import typing
from typing import Any, ClassVar

import numpy as np

NDArray = np.ndarray

_REGISTRY: dict[str, type] = {}


@dataclasses.dataclass(frozen=True)
class ArraySpec:
    """dtype and shape of an ndarray field; ``None`` in shape means any length."""

    dtype: str
    shape: tuple[int | None, ...] | None = None

    def check(self, name: str, value: Any) -> np.ndarray:
        arr = np.asarray(value)
        if arr.dtype != np.dtype(self.dtype):
            arr = arr.astype(self.dtype)
        if self.shape is not None:
            ok = arr.ndim == len(self.shape) and all(
                want is None or want == got for want, got in zip(self.shape, arr.shape, strict=True)
            )
            if not ok:
                raise ValueError(f"field {name!r}: shape {arr.shape} does not match {self.shape}")
        return arr


def ndarray(dtype: str, shape: tuple[int | None, ...] | None = None, default: Any = None):
    """Declare a numpy array field (``default`` is copied per instance when given)."""
    spec = ArraySpec(np.dtype(dtype).name, shape)
    if default is None:
        return dataclasses.field(metadata={"array": spec})
    return dataclasses.field(
        default_factory=lambda: np.array(default, dtype=spec.dtype), metadata={"array": spec}
    )


class Message:
    """Base of every message class (added by ``@message``); use :func:`message` to declare one."""

    TYPE: ClassVar[str]
    SCHEMA: ClassVar[dict]
    SCHEMA_HASH: ClassVar[str]
    ARRAY_FIELDS: ClassVar[dict[str, ArraySpec]]
    QUEUE: ClassVar[Any] = None  # subscribers' default queue: "latest", N, or None (keep_last 10)

    def to_dict(self) -> dict[str, Any]:
        """Plain Python/JSON-friendly view (arrays become nested lists)."""
        return {f.name: _to_plain(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]):
        """Build from plain values, e.g. parsed JSON; unknown keys are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(
                f"{cls.TYPE}: unknown field(s) {sorted(unknown)}; fields are {sorted(names)}"
            )
        hints = type_hints(cls)
        kwargs = {}
        for key, value in data.items():
            sub = _message_class(hints.get(key))
            if sub is not None and isinstance(value, dict):
                value = sub.from_dict(value)
            kwargs[key] = value
        return cls(**kwargs)


@functools.cache
def type_hints(cls: type) -> dict[str, Any]:
    """``typing.get_type_hints(cls)``, computed once per class (it is slow)."""
    return typing.get_type_hints(cls)


def _to_plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Message):
        return value.to_dict()
    if isinstance(value, (list, tuple)):
        return [_to_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _to_plain(v) for k, v in value.items()}
    return value


def _message_class(hint: Any) -> type | None:
    if isinstance(hint, type) and issubclass(hint, Message):
        return hint
    return None


def _json_type(hint: Any) -> dict:
    """JSON Schema for one type hint."""
    origin = typing.get_origin(hint)
    if hint is float:
        return {"type": "number"}
    if hint is bool:
        return {"type": "boolean"}
    if hint is int:
        return {"type": "integer"}
    if hint is str:
        return {"type": "string"}
    if hint is bytes:
        return {"type": "string", "contentEncoding": "base64"}
    if hint is Any:
        return {}
    if origin in (list, tuple):
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        return {"type": "array", "items": _json_type(args[0]) if args else {}}
    if origin is dict:
        args = typing.get_args(hint)
        return {"type": "object", "additionalProperties": _json_type(args[1]) if args else {}}
    if origin in (typing.Union, types.UnionType):
        return {"anyOf": [_json_type(a) for a in typing.get_args(hint)]}
    sub = _message_class(hint)
    if sub is not None:
        return sub.SCHEMA
    raise TypeError(f"unsupported message field type {hint!r}")


def _schema_for(cls: type) -> dict:
    hints = type_hints(cls)
    props: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        spec = f.metadata.get("array")
        if spec is not None:
            props[f.name] = {
                "type": "array",
                "description": f"ndarray dtype={spec.dtype} shape={list(spec.shape) if spec.shape else 'any'}",
                "x-ndarray": {
                    "dtype": spec.dtype,
                    "shape": list(spec.shape) if spec.shape else None,
                },
            }
        else:
            props[f.name] = _json_type(hints[f.name])
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": cls.TYPE,
        "type": "object",
        "properties": props,
        "required": [f.name for f in dataclasses.fields(cls)],
    }


def message(type_name: str):
    """Class decorator: make a frozen dataclass message with a stable ``type_name``."""

    def wrap(cls: type) -> type:
        if type_name in _REGISTRY:
            raise ValueError(f"message type {type_name!r} is declared twice")
        if not issubclass(cls, Message):
            raise TypeError(f"{cls.__name__} must subclass egoseek.messages.Message")
        cls.TYPE = type_name
        cls = dataclasses.dataclass(frozen=True, eq=False)(cls)
        cls.ARRAY_FIELDS = {
            f.name: f.metadata["array"] for f in dataclasses.fields(cls) if "array" in f.metadata
        }
        original_init = cls.__init__

        def __init__(self, *args, **kwargs):
            original_init(self, *args, **kwargs)
            for name, spec in self.ARRAY_FIELDS.items():
                object.__setattr__(self, name, spec.check(name, getattr(self, name)))

        cls.__init__ = __init__
        cls.__eq__ = _message_eq
        cls.__hash__ = None
        cls.SCHEMA = _schema_for(cls)
        canonical = json.dumps(cls.SCHEMA, sort_keys=True, separators=(",", ":"))
        cls.SCHEMA_HASH = hashlib.sha256(canonical.encode()).hexdigest()[:16]
        _REGISTRY[type_name] = cls
        return cls

    return wrap


def _message_eq(a: Message, b: object) -> bool:
    if type(a) is not type(b):
        return NotImplemented
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True


def message_types() -> dict[str, type]:
    """Every registered message class by type name (importing egoseek.messages fills it)."""
    return dict(_REGISTRY)


def message_type(type_name: str) -> type:
    """Look up a message class by its type name, with a helpful error."""
    try:
        return _REGISTRY[type_name]
    except KeyError:
        raise KeyError(
            f"unknown message type {type_name!r}; known: {', '.join(sorted(_REGISTRY))}"
        ) from None
