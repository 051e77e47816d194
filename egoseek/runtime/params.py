"""Node start-up configuration from the environment the launcher sets (see docs/contracts.md)."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from typing import Any

PARAMS_ENV = "EGOSEEK_PARAMS"
REMAP_ENV = "EGOSEEK_REMAP"
NAME_ENV = "EGOSEEK_NODE_NAME"
SIM_TIME_ENV = "EGOSEEK_USE_SIM_TIME"
HWM_ENV = "EGOSEEK_HWM"  # messages queued per socket before new ones are dropped
ROSOUT_ENV = "EGOSEEK_ROSOUT"  # 1: log records also go out on `rosout` (the launcher sets it)
QUEUES_ENV = "EGOSEEK_QUEUES"  # JSON {topic: queue policy}: overrides of subscription queues


class ParamError(TypeError):
    """A parameter whose given value does not have its default's type."""


HUB_ENV = "EGOSEEK_HUB"


@dataclasses.dataclass(frozen=True)
class NodeConfig:
    """What a node process reads from its environment at start-up."""

    name: str | None
    hub: str | None
    params: dict[str, Any]
    remap: dict[str, str]
    use_sim_time: bool
    hwm: int = 1000
    rosout: bool = False
    queues: dict[str, Any] = dataclasses.field(default_factory=dict)

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] | None = None) -> NodeConfig:
        env = os.environ if environ is None else environ
        remap = _json_object(env, REMAP_ENV)
        bad = {k: v for k, v in remap.items() if not isinstance(v, str)}
        if bad:
            raise ValueError(f"{REMAP_ENV} values must be names (strings), got {bad}")
        return cls(
            name=env.get(NAME_ENV) or None,
            hub=env.get(HUB_ENV) or None,
            params=_json_object(env, PARAMS_ENV),
            remap=remap,
            use_sim_time=env.get(SIM_TIME_ENV, "").strip().lower() in ("1", "true", "yes", "on"),
            hwm=_positive_int(env, HWM_ENV, 1000),
            rosout=env.get(ROSOUT_ENV, "").strip().lower() in ("1", "true", "yes", "on"),
            queues=_json_object(env, QUEUES_ENV),
        )


def _positive_int(env: Mapping[str, str], variable: str, default: int) -> int:
    text = env.get(variable, "").strip()
    if not text:
        return default
    if not text.isdigit() or int(text) < 1:
        raise ValueError(f"{variable} must be a positive integer, got {text!r}")
    return int(text)


def _json_object(env: Mapping[str, str], variable: str) -> dict[str, Any]:
    text = env.get(variable, "").strip()
    if not text:
        return {}
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{variable} is not valid JSON ({exc}): {text[:80]!r}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{variable} must be a JSON object, got {type(value).__name__}")
    return value


def _type_name(value: Any) -> str:
    return type(value).__name__


def check_param(node: str, name: str, default: Any, value: Any) -> Any:
    """``value`` converted to the default's type, or a :class:`ParamError` naming all three.

    ints are accepted where the default is a float (``rate: 30`` for ``30.0``); nothing else is
    converted, so a string ``"30"`` for a number is an error, as is ``1`` for a bool.
    """
    if default is None:
        return value  # no default type to check against
    expected = type(default)
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected in (list, tuple) and isinstance(value, (list, tuple)):
        return expected(value)
    # bool is a subclass of int in Python; a bool is never accepted for a number
    ok = isinstance(value, expected) and (expected is bool or not isinstance(value, bool))
    if not ok:
        raise ParamError(
            f"node {node!r}: parameter {name!r} expects {expected.__name__} "
            f"(default {default!r}) but was given {_type_name(value)} {value!r}; "
            f"fix the value in the launch file or EGOSEEK_PARAMS"
        )
    return value
