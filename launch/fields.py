"""Checking the fields of one launch-file entry: keys, conditions, params, respawn and such.

Each checker takes the :class:`Source` and the entry's path, so that its error names the line.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import pkgutil
import shlex
import sys
from typing import Any

from .arguments import Context, format_value, suggest, type_name
from .ranges import Range
from .source import Source

NODE_PACKAGE = "egoseek.nodes"
RESPAWN_KEYS = ("delay", "max_delay", "max_retries")


@dataclasses.dataclass(frozen=True)
class Respawn:
    """Restart a crashed node after ``delay`` s, doubling per consecutive crash up to ``max_delay``.

    ``max_retries`` consecutive crashes (None: no limit) and the node stays down. A run that lasts
    longer than ``max_delay`` counts as healthy and resets the back-off.
    """

    delay: float = 0.5
    max_delay: float = 10.0
    max_retries: int | None = None

    def delay_after(self, consecutive_crashes: int) -> float:
        return min(self.delay * 2 ** max(consecutive_crashes - 1, 0), self.max_delay)


def node_modules() -> list[str]:
    """The modules of egoseek.nodes a launch file may name."""
    spec = importlib.util.find_spec(NODE_PACKAGE)
    locations = spec.submodule_search_locations if spec else []
    return sorted(m.name for m in pkgutil.iter_modules(locations) if not m.name.startswith("_"))


def entry_list(source: Source, key: str) -> list:
    entries = source.data.get(key) or []
    if not isinstance(entries, list):
        raise source.error(
            (key,), f"`{key}` must be a list", f"write `{key}:` then one `- ...` item per entry"
        )
    return entries


def check_mapping(
    source: Source, path: tuple, entry: Any, keys: tuple, what: str, example: str
) -> dict:
    if not isinstance(entry, dict):
        raise source.error(
            path, f"{what} must be a mapping, got {type_name(entry)}", f"write e.g. `{example}`"
        )
    for key in entry:
        if key not in keys:
            raise source.error(path + (key,), f"unknown key {key!r} in {what}", suggest(key, keys))
    return entry


def check_condition(context: Context, path: tuple, entry: dict) -> bool:
    """Evaluate ``if:`` / ``unless:`` (each must come out true or false) and ``if_set:`` /
    ``unless_set:`` (true when the value is a non-empty string, e.g. a file name argument)."""
    keep = True
    for key, wanted in (("if_set", True), ("unless_set", False)):
        if key in entry:
            value = context.substitute(entry[key], path + (key,))
            keep = keep and (value not in ("", None)) == wanted
    for key, wanted in (("if", True), ("unless", False)):
        if key not in entry:
            continue
        value = context.substitute(entry[key], path + (key,))
        if isinstance(value, str) and value.strip().lower() in ("true", "false"):
            value = value.strip().lower() == "true"
        if not isinstance(value, bool):
            raise context.source.error(
                path + (key,),
                f"`{key}:` must be true or false, got {value!r} ({type_name(value)})",
                f"use a bool argument, e.g. `{key}: $(arg record)` with `- {{name: record, default: false}}`",
            )
        keep = keep and value == wanted
    return keep


def check_command(source: Source, path: tuple, label: str, command: Any) -> list[str]:
    argv = shlex.split(command) if isinstance(command, str) else command
    if (
        not isinstance(argv, list)
        or not argv
        or not all(isinstance(a, str | int | float) for a in argv)
    ):
        raise source.error(
            path,
            f"{label}: `command` must be a non-empty list of strings",
            "write e.g. `command: [egoseek, record, -o, run.mcap]`",
        )
    argv = [format_value(a) for a in argv]
    if argv[0] in ("python", "python3"):  # the launcher's own interpreter (the venv's)
        argv[0] = sys.executable
    return argv


def check_params(
    source: Source,
    path: tuple,
    label: str,
    params: Any,
    declared: dict | None,
    module: str | None,
    ranges: dict[str, Range] | None = None,
) -> dict:
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise source.error(
            path,
            f"{label}: `params` must be a mapping of name -> value",
            "write e.g. `params: {rate: 30.0}`",
        )
    checked = {}
    for name, value in params.items():
        where = path + (name,)
        if declared is not None:
            if name not in declared:
                raise source.error(
                    where,
                    f"{label}: unknown parameter {name!r} ({module} declares: {', '.join(declared) or 'none'})",
                    suggest(name, declared),
                )
            try:
                value = check_param(value, declared[name])
            except ValueError as exc:
                default = json.dumps(declared[name])
                raise source.error(
                    where,
                    f"{label}: parameter {name!r} must be {exc}, got {value!r} ({type_name(value)})",
                    f"write e.g. `{name}: {default}` (the default)",
                ) from None
            check_in_range(source, where, label, name, value, (ranges or {}).get(name))
        try:
            json.dumps(value)
        except (TypeError, ValueError):
            raise source.error(
                where,
                f"{label}: parameter {name!r} is not plain data ({type_name(value)})",
                "use numbers, strings, booleans, lists and mappings (quote dates and such)",
            ) from None
        checked[name] = value
    return checked


def check_in_range(
    source: Source, where: tuple, label: str, name: str, value: Any, allowed: Range | None
) -> None:
    """A number outside its declared range, or a float that is not finite, is a LaunchError."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        return
    if allowed is not None and value not in allowed:
        raise source.error(
            where,
            f"{label}: parameter {name!r} must be in {allowed.text}, got {format_value(value)}",
            f"give a value in {allowed.text} ([ ] include the bound, ( ) leave it out)",
        )
    if isinstance(value, float) and not math.isfinite(value):
        raise source.error(
            where,
            f"{label}: parameter {name!r} must be a finite number, got {format_value(value)}",
            "give a finite number",
        )


