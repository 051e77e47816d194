"""What a launch file describes, once read and checked: the nodes to run and how.

:func:`load_launch` reads a launch file (and the files it includes), binds its arguments,
applies substitutions and conditions, and checks every node against its module's declared
``Params`` (runtime/node_params.py: names, types, ranges) -- all before any process starts. Any
mistake raises one :class:`LaunchError` that names the file, the line and the fix.
"""

from __future__ import annotations

import dataclasses
import importlib
import importlib.util
import re
import sys
from pathlib import Path
from typing import Any

from egoseek.runtime.node_params import param_defaults, param_ranges

from .arguments import (
    Argument,
    Context,
    check_argument,
    declare_arguments,
    suggest,
)
from .fields import (
    NODE_PACKAGE,
    Respawn,
    check_command,
    check_condition,
    check_flag,
    check_mapping,
    check_params,
    check_queues,
    check_respawn,
    check_string_map,
    entry_list,
    node_modules,
)
from .ranges import Range, parse_range
from .source import LaunchError, Source, display_path, load_source

PACKAGE_DIR = Path(__file__).resolve().parent  # egoseek.launch: the shipped *.yaml files
TOP_KEYS = ("description", "arguments", "include", "nodes")
INCLUDE_KEYS = ("file", "arguments", "if", "unless", "if_set", "unless_set")
NODE_KEYS = (
    "name", "node", "command", "params", "remap", "respawn", "required",
    "if", "unless", "if_set", "unless_set", "use_sim_time", "env", "queues",
)  # fmt: skip
NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_\-]*")


