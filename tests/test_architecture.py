"""The layering rules of docs/architecture.md, checked on the code, so the page cannot go stale.

Every import of every module (at module level or inside a function: a lazy import still ties
the two together) is read with ``ast`` and resolved to one of our modules. Each module belongs to
an area (its folder, or ``app`` for the command line), and an area may import only the areas
the page lists for it. A new folder fails here until the page and ``ALLOWED`` place it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parents[1]

# area -> the areas its modules may import (besides itself and "base"); docs/architecture.md
ALLOWED: dict[str, set[str]] = {
    "base": set(),  # egoseek/__init__.py (the version) and egoseek/lazy.py
    "messages": set(),
    "runtime": {"messages"},
    "logs": {"messages", "runtime"},
    "sim": set(),
    "hardware": {"messages"},
    "learning": {"sim", "messages"},
    "motion": {"learning", "sim", "messages"},
    "foxglove": {"logs", "sim", "messages", "runtime"},
    "viewer": {"logs", "motion", "sim", "messages"},
    "launch": {"runtime", "messages"},
    "nodes": set(
        "messages runtime logs sim hardware learning motion foxglove viewer launch".split()
    ),
    "app": set(),  # the command line may import anything: checked separately below
}
# Modules named so are the command line of their folder (``egoseek`` registers their verbs):
# they may import anything, and nothing but the command line may import them.
APP_NAMES = {"cli", "bench", "demo", "__main__"}
APP_MODULES = {"egoseek.sim_cli", "egoseek.scene_cli"}
BASE_MODULES = {"egoseek", "egoseek.lazy"}


def package_dirs() -> dict[str, Path]:
    """``egoseek.*`` package name -> its folder, as pyproject.toml maps them."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = config["package-dir"]
    return {name: ROOT / dirs[name] for name in dirs if name != "egoseek.layouts"}


def all_modules() -> dict[str, Path]:
    """Every module of the project, by its import name."""
    modules: dict[str, Path] = {}
    for package, folder in package_dirs().items():
        for path in folder.rglob("*.py"):
            parts = [p for p in path.relative_to(folder).with_suffix("").parts if p != "__init__"]
            name = ".".join([package, *parts])
            modules.setdefault(name, path)  # egoseek/ holds no sim/ etc.: no clash
    return modules


def area(module: str) -> str:
    if module in BASE_MODULES:
        return "base"
    parts = module.split(".")
    if module in APP_MODULES or parts[-1] in APP_NAMES or parts[-1].endswith("_cli"):
        return "app"
    if module == "egoseek.cli":
        return "app"
    return parts[1]


def imported(path: Path, module: str, modules: dict[str, Path]) -> set[str]:
    """Our modules that ``module`` (the file ``path``) imports, resolved to the longest known name."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                package = module.split(".")
                if path.name != "__init__.py":
                    package = package[:-1]
                package = package[: len(package) - node.level + 1]
                base = ".".join(package + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names.update(f"{base}.{alias.name}" for alias in node.names)
            names.add(base)
    found = set()
    for name in names:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        if name and name != module:
            found.add(name)
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = all_modules()
    return {name: imported(path, name, modules) for name, path in modules.items()}


def test_every_module_has_an_area_on_the_page(graph):
    unknown = sorted({area(m) for m in graph} - ALLOWED.keys())
    assert not unknown, f"areas not placed in docs/architecture.md and ALLOWED: {unknown}"


def test_no_import_runs_up_the_layers(graph):
    wrong = []
    for module, targets in graph.items():
        source = area(module)
        if source == "app":
            continue
        for target in targets:
            to = area(target)
            if to == "app":
                wrong.append(f"{module} -> {target} (a library imports the command line)")
            elif to not in ALLOWED[source] | {source, "base"}:
                wrong.append(f"{module} -> {target} ({source} may not import {to})")
    assert not wrong, "imports docs/architecture.md forbids:\n" + "\n".join(sorted(wrong))


def cycles(graph: dict[str, set[str]]) -> list[set[str]]:
    """The import circles of ``graph``: its strongly connected parts of two or more modules."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found: list[set[str]] = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            part = set()
            while True:
                w = stack.pop()
                part.add(w)
                if w == v:
                    break
            if len(part) > 1:
                found.append(part)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_cycles_finds_a_circle():
    assert cycles({"a": {"b"}, "b": {"a", "c"}, "c": set()}) == [{"a", "b"}]


def test_no_import_circles_between_files(graph):
    found = [sorted(c) for c in cycles(graph)]
    assert not found, f"import circles: {found}"