def check_param(value: Any, default: Any) -> Any:
    """``value`` checked against the type of a declared default (ints widen to float)."""
    if default is None:
        return value
    if isinstance(default, bool):
        ok, expected = isinstance(value, bool), "true or false"
    elif isinstance(default, int):
        ok, expected = isinstance(value, int) and not isinstance(value, bool), "an integer"
    elif isinstance(default, float):
        ok, expected = isinstance(value, int | float) and not isinstance(value, bool), "a number"
        value = float(value) if ok else value
    elif isinstance(default, str):
        ok, expected = isinstance(value, str), "a string"
    elif isinstance(default, list | tuple):
        ok, expected = isinstance(value, list), "a list"
    elif isinstance(default, dict):
        ok, expected = isinstance(value, dict), "a mapping"
    else:
        ok, expected = True, ""
    if not ok:
        raise ValueError(expected)
    return value


def check_queues(
    source: Source, path: tuple, label: str, value: Any, env: dict[str, str]
) -> dict[str, Any]:
    """``queues: {topic: policy}``: the node's subscription queue overrides (EGOSEEK_QUEUES),
    each policy checked now (docs/runtime.md, Queues)."""
    from egoseek.runtime.queues import QueueError, QueuePolicy

    if value is None:
        return {}
    if not isinstance(value, dict) or not all(isinstance(k, str) for k in value):
        raise source.error(
            path,
            f"{label}: `queues` must be a mapping of topic -> queue policy",
            "write e.g. `queues: {camera/depth: latest, body/pose: 100}`",
        )
    if "EGOSEEK_QUEUES" in env:
        raise source.error(
            path, f"{label}: both `queues:` and env EGOSEEK_QUEUES are given", "keep `queues:`"
        )
    for topic, policy in value.items():
        try:
            QueuePolicy.parse(policy)
        except QueueError as exc:
            raise source.error(
                path + (topic,),
                f"{label}: queues: {topic}: {exc}",
                f"write e.g. `{topic}: latest`, `{topic}: 100` or `{topic}: {{keep_last: 100, max_bytes: 8MiB}}`",
            ) from None
    return dict(value)


def check_string_map(source: Source, path: tuple, label: str, value: Any) -> dict[str, str]:
    """``remap:`` or ``env:``: a mapping of names to names (values formatted as text)."""
    key = path[-1]
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(
        isinstance(v, str | int | float | bool) for v in value.values()
    ):
        raise source.error(
            path,
            f"{label}: `{key}` must be a mapping of name -> name",
            f"write e.g. `{key}: {{camera/depth: cam/depth}}`",
        )
    return {str(k): format_value(v) for k, v in value.items()}


def check_flag(source: Source, path: tuple, label: str, value: Any) -> bool:
    """``required:``, ``use_sim_time:``: true or false."""
    key = path[-1]
    if not isinstance(value, bool):
        raise source.error(
            path,
            f"{label}: `{key}` must be true or false, got {value!r} ({type_name(value)})",
            f"write `{key}: true` or `{key}: false` (or a bool argument: `{key}: $(arg NAME)`)",
        )
    return value


def check_respawn(source: Source, path: tuple, label: str, value: Any) -> Respawn | None:
    """``respawn: true`` or ``{delay, max_delay, max_retries}``; false or absent: no respawn."""
    fix = "write `respawn: true` or e.g. `respawn: {delay: 0.5, max_delay: 10, max_retries: 5}`"
    if value is False or value is None:
        return None
    if value is True:
        return Respawn()
    if not isinstance(value, dict):
        raise source.error(
            path, f"{label}: `respawn` must be true, false or a mapping, got {value!r}", fix
        )
    for key in value:
        if key not in RESPAWN_KEYS:
            raise source.error(
                path + (key,), f"{label}: unknown respawn key {key!r}", suggest(key, RESPAWN_KEYS)
            )
    spec = dict(dataclasses.asdict(Respawn()), **value)
    for key in ("delay", "max_delay"):
        number = spec[key]
        if isinstance(number, bool) or not isinstance(number, int | float) or number < 0:
            raise source.error(
                path + (key,),
                f"{label}: respawn {key} must be a number of seconds >= 0, got {number!r}",
                fix,
            )
    retries = spec["max_retries"]
    if retries is not None and (
        isinstance(retries, bool) or not isinstance(retries, int) or retries < 0
    ):
        raise source.error(
            path + ("max_retries",),
            f"{label}: respawn max_retries must be an integer >= 0 or null, got {retries!r}",
            fix,
        )
    if spec["max_delay"] < spec["delay"]:
        raise source.error(
            path + ("max_delay",),
            f"{label}: respawn max_delay ({spec['max_delay']}) is below delay ({spec['delay']})",
            "make max_delay >= delay",
        )
    return Respawn(float(spec["delay"]), float(spec["max_delay"]), retries)
