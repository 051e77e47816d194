"""A node's parameters, declared once as a dataclass: each one's name, type, default, range, doc.

A node module declares them at module level (cheap to import: nothing but this module)::

    @dataclass(frozen=True)
    class Params:
        rate: float = param(30.0, "frames per second", "(0, inf)")
        size: int = param(84, "image side (pixels)", "[1, 4096]")

and reads them in ``main()`` with ``p = node.params(Params)`` (``p.rate``, ``p.size``). The one
declaration serves three readers, so they cannot drift apart: the launcher checks a launch file's
``params`` against it before anything starts (names it does not declare, wrong types, numbers
outside their range), the node reads its values through it, and ``egoseek node params NAME``
prints it. Ranges are intervals (``[`` ``]`` include the bound, ``(`` ``)`` leave it out, ``inf``
is no bound; launch/ranges.py reads them); a parameter's type is its default's (an int is
accepted for a float).
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Callable
from typing import Any, TypeVar

from .params import ParamError

P = TypeVar("P")
TYPES = (bool, int, float, str)  # what a launch file (YAML) or EGOSEEK_PARAMS (JSON) can give


def param(default: Any, doc: str, range: str | None = None) -> Any:
    """One parameter's dataclass field: ``default``, a line of ``doc`` (what it does, its units,
    what 0 or "" means) and, for a number, the interval it must lie in."""
    return dataclasses.field(default=default, metadata={"doc": doc, "range": range})


@dataclasses.dataclass(frozen=True)
class ParamInfo:
    """What ``egoseek node params`` prints about one parameter."""

    name: str
    type: str
    default: Any
    range: str | None
    doc: str


def param_infos(cls: type) -> list[ParamInfo]:
    """The parameters ``cls`` declares, in order; TypeError when it is not a dataclass of
    :func:`param` fields whose defaults have their annotated types (its author's bug)."""
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise TypeError(
            f"{cls!r} is not a dataclass: declare `@dataclass(frozen=True) class Params`"
        )
    hints = typing.get_type_hints(cls)
    infos = []
    for field in dataclasses.fields(cls):
        kind, default = hints[field.name], field.default
        if kind not in TYPES:
            raise TypeError(
                f"parameter {field.name!r}: type {kind!r} is not one of bool, int, float, str"
            )
        if type(default) is not kind and not (kind is float and type(default) is int):
            raise TypeError(
                f"parameter {field.name!r}: default {default!r} is not a {kind.__name__}"
            )
        default = float(default) if kind is float else default  # the launcher checks by it
        doc = field.metadata.get("doc", "")
        infos.append(
            ParamInfo(field.name, kind.__name__, default, field.metadata.get("range"), doc)
        )
    return infos


def param_defaults(cls: type) -> dict[str, Any]:
    """``{name: default}`` of ``cls``'s parameters: the types a launch file must give."""
    return {info.name: info.default for info in param_infos(cls)}


def param_ranges(cls: type) -> dict[str, str]:
    """``{name: interval text}`` of ``cls``'s parameters that declare a range."""
    return {info.name: info.range for info in param_infos(cls) if info.range is not None}


def read_params(cls: type[P], given: dict[str, Any], get: Callable[[str, Any], Any]) -> P:
    """``cls`` filled with ``get(name, default)`` for each parameter; a ``given`` name that
    ``cls`` does not declare is a :class:`ParamError` naming what it declares."""
    defaults = param_defaults(cls)
    unknown = sorted(set(given) - defaults.keys())
    if unknown:
        raise ParamError(
            f"unknown parameter(s) {', '.join(map(repr, unknown))}; "
            f"this node declares: {', '.join(defaults)}"
        )
    return cls(**{name: get(name, default) for name, default in defaults.items()})
