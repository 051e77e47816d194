"""The HeadDriver protocol (docs/contracts.md) and what every driver checks in a command.

Both drivers, :class:`~egoseek.hardware.sim_head.SimHead` and
:class:`~egoseek.hardware.dynamixel_head.DynamixelHead`, satisfy it; the head node only sees this.
"""

from __future__ import annotations

import math
from typing import Protocol

from egoseek.messages import HeadState


class HeadDriver(Protocol):
    """A pan-tilt head: goals in, measured state out (radians, rad/s)."""

    def command(self, pan: float, tilt: float, speed: float = 0.0) -> object:
        """Set the goal; clamp it to the limits (and report it); ValueError on NaN."""

    def read(self) -> HeadState:
        """The latest measured state."""

    def close(self) -> None:
        """Stop, leaving the head safe (hold or limp)."""


def check_command(pan: object, tilt: object, speed: object) -> None:
    """Raise ValueError naming the field when a command is not three finite numbers, speed >= 0."""
    for name, value in (("pan", pan), ("tilt", tilt), ("speed", speed)):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"{name} must be a number (radians), got {type(value).__name__}")
        if not math.isfinite(value):
            raise ValueError(f"{name} is {value}; head commands must be finite numbers")
    if speed < 0:
        raise ValueError(f"speed {speed} rad/s is negative; use 0 for the driver's default")


def apply_command(head: HeadDriver, msg, log) -> bool:
    """Pass a HeadCommand to ``head``; a bad one is logged and dropped. True if accepted."""
    try:
        head.command(msg.pan, msg.tilt, msg.speed)
    except ValueError as exc:
        log.warning("rejected head/command: %s", exc)
        return False
    return True
