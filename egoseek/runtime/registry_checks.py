"""What the hub accepts in a registry request: every field's type and size, checked on arrival.

The hub keeps what nodes tell it and hands it to every other node (publisher endpoints) and to
the CLI (the graph). A request with one wrong field, ``{"publishes": 5}`` say, used to be
stored and crash the hub later, at every node's heartbeat. :func:`check_request` refuses it
before anything is stored, with a message naming the field.
"""

from __future__ import annotations

import math
from typing import Any

from egoseek.messages.validate import describe

MAX_NAME = 128  # node, topic, service and type names
MAX_TEXT = 512  # endpoints, host names
MAX_ENTRIES = 1024  # topics or services one node declares
MAX_STATS_SUBSCRIPTIONS = 256
TOKEN_LENGTHS = range(16, 129)
OPS = ("register", "heartbeat", "unregister", "lookup", "graph", "ping")


class BadRequest(ValueError):
    """A registry request the hub refuses; the message names the field."""


def _name(value: Any, what: str) -> str:
    if type(value) is not str or not 0 < len(value) <= MAX_NAME:
        raise BadRequest(f"{what} must be a name of 1-{MAX_NAME} characters, got {describe(value)}")
    if not value.isprintable() or any(c.isspace() for c in value):
        raise BadRequest(f"{what} {value[:40]!r} contains spaces or control characters")
    return value


def _text(value: Any, what: str, limit: int = MAX_TEXT) -> str:
    if type(value) is not str or len(value) > limit:
        raise BadRequest(
            f"{what} must be a string of at most {limit} characters, got {describe(value)}"
        )
    return value


def _endpoint(value: Any, what: str) -> str:
    _text(value, what)
    if not value.startswith(("ipc://", "tcp://")) or len(value) < 7:
        raise BadRequest(f"{what} must be an ipc:// or tcp:// endpoint, got {value[:60]!r}")
    return value


def _pid(value: Any) -> int:
    if type(value) is not int or not 0 <= value < 2**32:
        raise BadRequest(f"pid must be an integer, got {describe(value)}")
    return value


def _token(value: Any) -> str:
    if type(value) is not str or len(value) not in TOKEN_LENGTHS:
        raise BadRequest("token must be a string of 16-128 characters (egoseek nodes send one)")
    return value


def _mapping(value: Any, what: str) -> dict:
    if not isinstance(value, dict):
        raise BadRequest(f"{what} must be a map, got {describe(value)}")
    if len(value) > MAX_ENTRIES:
        raise BadRequest(f"{what} has {len(value)} entries (at most {MAX_ENTRIES})")
    return value


def _topics(value: Any, what: str) -> None:
    for topic, spec in _mapping(value, what).items():
        _name(topic, f"a topic in {what}")
        if not isinstance(spec, (list, tuple)) or len(spec) != 2:
            raise BadRequest(
                f"{what}[{topic!r}] must be [type name, schema hash], got {describe(spec)}"
            )
        _name(spec[0], f"{what}[{topic!r}] type")
        _text(spec[1], f"{what}[{topic!r}] schema hash", 64)


def _services(value: Any) -> None:
    for service, spec in _mapping(value, "services").items():
        _name(service, "a service name")
        _mapping(spec, f"services[{service!r}]")
        _endpoint(spec.get("endpoint"), f"services[{service!r}] endpoint")
        for key in ("request", "reply"):
            _name(spec.get(key), f"services[{service!r}] {key}")
        for key in ("request_hash", "reply_hash"):
            _text(spec.get(key), f"services[{service!r}] {key}", 64)
        _text(spec.get("key", ""), f"services[{service!r}] CURVE key", 64)


def check_node(info: Any) -> dict:
    """A register request's node description."""
    _mapping(info, "node")
    _name(info.get("name"), "node name")
    _pid(info.get("pid"))
    _endpoint(info.get("endpoint"), "endpoint")
    _text(info.get("host", ""), "host", 256)
    _text(info.get("key", ""), "CURVE key", 64)
    _topics(info.get("publishes", {}), "publishes")
    _topics(info.get("subscribes", {}), "subscribes")
    if type(info.get("subscribes_all", False)) is not bool:
        raise BadRequest(
            f"subscribes_all must be true or false, got {describe(info['subscribes_all'])}"
        )
    _services(info.get("services", {}))
    return info


def _count(value: Any, what: str) -> None:
    if value is None:
        return
    if type(value) is int and value >= 0:
        return
    if type(value) is float and math.isfinite(value):
        return
    raise BadRequest(f"stats {what} must be a number, got {describe(value)}")


def check_stats(stats: Any) -> dict:
    """A heartbeat's counters (:meth:`Node.stats`): plain numbers under known shapes."""
    _mapping(stats, "stats")
    subscriptions = stats.get("subscriptions", [])
    if not isinstance(subscriptions, list) or len(subscriptions) > MAX_STATS_SUBSCRIPTIONS:
        raise BadRequest(f"stats subscriptions must be a list, got {describe(subscriptions)}")
    for entry in subscriptions:
        _mapping(entry, "a stats subscription")
        _text(entry.get("topic"), "stats topic", MAX_NAME)
        _text(entry.get("type"), "stats type", MAX_NAME)
        for key, value in entry.items():
            if key == "queue":
                for k, v in _mapping(value, "stats queue").items():
                    _count(v, f"queue {str(k)[:20]}")
            elif key not in ("topic", "type"):
                _count(value, str(key)[:20])
    for group in ("dropped", "services"):
        for key, value in _mapping(stats.get(group, {}), f"stats {group}").items():
            _text(key, f"stats {group} key", MAX_NAME)
            if isinstance(value, dict):
                for k, v in value.items():
                    _count(v, f"{group} {str(k)[:20]}")
            else:
                _count(value, f"{group} {key[:20]}")
    return stats


def check_request(request: Any) -> str:
    """The op of a well-formed request; raises BadRequest naming the first bad field."""
    if not isinstance(request, dict):
        raise BadRequest(f"a registry request must be a map, got {describe(request)}")
    op = request.get("op")
    if op not in OPS:
        raise BadRequest(f"unknown registry op {describe(op)}; ops are {', '.join(OPS)}")
    request_id = request.get("id")
    if request_id is not None and type(request_id) is not int:
        raise BadRequest(f"id must be an integer, got {describe(request_id)}")
    if op == "register":
        check_node(request.get("node"))
        _token(request.get("token"))
    elif op in ("heartbeat", "unregister"):
        _name(request.get("name"), "name")
        _pid(request.get("pid"))
        _token(request.get("token"))
        if "stats" in request:
            check_stats(request["stats"])
    elif op == "lookup":
        _name(request.get("service"), "service")
    return op
