"""General-purpose messages: clock, text, scalars, empty requests."""

from __future__ import annotations

from .core import Message, message


@message("egoseek/Clock")
class Clock(Message):
    """Simulated time, published on ``/clock`` by the log player (seconds)."""

    stamp: float


@message("egoseek/Empty")
class Empty(Message):
    """No fields: a request that needs no arguments."""


@message("egoseek/String")
class String(Message):
    data: str = ""


@message("egoseek/Scalar")
class Scalar(Message):
    """One named number, e.g. a statistic of another stream."""

    stamp: float = 0.0
    value: float = 0.0
    label: str = ""


@message("egoseek/Trigger")
class Trigger(Message):
    """Generic service reply: did it work, and a human-readable message."""

    success: bool = True
    message: str = ""


@message("egoseek/Log")
class Log(Message):
    """One log record of a node (``rosout``): ``level`` is Python's logging level (10 DEBUG,
    20 INFO, 30 WARNING, 40 ERROR, 50 CRITICAL); ``name`` the logger, ``node`` the sender."""

    stamp: float
    level: int
    message: str
    name: str = ""
    node: str = ""
    file: str = ""
    line: int = 0
