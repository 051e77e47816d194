"""The ``egoseek`` command line, modelled on ``ros2``: one verb per job, ``--help`` on each.

Each area of the project registers its own verbs (and ``bench`` targets) from its ``cli`` module,
so this file only assembles them. Heavy imports (torch, pyvista, trimesh) belong inside the
handlers, so that ``egoseek topic list`` starts fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from egoseek import __version__

# module -> what it adds; each has register(commands, bench) -> None
COMMAND_MODULES = (
    "egoseek.runtime.cli",  # topic, node, service, bench transport
    "egoseek.runtime.keys_cli",  # keys
    "egoseek.launch.cli",  # launch
    "egoseek.logs.cli",  # record, play, log
    "egoseek.scene_cli",  # scene show|export|info, bench scene
    "egoseek.sim_cli",  # render, bench render|env
    "egoseek.hardware.cli",  # servo-emulator, servo, bench servo
    "egoseek.learning.cli",  # train, eval, bench train|scale
    "egoseek.motion.cli",  # demo, eval-fullbody, bench pipeline
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="egoseek",
        description=(
            "Learned egocentric object search as a ZeroMQ node graph. "
            "Start with `egoseek demo`; every verb has --help."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"egoseek {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench = commands.add_parser(
        "bench",
        help="measure performance against a baseline taken in the same run",
        description="Benchmarks print a table, or JSON with --json. They are not tests.",
    )
    bench_targets = bench.add_subparsers(dest="target", metavar="TARGET")
    bench.set_defaults(func=lambda args: bench.print_help() or 2)
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        register = getattr(module, "register", None)
        if register is not None:
            register(commands, bench_targets)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
