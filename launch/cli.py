"""``egoseek launch``: run a graph from a YAML launch file (see docs/launch.md)."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile

from egoseek.runtime.cli import add_key_options, apply_key_options

EPILOG = """\
examples:
  egoseek launch example --duration 10          # the packaged launch/example.yaml, 10 s
  egoseek launch sim head:=dynamixel            # NAME:=VALUE sets a launch argument
  egoseek launch launch/sim.yaml --print        # the resolved graph; starts nothing
  egoseek launch sim --show-args                # the arguments a file takes
  egoseek launch example --isolated             # a private hub directory for this run
  egoseek launch --list                         # the packaged launch files

two machines (tcp needs CURVE keys: `egoseek keys --help`, docs/security.md):
  robot$   egoseek launch rig-robot --hub tcp://10.0.0.2:7400 --keys ~/.egoseek/keys
  station$ egoseek launch rig-station --hub tcp://10.0.0.2:7400 --keys ~/.egoseek/keys --no-hub

a launch file:
  description: camera and listener
  arguments:
    - {name: rate, default: 30.0, description: frames per second}
    - {name: record, default: false, type: bool}
  include:
    - {file: base.yaml, arguments: {rate: $(arg rate)}}   # relative to this file
  nodes:
    - name: camera
      node: example_camera           # runs python -m egoseek.nodes.example_camera
      params: {rate: $(arg rate)}    # checked against the module's Params
      remap: {camera/depth: cam/depth}
      respawn: {delay: 0.5, max_delay: 10, max_retries: 5}   # or respawn: true
    - name: listener
      node: example_listener
      required: true                 # when it exits, everything stops
    - name: recorder
      command: [egoseek, record, -o, run.mcap]
      if: $(arg record)

