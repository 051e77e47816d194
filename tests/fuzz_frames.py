"""A seeded generator of bad ZeroMQ messages for the fuzz tests: random bytes, truncated frames,
header and body fields of the wrong type, huge sizes. Every message it makes is one that a
receiver must refuse (none is a valid message by accident), so a test can count them."""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Iterator

import msgpack

from egoseek.messages import DepthImage, String

# values of every wrong kind a field can be given
ODD_VALUES = (
    "abc", "", -1, 2**63, 2**64 - 1, 1.5, float("nan"), float("inf"), None, True, b"\x00\xff",
    [], [1, 2], ["egoseek/String"], {}, {"a": 1}, "x" * 5000,
)  # fmt: skip
HUGE = (2**31, 2**40, 10**12)


def _bytes(rng: random.Random, most: int = 64) -> bytes:
    return rng.randbytes(rng.randint(0, most))


def _header(rng: random.Random, cls: type) -> dict:
    return {"type": cls.TYPE, "hash": cls.SCHEMA_HASH, "seq": 1, "stamp": 1.0, "sender": "fuzz"}


def bad_header(rng: random.Random, cls: type) -> bytes:
    """A header map with one field of the wrong type (or a header that is no map at all)."""
    if rng.random() < 0.1:
        return msgpack.packb(rng.choice([[1, 2], "type", 5, None, b"raw"]))
    header = _header(rng, cls)
    field = rng.choice(["type", "hash", "seq", "stamp", "sender", "type", "seq"])
    odd = [v for v in ODD_VALUES if not _fits(field, v)]
    header[field] = rng.choice(odd)
    return msgpack.packb(header)


def _fits(field: str, value: object) -> bool:
    """Whether ``value`` would be a valid ``field`` (kept out of the bad ones)."""
    if field in ("type", "hash", "sender"):
        return type(value) is str and len(value) <= 64 and (field == "sender" or value != "")
    if field == "seq":
        return type(value) is int and 0 <= value < 2**64
    return type(value) in (int, float) and math.isfinite(value)


def bad_body(rng: random.Random, cls: type) -> list[bytes]:
    """A body (and array frames) that does not decode as ``cls``."""
    if cls is String:
        body = rng.choice(
            [{"data": rng.choice([5, None, [1], {"x": 1}, 1.5, b"b"])}, {"data": "x", "extra": 1}]
        )
        return [msgpack.packb(body)]
    ref = {"__nd__": 0, "dtype": "<f4", "shape": [4, 4]}
    wrong = rng.choice(
        [
            {"__nd__": rng.choice([5, -1, "0", 10**12])},
            {"dtype": rng.choice(["<f8", "object", "x" * 300, 7, "|O"])},
            {"shape": rng.choice([[rng.choice(HUGE), rng.choice(HUGE)], [-1, 4], "4x4", [2.5, 2]])},
            {"shape": [1] * 64},
        ]
    )
    depth = {**ref, **wrong}
    mask = {"__nd__": 1, "dtype": "|u1", "shape": [4, 4]}
    body = {"stamp": rng.choice([1.0, "now"]), "depth": depth, "mask": mask}
    return [msgpack.packb(body), bytes(64), bytes(16)]


def bad_topic_message(rng: random.Random, topic: bytes, cls: type) -> list[bytes]:
    """One bad multipart for a subscriber of ``topic`` (type ``cls``)."""
    good_header = msgpack.packb(_header(rng, cls))
    kind = rng.randrange(6)
    if kind == 0:  # too few frames
        return [topic] + [_bytes(rng)] * rng.randint(0, 1)
    if kind == 1:  # random bytes for the header
        return [topic, b"\xc1" + _bytes(rng), _bytes(rng)]
    if kind == 2:  # a truncated header
        return [topic, good_header[: rng.randrange(1, len(good_header))], b"\x80"]
    if kind == 3:
        return [topic, bad_header(rng, cls), *bad_body(rng, cls)]
    if kind == 4:
        return [topic, good_header, *bad_body(rng, cls)]
    # a msgpack header claiming a string or array far longer than the frame
    return [topic, rng.choice([b"\xdb\xff\xff\xff\xff", b"\xdd\xff\xff\xff\xff", b"\xdf\x7f"]), b""]


def bad_service_request(rng: random.Random) -> list[bytes]:
    """One bad request for a DEALER to send to a service ROUTER of String -> String."""
    kind = rng.randrange(5)
    if kind == 0:  # not the envelope: no empty delimiter, or too few frames
        return [_bytes(rng, 16) or b"x" for _ in range(rng.randint(1, 3))]
    if kind == 1:  # a request id far too long
        return [b"", rng.randbytes(rng.choice([65, 4096])), b"\x80", b"\x80"]
    request_id = rng.randbytes(8)
    if kind == 2:
        return [b"", request_id, b"\xc1" + _bytes(rng), _bytes(rng)]
    if kind == 3:
        return [b"", request_id, bad_header(rng, String), msgpack.packb({"data": "x"})]
    return [b"", request_id, msgpack.packb(_header(rng, String)), *bad_body(rng, String)]


def bad_registry_request(rng: random.Random) -> list[bytes]:
    """One bad registry request (frames after the DEALER's identity)."""
    kind = rng.randrange(6)
    if kind == 0:
        return [b"\xc1" + _bytes(rng)]  # not msgpack
    if kind == 1:
        return [msgpack.packb({"op": "ping"}), _bytes(rng)]  # two frames
    if kind == 2:
        return [msgpack.packb(rng.choice([5, "register", [1, 2], None]))]  # not a map
    node = {"name": "fuzzed", "pid": 1, "endpoint": "ipc:///tmp/x", "host": "h"}
    field = rng.choice(["name", "pid", "endpoint", "publishes", "subscribes", "services", "host"])
    node[field] = rng.choice([5, [1], {"t": 5}, {"t": ["a"]}, "", "x" * 5000, None, 1.5])
    if field == "host" and node[field] == "":
        node[field] = 5
    if field == "pid":
        node[field] = rng.choice([-1, "1", None, 1.5, 2**40])
    if kind == 3:
        return [msgpack.packb({"op": "register", "node": node, "token": "t" * 32, "id": 1})]
    if kind == 4:
        return [msgpack.packb({"op": rng.choice(["heartbeat", "unregister"]), "name": "fuzzed",
                               "pid": rng.choice(["1", -1, None]), "token": "t" * 32})]  # fmt: skip
    return [msgpack.packb({"op": rng.choice(["nuke", 5, None, ["register"]]), "publishes": 5})]


def messages(
    make: Callable[[random.Random], list[bytes]], count: int, seed: int
) -> Iterator[list[bytes]]:
    rng = random.Random(seed)
    for _ in range(count):
        yield make(rng)


SUBSCRIBED = {b"chatter": String, b"camera/depth": DepthImage}
