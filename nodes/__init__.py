"""egoseek's node processes: one module per node, run as ``python -m egoseek.nodes.NAME``.

A launch file names a node by its module (``node: camera``). Each module follows one shape, so
that the launcher can check a launch file before starting anything (docs/launch.md):

- ``@dataclass(frozen=True) class Params`` at module level: every parameter the node reads, each
  a field ``name: type = param(default, "what it does", "[0, inf)")`` with its type, default,
  one line of doc and, for a number, its range (runtime/node_params.py). The launcher checks a
  launch file against it before anything starts, ``node.params(Params)`` reads the values in
  ``main()``, and ``egoseek node params NAME`` prints it;
- heavy imports (torch, trimesh, the runtime) inside ``main()``, so importing the module is cheap;
- ``def main() -> None`` and ``if __name__ == "__main__": main()``.

Nodes are thin: they wire library classes (sim/, learning/, motion/, hardware/) to topics and
services. The ``example_*`` modules are the small graph of launch/example.yaml.
"""