@dataclasses.dataclass
class NodeSpec:
    """One process of the graph."""

    name: str
    argv: list[str]
    module: str | None = None  # egoseek.nodes.X, or None for a `command:` entry
    params: dict[str, Any] = dataclasses.field(default_factory=dict)
    remap: dict[str, str] = dataclasses.field(default_factory=dict)
    respawn: Respawn | None = None
    required: bool = False
    use_sim_time: bool = False
    env: dict[str, str] = dataclasses.field(default_factory=dict)
    queues: dict[str, Any] = dataclasses.field(default_factory=dict)  # topic -> queue policy
    where: str = ""  # file:line of the entry

    def to_json(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data["respawn"] = dataclasses.asdict(self.respawn) if self.respawn else None
        return data


@dataclasses.dataclass
class LaunchGraph:
    """The resolved graph: the top file's argument values, the nodes, those skipped by `if:`."""

    file: Path
    arguments: dict[str, Any]
    declared: list[Argument]
    nodes: list[NodeSpec]
    skipped: list[str]

    def to_json(self) -> dict[str, Any]:
        return {
            "file": str(self.file),
            "arguments": self.arguments,
            "nodes": [node.to_json() for node in self.nodes],
            "skipped": self.skipped,
        }


def packaged_launch_files() -> dict[str, Path]:
    """NAME -> path of the launch files shipped in egoseek.launch (``egoseek launch sim``)."""
    return {p.stem: p for p in sorted(PACKAGE_DIR.glob("*.yaml"))}


def find_launch_file(target: str) -> Path:
    """A path to a launch file, or the NAME of a packaged one (``sim`` -> launch/sim.yaml)."""
    path = Path(target).expanduser()
    if path.is_file():
        return path
    packaged = packaged_launch_files()
    if target in packaged:
        return packaged[target]
    raise LaunchError(
        f"no launch file {target!r}",
        f"give a path to a .yaml file or a packaged name: {', '.join(packaged) or 'none shipped'}",
    )


def parse_cli_arguments(tokens: list[str]) -> dict[str, str]:
    """``["head:=dynamixel", "record:=true"]`` -> ``{"head": "dynamixel", "record": "true"}``."""
    given: dict[str, str] = {}
    for token in tokens:
        name, sep, value = token.partition(":=")
        if not sep or not NAME.fullmatch(name):
            raise LaunchError(
                f"command line: {token!r} is not an argument",
                "write launch arguments as NAME:=VALUE, e.g. head:=dynamixel",
            )
        given[name] = value
    return given


def load_launch(target: str | Path, arguments: dict[str, Any] | None = None) -> LaunchGraph:
    """Read and check a launch file; ``arguments`` are the command line's (text) values."""
    path = find_launch_file(str(target))
    graph = LaunchGraph(path, {}, [], [], [])
    _Reader(graph).read(path, dict(arguments or {}), "command line", [])
    return graph


class _Reader:
    """Reads one launch file after another (includes) into one graph."""

    def __init__(self, graph: LaunchGraph):
        self.graph = graph
        self.where_named: dict[str, str] = {}  # node name -> file:line, to catch duplicates
        self.modules: dict[str, dict | None] = {}
        self.ranges: dict[str, dict[str, Range]] = {}  # module -> its parameters' ranges

    def read(self, path: Path, given: dict[str, Any], origin: str, stack: list[Path]) -> None:
        resolved = path.resolve()
        if resolved in stack:
            chain = " -> ".join(display_path(p) for p in [*stack, resolved])
            raise LaunchError(f"{origin}: include cycle {chain}", "remove one of the includes")
        source = load_source(path)
        if not isinstance(source.data, dict):
            raise source.error(
                (),
                "a launch file must be a mapping",
                "start with `nodes:` (see egoseek launch --help)",
            )
        for key in source.data:
            if key not in TOP_KEYS:
                raise source.error((key,), f"unknown top-level key {key!r}", suggest(key, TOP_KEYS))
        declared = declare_arguments(source)
        values = self._bind(source, declared, given, origin)
        if not stack:
            self.graph.arguments, self.graph.declared = values, declared
        context = Context(source, values)
        for index, entry in enumerate(entry_list(source, "include")):
            self._include(context, index, entry, [*stack, resolved])
        for index, entry in enumerate(entry_list(source, "nodes")):
            node = self._node(context, ("nodes", index), entry)
            if node is not None:
                self.graph.nodes.append(node)

    def _bind(self, source: Source, declared: list[Argument], given: dict, origin: str) -> dict:
        names = {a.name: a for a in declared}
        from_cli = origin == "command line"
        for name in given:
            if name not in names:
                raise LaunchError(
                    f"{origin}: {display_path(source.path)} has no argument {name!r}",
                    f"{suggest(name, names)} ({display_path(source.path)} declares: "
                    f"{', '.join(names) or 'none'})",
                )
        values: dict[str, Any] = {}
        for argument in declared:
            if argument.name in given:
                raw = given[argument.name]
            elif not argument.required:
                raw = Context(source, values).substitute(argument.default, ())
            else:
                how = f"{argument.name}:=VALUE" if from_cli else f"`{argument.name}: VALUE`"
                raise LaunchError(
                    f"{origin}: missing argument {argument.name!r} (declared at {argument.where})",
                    f"add {how}"
                    + (
                        " to the command line" if from_cli else " under this include's `arguments:`"
                    ),
                )
            try:
                values[argument.name] = check_argument(argument, raw)
            except ValueError as exc:
                raise LaunchError(
                    f"{origin}: {exc} (declared at {argument.where})", argument.example()
                ) from None
        return values

    def _include(self, context: Context, index: int, entry: Any, stack: list[Path]) -> None:
        source, path = context.source, ("include", index)
        if isinstance(entry, str):
            entry = {"file": entry}
        entry = check_mapping(
            source,
            path,
            entry,
            INCLUDE_KEYS,
            "an include",
            "- {file: base.yaml, arguments: {rate: 10}}",
        )
        if not check_condition(context, path, entry):
            return
        entry = context.substitute(entry, path)
        if not isinstance(entry.get("file"), str):
            raise source.error(
                path,
                "an include needs `file:` (a path or a packaged name)",
                "write e.g. `- {file: base.yaml, arguments: {rate: 10}}`",
            )
        target = Path(entry["file"]).expanduser()
        if not target.is_absolute():
            target = source.path.parent / target
        if not target.is_file():
            packaged = packaged_launch_files()
            if entry["file"] not in packaged:
                raise source.error(
                    path + ("file",),
                    f"included file {entry['file']!r} not found (looked for {display_path(target)})",
                    "paths are relative to the including file; or name a packaged file: "
                    + ", ".join(packaged),
                )
            target = packaged[entry["file"]]
        arguments = entry.get("arguments") or {}
        if not isinstance(arguments, dict):
            raise source.error(
                path + ("arguments",),
                "an include's `arguments` must be a mapping",
                "write e.g. `arguments: {rate: 10, head: sim}`",
            )
        self.read(target, arguments, source.where(path), stack)

    def _node(self, context: Context, path: tuple, entry: Any) -> NodeSpec | None:
        source = context.source
        entry = check_mapping(
            source, path, entry, NODE_KEYS, "a node", "- {name: camera, node: camera}"
        )
        if not check_condition(context, path, entry):
            label = entry.get("name", "?")
            self.graph.skipped.append(f"{label} ({source.where(path)})")
            return None
        entry = context.substitute(entry, path)
        name = entry.get("name")
        if not isinstance(name, str) or not NAME.fullmatch(name):
            raise source.error(
                path + ("name",) if "name" in entry else path,
                f"a node needs a `name` of letters, digits, _ and -, got {name!r}",
                "add e.g. `name: camera`",
            )
        if name in self.where_named:
            raise source.error(
                path + ("name",),
                f"node name {name!r} is used twice (first at {self.where_named[name]})",
                "give each node its own name",
            )
        self.where_named[name] = source.where(path)
        label, at = f"node {name!r}", lambda key: path + (key,)
        spec = NodeSpec(name=name, argv=[], where=source.where(path))
        declared = self._program(spec, source, path, label, entry)
        spec.params = check_params(
            source, at("params"), label, entry.get("params"), declared, spec.module,
            self.ranges.get(spec.module),
        )  # fmt: skip
        spec.remap = check_string_map(source, at("remap"), label, entry.get("remap"))
        spec.env = check_string_map(source, at("env"), label, entry.get("env"))
        spec.queues = check_queues(source, at("queues"), label, entry.get("queues"), spec.env)
        spec.respawn = check_respawn(source, at("respawn"), label, entry.get("respawn", False))
        spec.required = check_flag(source, at("required"), label, entry.get("required", False))
        spec.use_sim_time = check_flag(
            source, at("use_sim_time"), label, entry.get("use_sim_time", False)
        )
        return spec

    def _program(
        self, spec: NodeSpec, source: Source, path: tuple, label: str, entry: dict
    ) -> dict | None:
        """Fill in what the node runs (``node:`` or ``command:``); returns the module's declared
        parameters' defaults."""
        if ("node" in entry) == ("command" in entry):
            raise source.error(
                path,
                f"{label} needs exactly one of `node:` (a module of egoseek.nodes) and `command:`",
                "write e.g. `node: camera` to run python -m egoseek.nodes.camera",
            )
        if "command" in entry:
            spec.argv = check_command(source, path + ("command",), label, entry["command"])
            return None
        spec.module, declared = self._module(source, path + ("node",), label, entry["node"])
        spec.argv = [sys.executable, "-m", spec.module]
        return declared

    @staticmethod
    def _declared(
        source: Source, path: tuple, label: str, loaded: Any
    ) -> tuple[dict | None, dict[str, Range]]:
        """The module's ``Params`` dataclass (runtime/node_params.py) as ``({name: default},
        {name: range})``; ``(None, {})`` without one. A bad declaration is its author's bug."""
        declared = getattr(loaded, "Params", None)
        if declared is None:
            return None, {}
        try:
            ranges = param_ranges(declared)
            return param_defaults(declared), {n: parse_range(t) for n, t in ranges.items()}
        except (TypeError, ValueError) as exc:
            raise source.error(
                path,
                f"{label}: {loaded.__name__}.Params: {exc}",
                'declare e.g. `rate: float = param(30.0, "frames per second", "(0, inf)")`',
            ) from None

    def _module(
        self, source: Source, path: tuple, label: str, module: Any
    ) -> tuple[str, dict | None]:
        """Check that egoseek.nodes.<module> exists and has main(); return it and its declared
        parameters' defaults."""
        available = node_modules()
        if not isinstance(module, str) or module not in available:
            raise source.error(
                path,
                f"{label}: unknown node module {module!r} (no {NODE_PACKAGE}.{module})",
                f"{suggest(module, available)} (available: {', '.join(available)})",
            )
        full = f"{NODE_PACKAGE}.{module}"
        if full not in self.modules:
            try:
                loaded = importlib.import_module(full)
            except Exception as exc:  # noqa: BLE001 -- any import failure is the module's bug
                raise source.error(
                    path,
                    f"{label}: importing {full} failed: {type(exc).__name__}: {exc}",
                    "fix the module, or its dependencies (node modules import heavy libraries inside main())",
                ) from None
            if not callable(getattr(loaded, "main", None)):
                raise source.error(
                    path, f"{label}: {full} has no main() function", "add `def main() -> None:`"
                )
            self.modules[full], self.ranges[full] = self._declared(source, path, label, loaded)
        return full, self.modules[full]
