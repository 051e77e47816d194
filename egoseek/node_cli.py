"""``egoseek node params NAME``: what a node module declares it reads, without a running graph.

It prints the module's ``Params`` dataclass (runtime/node_params.py), the same declaration the
launcher checks launch files against, so what it shows is what a launch file may give.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import sys


def node_params(args: argparse.Namespace) -> int:
    """Print each parameter of node ``args.name`` (name, type, default, range, doc); exit 2
    with one line listing the nodes when there is no such node."""
    from egoseek.launch.fields import NODE_PACKAGE, node_modules
    from egoseek.runtime.node_params import param_infos

    names = node_modules()
    if args.name not in names:
        print(f"error: unknown node {args.name!r}; nodes: {', '.join(names)}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"{NODE_PACKAGE}.{args.name}")
    declared = getattr(module, "Params", None)
    infos = param_infos(declared) if declared is not None else []
    if args.json:
        rows = [dataclasses.asdict(info) for info in infos]
        print(json.dumps({"node": args.name, "params": rows}, indent=2))
        return 0
    summary = (declared.__doc__ or "").strip().splitlines()[0] if declared else ""
    print(f"{args.name} (python -m {NODE_PACKAGE}.{args.name}): {summary or 'no parameters'}")
    table = [("name", "type", "default", "range", "doc")]
    table += [(i.name, i.type, json.dumps(i.default), i.range or "-", i.doc) for i in infos]
    widths = [max(len(row[k]) for row in table) for k in range(4)]
    for row in table:
        print(
            "  "
            + "  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths, strict=True))
            + "  "
            + row[4]
        )
    return 0
