"""The learning package's modules import each other without a cycle (module level or inside
functions): a cycle makes the package read as one lump, and a lazy import inside a function hides
one rather than removing it."""

from __future__ import annotations

import ast
from pathlib import Path

LEARNING = Path(__file__).resolve().parents[1] / "learning"
PACKAGE = "egoseek.learning"


def learning_imports(path: Path) -> set[str]:
    """The learning modules ``path`` imports, anywhere in it (relative or absolute)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.ImportFrom):
            continue
        if node.level == 1:
            base = node.module
        elif node.level == 0 and (node.module or "").startswith(PACKAGE + "."):
            base = node.module[len(PACKAGE) + 1 :]
        else:
            continue
        names = [base] if base else [alias.name for alias in node.names]
        found.update(name.split(".")[0] for name in names)
    return found - {path.stem}


def import_graph() -> dict[str, set[str]]:
    modules = {p.stem: p for p in LEARNING.glob("*.py") if p.stem != "__init__"}
    return {name: learning_imports(path) & modules.keys() for name, path in modules.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (its modules in order, the first repeated), or None."""
    done: set[str] = set()

    def visit(name: str, path: list[str]) -> list[str] | None:
        if name in path:
            return path[path.index(name) :] + [name]
        if name in done:
            return None
        for imported in sorted(graph[name]):
            cycle = visit(imported, path + [name])
            if cycle:
                return cycle
        done.add(name)
        return None

    for name in sorted(graph):
        cycle = visit(name, [])
        if cycle:
            return cycle
    return None


def test_find_cycle_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set(), "c": {"a", "b"}}) is None


def test_learning_modules_import_without_cycles():
    cycle = find_cycle(import_graph())
    assert cycle is None, "learning/ modules import in a circle: " + " -> ".join(cycle)
