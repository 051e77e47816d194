"""Parameter ranges a node module declares (``param(0.0, "...", "[0, inf)")`` in its ``Params``,
runtime/node_params.py), in interval notation: ``[`` ``]`` include the bound, ``(`` ``)`` leave it out, ``inf`` is no bound.

Ranges are per node parameter, not one rule for every ``rate``: the camera's ``rate: 0`` means
"one frame per pose only" and the head's "the driver's rate", while a player's rate must be
above 0. The launcher checks every given value against its range before anything starts; a
number that is not finite (nan, inf) is refused for every float parameter, ranged or not.
"""

from __future__ import annotations

import dataclasses
import math
import re

INTERVAL = re.compile(r"\s*([\[(])\s*([^,\s]+)\s*,\s*([^,\s]+)\s*([\])])\s*")


@dataclasses.dataclass(frozen=True)
class Range:
    """A closed, open or half-open interval of numbers."""

    low: float
    high: float
    low_closed: bool
    high_closed: bool
    text: str

    def __contains__(self, value: float) -> bool:
        above = value >= self.low if self.low_closed else value > self.low
        below = value <= self.high if self.high_closed else value < self.high
        return math.isfinite(value) and above and below


def parse_range(text: str) -> Range:
    """``"[0, inf)"`` -> Range; raises ValueError saying how to write one."""
    match = INTERVAL.fullmatch(text) if isinstance(text, str) else None
    if match is None:
        raise ValueError(f"range {text!r} is not an interval: write e.g. '[0, inf)' or '(0, 1]'")
    opening, low, high, closing = match.groups()
    try:
        low_value, high_value = float(low), float(high)
    except ValueError:
        raise ValueError(f"range {text!r}: bounds must be numbers or inf") from None
    if math.isnan(low_value) or math.isnan(high_value) or low_value > high_value:
        raise ValueError(f"range {text!r}: the low bound must be <= the high bound")
    return Range(low_value, high_value, opening == "[", closing == "]", text.strip())