Ctrl-C (or SIGTERM) stops the nodes with SIGINT, then SIGTERM, then SIGKILL, then the hub.
Exit code: 0 when all went well, 1 when a node failed, 2 for a bad launch file or argument.
"""


class _IntermixedParser(argparse.ArgumentParser):
    """Lets ``NAME:=VALUE`` words come after options (``launch sim --duration 5 head:=sim``)."""

    _inside = False

    def parse_known_args(self, args=None, namespace=None):
        if self._inside:
            return super().parse_known_args(args, namespace)
        self._inside = True
        try:
            return self.parse_known_intermixed_args(args, namespace)
        finally:
            self._inside = False


def register(commands, bench) -> None:
    parser = commands.add_parser(
        "launch",
        help="run a node graph from a YAML launch file",
        description=(
            "Start the hub, then every node of a launch file as its own process, with prefixed "
            "output; respawn, stop and clean up as the file says. The file is checked before "
            "anything starts."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.__class__ = _IntermixedParser
    parser.add_argument(
        "target",
        nargs="?",
        metavar="FILE|NAME",
        help="a launch file, or a packaged name (sim, rig, example)",
    )
    parser.add_argument("arguments", nargs="*", metavar="NAME:=VALUE", help="launch arguments")
    parser.add_argument("--duration", type=float, metavar="S", help="stop cleanly after S seconds")
    parser.add_argument(
        "--print",
        "--dry-run",
        dest="dry_run",
        action="store_true",
        help="show the resolved graph and exit; starts nothing",
    )
    parser.add_argument(
        "--show-args", action="store_true", help="list the file's arguments and exit"
    )
    parser.add_argument(
        "--list", action="store_true", help="list the packaged launch files and exit"
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="machine-readable output for --print, --show-args, --list",
    )
    hub = parser.add_mutually_exclusive_group()
    hub.add_argument(
        "--hub",
        metavar="ADDRESS",
        help="hub address: a directory (ipc) or tcp://HOST:PORT (default: $EGOSEEK_HUB or /tmp/egoseek-$UID/default)",
    )
    hub.add_argument(
        "--isolated",
        action="store_true",
        help="run the hub in a fresh private directory (printed), removed at exit",
    )
    parser.add_argument(
        "--no-hub",
        action="store_true",
        help="join the hub already running at the address instead of starting one",
    )
    add_key_options(parser)
    parser.add_argument(
        "--bind",
        metavar="ADDRESS",
        help="tcp: the interface the nodes listen on (default: the one that reaches the hub; "
        "0.0.0.0 for every interface)",
    )
    parser.add_argument(
        "--sigint-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="after SIGINT, wait S seconds before SIGTERM (default 5)",
    )
    parser.add_argument(
        "--sigterm-timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="after SIGTERM, wait S seconds before SIGKILL (default 3)",
    )
    parser.set_defaults(func=run)
    _register_bench(bench)


def _register_bench(bench) -> None:
    parser = bench.add_parser(
        "launch",
        help="launcher overhead: time to the first frame, to respawn, to stop",
        description=(
            "Time from starting `egoseek launch example` to the first camera/depth frame, from "
            "SIGKILL of the camera to its successor's first frame, and from SIGINT to exit; "
            "against the hub and camera started by hand, in alternating runs (see launch/bench.py)."
        ),
        epilog="examples:\n  egoseek bench launch --runs 5 --json",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--runs", type=int, default=3, help="runs of each (default 3; medians)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(func=_bench)


def _bench(args: argparse.Namespace) -> int:
    from .bench import main

    return main(args)


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    from .graph import find_launch_file, load_launch, packaged_launch_files, parse_cli_arguments
    from .runner import describe, format_graph
    from .source import LaunchError

    if args.list:
        return _list(packaged_launch_files(), args.json)
    if not args.target:
        return _fail("name a launch file or a packaged name (egoseek launch --list); see --help")
    if args.duration is not None and args.duration < 0:
        return _fail("--duration must be >= 0 seconds")
    if args.no_hub and args.isolated:
        return _fail("--no-hub joins a running hub, --isolated starts a fresh one: pick one")
    apply_key_options(args)
    if args.bind:
        from egoseek.runtime.security import BIND_ENV

        os.environ[BIND_ENV] = args.bind
    try:
        if args.show_args:
            return _show_args(find_launch_file(args.target), args.json)
        graph = load_launch(args.target, parse_cli_arguments(args.arguments))
    except LaunchError as exc:
        return _fail(str(exc))
    if args.dry_run:
        hub = "a fresh directory under /tmp (--isolated)" if args.isolated else _hub(args.hub)
        if hub is None:
            return 2
        if args.json:
            print(json.dumps(describe(graph, hub, not args.no_hub), indent=2))
        else:
            print(format_graph(graph, hub, not args.no_hub))
        return 0
    if not args.isolated:
        hub = _hub(args.hub)
        if hub is None or _check_transport(hub, start_hub=not args.no_hub) is None:
            return 2
        return _launch(graph, hub, args)
    directory = tempfile.mkdtemp(prefix="egoseek-run-", dir="/tmp")
    try:
        print(f"[launch] isolated hub: EGOSEEK_HUB={directory} egoseek topic list", file=sys.stderr)
        return _launch(graph, directory, args)
    finally:
        shutil.rmtree(directory, ignore_errors=True)


def _hub(address: str | None) -> str | None:
    """The hub address as text ($EGOSEEK_HUB or the default when None); None after an error."""
    from egoseek.runtime import AddressError, parse_hub_address

    try:
        parsed = parse_hub_address(address)
        parsed.registry  # noqa: B018 -- raises when an ipc path is too long for a unix socket
    except AddressError as exc:
        _fail(str(exc))
        return None
    return str(parsed)


def _check_transport(hub: str, start_hub: bool):
    """The graph's transport, checked before anything starts (keys, a private ipc folder, a
    hub address and a --bind of this machine); None after printing the error."""
    from egoseek.runtime import AddressError
    from egoseek.runtime.security import Transport, check_bind_host, check_local_address

    try:
        transport = Transport.from_environ(hub)
        if start_hub and not transport.address.is_ipc:
            check_local_address(transport.address)
        if transport.bind_host:
            check_bind_host(transport.bind_host)
    except AddressError as exc:
        _fail(str(exc))
        return None
    return transport


def _refusal(hub: str) -> str | None:
    """Why a hub that should be there did not answer, when its handshake said (keys)."""
    from egoseek.runtime import HubUnavailable
    from egoseek.runtime.registry import require_hub

    try:
        require_hub(hub, timeout=1.0)
    except HubUnavailable as exc:
        text = str(exc)
        return text if text.startswith("no answer from the hub:") else None
    return None


def _launch(graph, hub: str, args: argparse.Namespace) -> int:
    from .runner import make_supervisor, running_hub
    from .supervisor import Timeouts

    running = running_hub(hub, timeout=3.0 if args.no_hub else 1.0)  # --no-hub: it should be there
    if not args.no_hub and running is not None:
        return _fail(
            f"a hub already runs at {hub} (pid {running.get('pid')}), another launch probably. "
            "Fix: stop it, run this one with --isolated or --hub DIR, or join it with --no-hub"
        )
    if args.no_hub and running is None:
        return _fail(
            f"--no-hub: {_refusal(hub) or f'no hub answers at {hub}. Fix: start one, or drop --no-hub'}"
        )
    timeouts = Timeouts(sigint=args.sigint_timeout, sigterm=args.sigterm_timeout)
    supervisor = make_supervisor(
        graph, hub, start_hub=not args.no_hub, duration=args.duration, timeouts=timeouts
    )
    return supervisor.run()


def _list(files: dict, as_json: bool) -> int:
    from .source import LaunchError, load_source

    rows = {}
    for name, path in files.items():
        try:
            description = load_source(path).data.get("description", "")
        except (LaunchError, AttributeError):
            description = "(unreadable)"
        rows[name] = {"path": str(path), "description": description}
    if as_json:
        print(json.dumps(rows, indent=2))
    else:
        for name, row in rows.items():
            print(f"{name:10s} {row['description']}")
    return 0


def _show_args(path, as_json: bool) -> int:
    from .arguments import REQUIRED, declare_arguments
    from .source import load_source

    declared = declare_arguments(load_source(path))

    if as_json:
        rows = [
            {
                "name": a.name,
                "type": a.type,
                "default": None if a.default is REQUIRED else a.default,
                "required": a.required,
                "choices": a.choices,
                "description": a.description,
            }
            for a in declared
        ]
        print(json.dumps(rows, indent=2))
    else:
        for argument in declared:
            print(argument.usage())
        if not declared:
            print(f"{path} takes no arguments")
    return 0
