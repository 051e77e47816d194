"""Reading a launch file: YAML to plain Python values, remembering the line of every value.

Errors about a launch file must name the file and the line (``sim.yaml:14: ...``), but PyYAML's
``safe_load`` forgets where values came from. So we compose the YAML node graph ourselves and
convert it while recording the line of every value by its *path* (the tuple of keys and indices
that reaches it), e.g. ``("nodes", 2, "params", "rate")``.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml


class LaunchError(Exception):
    """A launch file (or its arguments) is wrong: one message with the file, the line and the fix."""

    def __init__(self, message: str, fix: str = "", where: str = ""):
        self.where = where
        self.fix = fix
        self.problem = message
        text = f"{where}: {message}" if where else message
        if fix:
            text += f". Fix: {fix}"
        super().__init__(text)


@dataclasses.dataclass
class Source:
    """One parsed launch file: its values and the line (1-based) of each path into them."""

    path: Path
    data: Any
    lines: dict[tuple, int]

    def where(self, path: tuple = ()) -> str:
        """``file:line`` for the value at ``path`` (or the nearest enclosing value we know)."""
        while path and path not in self.lines:
            path = path[:-1]
        line = self.lines.get(path, 1)
        return f"{display_path(self.path)}:{line}"

    def error(self, path: tuple, message: str, fix: str = "") -> LaunchError:
        return LaunchError(message, fix, self.where(path))


def display_path(path: Path) -> str:
    """The path relative to the working directory when it is inside it (shorter messages)."""
    try:
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


def load_source(path: Path) -> Source:
    """Parse ``path`` as YAML; a syntax error becomes a LaunchError naming its line and column."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise LaunchError(
            f"cannot read launch file {display_path(path)}: {exc.strerror}",
            "check the path, or name a packaged launch file (egoseek launch --list)",
        ) from None
    return parse_source(decode_text(data, path), path)


def decode_text(data: bytes, path: Path) -> str:
    """The file's text: YAML launch files are UTF-8; anything else is one LaunchError naming the
    first bad byte's offset and line (a file saved as Latin-1, or a binary file named by mistake)."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise LaunchError(
            f"launch file is not UTF-8 text: byte 0x{data[exc.start]:02x} at offset {exc.start} "
            f"(line {line}) is not valid UTF-8",
            "save the file as UTF-8 (e.g. iconv -f latin1 -t utf-8), or check it is the launch file",
            f"{display_path(path)}:{line}",
        ) from None


def parse_source(text: str, path: Path) -> Source:
    loader = yaml.SafeLoader(text)
    try:
        root = loader.get_single_node()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = f"{mark.line + 1}:{mark.column + 1}" if mark else "1"
        problem = exc.problem or exc.context or "invalid YAML"
        if exc.problem and exc.context and exc.context_mark:  # where the unclosed thing began
            problem += f" ({exc.context} that starts at line {exc.context_mark.line + 1})"
        raise LaunchError(
            f"YAML syntax error: {problem}",
            "check indentation, colons, brackets and quotes at that spot (quote a value "
            "that contains ': ' or starts with one of * & ! { [ |)",
            f"{display_path(path)}:{line}",
        ) from None
    except yaml.YAMLError as exc:
        raise LaunchError(
            f"YAML error: {exc}", "check the file is YAML text", display_path(path)
        ) from None
    finally:
        loader.dispose()
    if root is None:
        raise LaunchError(
            "the launch file is empty",
            "add at least a `nodes:` list (see egoseek launch --help)",
            f"{display_path(path)}:1",
        )
    lines: dict[tuple, int] = {}
    source = Source(path, None, lines)
    source.data = _convert(root, (), loader, source)
    return source


def _convert(node: yaml.Node, path: tuple, loader: yaml.SafeLoader, source: Source) -> Any:
    source.lines[path] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        loader.flatten_mapping(node)  # YAML merge keys (<<: *defaults)
        result: dict[Any, Any] = {}
        for key_node, value_node in node.value:
            key = loader.construct_object(key_node, deep=True)
            if not isinstance(key, str | int | float | bool):
                raise source.error(
                    path, f"mapping key {key!r} is not a plain value", "use a name as the key"
                )
            if key in result:
                source.lines[path + (key,)] = key_node.start_mark.line + 1
                raise source.error(
                    path + (key,), f"duplicate key {key!r}", "keep one of the two entries"
                )
            result[key] = _convert(value_node, path + (key,), loader, source)
            source.lines[path + (key,)] = key_node.start_mark.line + 1
        return result
    if isinstance(node, yaml.SequenceNode):
        return [_convert(item, path + (i,), loader, source) for i, item in enumerate(node.value)]
    return loader.construct_object(node, deep=True)
