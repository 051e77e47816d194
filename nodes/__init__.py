"""egoseek's node processes: one module per node, run as ``python -m egoseek.nodes.NAME``.

A launch file names a node by its module (``node: camera``). Each module follows one shape, so
that the launcher can check a launch file before starting anything (docs/launch.md):

- ``PARAMS = {"rate": 30.0, ...}`` at module level: every parameter the node reads, with its
  default; the default's type is the type a launch file must give;
- ``RANGES = {"rate": "[0, inf)", ...}`` (optional): the interval each numeric parameter must lie
  in (launch/ranges.py), so that a bad value stops the launch before anything starts;
- heavy imports (torch, trimesh, the runtime) inside ``main()``, so importing the module is cheap;
- ``def main() -> None`` and ``if __name__ == "__main__": main()``.

Nodes are thin: they wire library classes (sim/, learning/, motion/, hardware/) to topics and
services. The ``example_*`` modules are the small graph of launch/example.yaml.
"""
