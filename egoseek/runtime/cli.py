"""``egoseek topic|node|service`` and ``egoseek bench transport``: inspect and poke a live graph.

Modelled on ``ros2 topic/node/service``. Each verb talks to the hub named by ``--hub`` or
EGOSEEK_HUB (the per-user default otherwise) and prints a table, or JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

from .address import AddressError, HubAddress, parse_hub_address
from .registry import HubUnavailable, graph_info, require_hub
from .security import BIND_ENV, HOST_ENV, INSECURE_ENV, KEYS_ENV


class CliError(Exception):
    """One line for stderr; the verb exits with code 2."""


def _add(commands, name: str, help_text: str, examples: str) -> argparse.ArgumentParser:
    parser = commands.add_parser(
        name,
        help=help_text,
        description=help_text,
        epilog="examples:\n" + examples,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--hub", help="hub address (directory or tcp://HOST:PORT); default: $EGOSEEK_HUB"
    )
    add_key_options(parser)
    return parser


def add_key_options(parser: argparse.ArgumentParser) -> None:
    """``--keys DIR`` and ``--insecure``, for every verb that joins a graph."""
    parser.add_argument(
        "--keys",
        metavar="DIR",
        help=f"CURVE key folder for a tcp graph (default: ${KEYS_ENV}; `egoseek keys generate`)",
    )
    parser.add_argument(
        "--insecure",
        action="store_true",
        help="join a tcp graph without keys (so could anyone on the network; warns)",
    )


def apply_key_options(args: argparse.Namespace) -> None:
    """Put ``--keys`` / ``--insecure`` in the environment, where every node (and every process
    a launch starts) reads them."""
    if getattr(args, "keys", None):
        os.environ[KEYS_ENV] = str(Path(args.keys).expanduser().absolute())
    if getattr(args, "insecure", False):
        os.environ[INSECURE_ENV] = "1"


def register(commands, bench) -> None:
    """Add the topic, node and service verbs and the ``bench transport`` target."""
    topic = commands.add_parser("topic", help="list, echo, measure and describe topics")
    topic_verbs = topic.add_subparsers(dest="verb", metavar="VERB", required=True)
    p = _add(
        topic_verbs,
        "list",
        "list the graph's topics",
        "  egoseek topic list\n  egoseek topic list --json\n",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_guard(topic_list))

    p = _add(
        topic_verbs,
        "echo",
        "print the messages on a topic",
        "  egoseek topic echo camera/depth --count 3\n"
        "  egoseek topic echo head/state --json | jq .pan\n"
        "  egoseek topic echo camera/depth --count 1 --full --json > frame.json\n",
    )
    p.add_argument("topic")
    p.add_argument(
        "--count", type=int, default=0, help="stop after N messages (default: run until Ctrl-C)"
    )
    p.add_argument(
        "--timeout", type=float, default=0.0, help="give up after S seconds without N messages"
    )
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.add_argument(
        "--full", action="store_true", help="print arrays in full, not as dtype/shape/min/max"
    )
    p.set_defaults(func=_guard(topic_echo))

    p = _add(
        topic_verbs,
        "hz",
        "measure a topic's publishing rate",
        "  egoseek topic hz camera/depth\n  egoseek topic hz camera/depth --duration 5 --json\n",
    )
    p.add_argument("topic")
    p.add_argument("--window", type=int, default=100, help="messages averaged over (default 100)")
    p.add_argument(
        "--duration", type=float, default=0.0, help="stop after S seconds (default: Ctrl-C)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary at the end")
    p.set_defaults(func=_guard(topic_hz))

    p = _add(
        topic_verbs,
        "info",
        "a topic's type, schema hash, publishers and subscribers",
        "  egoseek topic info camera/depth\n  egoseek topic info camera/depth --json\n",
    )
    p.add_argument("topic")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_guard(topic_info))

    node = commands.add_parser("node", help="list the graph's nodes, show a node's parameters")
    node_verbs = node.add_subparsers(dest="verb", metavar="VERB", required=True)
    p = _add(
        node_verbs,
        "list",
        "list the running nodes",
        "  egoseek node list\n  egoseek node list --json\n",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument(
        "--all", action="store_true", help="include hidden nodes (names starting with _)"
    )
    p.set_defaults(func=_guard(node_list))
    p = _add(
        node_verbs,
        "params",
        "a node module's parameters: type, default, range, doc (no graph needed)",
        "  egoseek node params camera\n  egoseek node params replanner --json\n",
    )
    p.add_argument("name", help="the node module (as a launch file's `node:` names it)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_node_params)

    service = commands.add_parser("service", help="list and call services")
    service_verbs = service.add_subparsers(dest="verb", metavar="VERB", required=True)
    p = _add(service_verbs, "list", "list the graph's services", "  egoseek service list --json\n")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_guard(service_list))

    p = _add(
        service_verbs,
        "call",
        "call a service with a request given as JSON",
        '  egoseek service call camera/render \'{"x": 1.0, "y": 0.5, "yaw": 0, "height": 1.6}\'\n'
        '  egoseek service call policy/act "$(cat obs.json)" --timeout 5 --json\n',
    )
    p.add_argument("name")
    p.add_argument("request", nargs="?", default="{}", help="the request's fields as a JSON object")
    p.add_argument(
        "--timeout", type=float, default=5.0, help="seconds to wait for the reply (default 5)"
    )
    p.add_argument("--json", action="store_true", help="print the reply as JSON")
    p.add_argument("--full", action="store_true", help="print arrays in full")
    p.set_defaults(func=_guard(service_call))

    p = _add(
        bench,
        "transport",
        "pub->sub latency and throughput: graph vs bare pyzmq",
        "  egoseek bench transport\n  egoseek bench transport --json\n"
        "  egoseek bench transport --sizes 100,28224 --count 500\n"
        "  egoseek bench transport --sizes 28224 --transports tcp,curve --json\n",
    )
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument(
        "--sizes",
        default="100,28224,1048576",
        help="payload sizes in bytes, comma-separated (default 100,28224,1048576)",
    )
    p.add_argument(
        "--count", type=int, default=1500, help="latency samples per size (default 1500)"
    )
    p.add_argument("--rounds", type=int, default=5, help="graph/raw/hop alternations (default 5)")
    p.add_argument(
        "--transports",
        default="ipc,tcp,curve",
        help="ipc, tcp (no keys), curve (tcp with CURVE keys); comma-separated (default all)",
    )
    p.set_defaults(func=_guard(_bench_transport))


def _guard(handler):
    def run(args: argparse.Namespace) -> int:
        apply_key_options(args)
        try:
            return handler(args)
        except (CliError, HubUnavailable, AddressError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2

    return run


def _hub(args: argparse.Namespace) -> HubAddress:
    address = parse_hub_address(args.hub)
    require_hub(address)  # HubUnavailable says why: nothing there, or our keys refused
    return address


def _print_json(value: Any) -> None:
    print(json.dumps(value, allow_nan=False), flush=True)


# -- topic ---------------------------------------------------------------------------------


def topic_list(args: argparse.Namespace) -> int:
    topics = graph_info(_hub(args))["topics"]
    if args.json:
        _print_json({"topics": topics})
        return 0
    width = max((len(name) for name in topics), default=5)
    for name, entry in topics.items():
        print(
            f"{name:<{width}}  {entry['type'] or '?':<24} "
            f"{len(entry['publishers'])} pub, {len(entry['subscribers'])} sub"
        )
    return 0


def topic_info(args: argparse.Namespace) -> int:
    topics = graph_info(_hub(args))["topics"]
    entry = topics.get(args.topic)
    if entry is None:
        raise CliError(
            f"no topic {args.topic!r} in the graph; topics: {', '.join(topics) or 'none'}"
        )
    info = {"name": args.topic, **entry}
    if args.json:
        _print_json(info)
        return 0
    print(f"topic: {args.topic}\ntype: {info['type']}  (schema {info['schema_hash']})")
    if len(info["types"]) > 1:
        print(f"WARNING: publishers disagree on the type: {', '.join(info['types'])}")
    print(f"publishers ({len(info['publishers'])}): {', '.join(info['publishers'])}")
    print(f"subscribers ({len(info['subscribers'])}): {', '.join(info['subscribers'])}")
    rows = [(name, q) for name, queues in info.get("queues", {}).items() for q in queues]
    if rows:
        print("queues (per subscription; counters are sent about once a second):")
        width = max(len(name) for name, _ in rows)
        for name, q in rows:
            print(f"  {name:<{width}}  {queue_text(q)}")
    return 0


def queue_text(q: dict) -> str:
    """One subscription's queue for people: policy, counts, drops, age of the data."""
    from .queues import QueuePolicy

    try:
        policy = QueuePolicy(**q["queue"]).describe()
    except (KeyError, TypeError, ValueError):
        policy = "?"
    where = " (every topic)" if q.get("topic") == "*" else ""
    age = q.get("age_s")
    age_text = "" if age is None else f", age {age:.3f} s (max {q.get('max_age_s') or 0:.3f} s)"
    return (
        f"{policy}{where}: received {q.get('received', 0)}, delivered {q.get('delivered', 0)}, "
        f"dropped {q.get('dropped', 0)} (queue full) + {q.get('dropped_bad', 0)} (bad), "
        f"queued {q.get('queued', 0)}{age_text}"
    )


def _cli_node(address: HubAddress, verb: str):
    from .node import Node

    environ = {"EGOSEEK_HUB": str(address)}  # not the caller's EGOSEEK_NODE_NAME/PARAMS
    for variable in (KEYS_ENV, INSECURE_ENV, BIND_ENV, HOST_ENV):
        if variable in os.environ:
            environ[variable] = os.environ[variable]
    return Node(f"_egoseek_{verb}_{os.getpid()}", environ=environ, handle_signals=False)


def topic_echo(args: argparse.Namespace) -> int:
    from egoseek.messages import message_type
    from egoseek.messages.codec import decode

    node = _cli_node(_hub(args), "echo")
    printed = 0

    def on_message(topic: str, header, body, frames) -> None:
        nonlocal printed
        if args.count and printed >= args.count:  # one spin_once may deliver several
            return
        try:
            msg = decode(message_type(header.type), body, frames)
            value = summarise(msg, args.full)
        except Exception as exc:  # an unknown or broken message is reported, not fatal
            value = {"error": f"cannot decode {header.type} from {header.sender}: {exc}"}
        if args.json:
            _print_json(value)
        else:
            print(_as_text(value) + "\n---", flush=True)
        printed += 1

    node.subscribe_raw(args.topic, on_message)
    deadline = time.monotonic() + args.timeout if args.timeout else math.inf
    try:
        while not (args.count and printed >= args.count) and time.monotonic() < deadline:
            node.spin_once(0.1)
    finally:
        node.close()
    if args.count and printed < args.count:
        print(
            f"error: {printed} of {args.count} messages on {args.topic!r} in {args.timeout:g} s",
            file=sys.stderr,
        )
        return 1
    return 0


def topic_hz(args: argparse.Namespace) -> int:
    node = _cli_node(_hub(args), "hz")
    arrivals: deque[float] = deque(maxlen=max(args.window, 2) + 1)
    total = 0

    def on_message(*_: Any) -> None:
        nonlocal total
        arrivals.append(time.monotonic())
        total += 1

    node.subscribe_raw(args.topic, on_message, queue=args.window + 1000)  # every arrival counts
    end = time.monotonic() + args.duration if args.duration else math.inf
    next_report = time.monotonic() + 1.0
    try:
        while time.monotonic() < end:
            node.spin_once(0.05)
            if not args.json and time.monotonic() >= next_report:
                next_report += 1.0
                print(
                    _rate_text(_rate(arrivals)) if len(arrivals) > 1 else "no new messages",
                    flush=True,
                )
    finally:
        node.close()
    stats = {"topic": args.topic, "count": total, **_rate(arrivals)}
    if args.json:
        _print_json(stats)
    return 0 if total > 1 else 1


def _rate(arrivals: deque) -> dict[str, float | None]:
    import numpy as np

    gaps = np.diff(np.asarray(arrivals))
    if gaps.size == 0:
        return {"rate_hz": None, "min_s": None, "max_s": None, "std_s": None, "window": 0}
    return {
        "rate_hz": round(float(1.0 / gaps.mean()), 3),
        "min_s": round(float(gaps.min()), 6),
        "max_s": round(float(gaps.max()), 6),
        "std_s": round(float(gaps.std()), 6),
        "window": int(gaps.size),
    }


def _rate_text(s: dict) -> str:
    return (
        f"average rate: {s['rate_hz']:.3f} Hz\n  min: {s['min_s']:.4f} s  max: {s['max_s']:.4f} s"
        f"  std dev: {s['std_s']:.5f} s  window: {s['window']}"
    )


# -- node, service -------------------------------------------------------------------------


def _node_params(args: argparse.Namespace) -> int:
    from egoseek.node_cli import node_params

    return node_params(args)


def node_list(args: argparse.Namespace) -> int:
    nodes = graph_info(_hub(args))["nodes"]
    if not args.all:
        nodes = [n for n in nodes if not n["name"].startswith("_")]
    if args.json:
        _print_json({"nodes": nodes})
        return 0
    for n in nodes:
        subscriptions = n.get("subscriptions", [])
        full = sum(q.get("dropped", 0) for q in subscriptions)
        bad = sum(q.get("dropped_bad", 0) for q in subscriptions)
        bad += sum(n.get("dropped", {}).values())
        bad += sum(s.get("bad_requests", 0) for s in n["services"].values())
        drops = f"; dropped {full} (queues full), {bad} bad" if full or bad else ""
        print(
            f"{n['name']}  (pid {n['pid']} on {n['host']}): {len(n['publishes'])} pub, "
            f"{len(n['subscribes'])} sub, {len(n['services'])} services{drops}"
        )
    return 0


def service_list(args: argparse.Namespace) -> int:
    services = graph_info(_hub(args))["services"]
    if args.json:
        _print_json({"services": services})
        return 0
    for name, s in services.items():
        print(f"{name}  {s['request']} -> {s['reply']}  (node {s['node']})")
    return 0


def service_call(args: argparse.Namespace) -> int:
    from egoseek.messages import message_type

    from .service import ServiceError

    address = _hub(args)
    services = graph_info(address)["services"]
    spec = services.get(args.name)
    if spec is None:
        raise CliError(f"no service {args.name!r}; services: {', '.join(services) or 'none'}")
    try:
        fields = json.loads(args.request)
        request_type, reply_type = message_type(spec["request"]), message_type(spec["reply"])
        request = request_type.from_dict(fields)
    except (json.JSONDecodeError, KeyError, ValueError, TypeError) as exc:
        raise CliError(f"bad request for {args.name!r} ({spec['request']}): {exc}") from None
    node = _cli_node(address, "call")
    try:
        reply = node.client(args.name, request_type, reply_type).call(request, args.timeout)
    except ServiceError as exc:
        raise CliError(str(exc)) from None
    finally:
        node.close()
    value = summarise(reply, args.full)
    print(json.dumps(value, allow_nan=False) if args.json else _as_text(value))
    return 0


# -- printing messages ---------------------------------------------------------------------


def summarise(value: Any, full: bool = False) -> Any:
    """A message as JSON-ready values; arrays as ``{dtype, shape, min, max}`` unless ``full``."""
    import numpy as np

    if dataclasses.is_dataclass(value):
        return {f.name: summarise(getattr(value, f.name), full) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        if full:
            return _finite(value.tolist())
        out = {"dtype": value.dtype.name, "shape": list(value.shape)}
        if value.size and value.dtype.kind in "biuf":
            out["min"], out["max"] = _finite(value.min().item()), _finite(value.max().item())
        return out
    if isinstance(value, (list, tuple)):
        return [summarise(v, full) for v in value]
    if isinstance(value, dict):
        return {k: summarise(v, full) for k, v in value.items()}
    if isinstance(value, np.generic):
        return value.item()
    return _finite(value)


def _finite(value: Any) -> Any:
    """NaN and infinities are not JSON: write them as strings."""
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, list):
        return [_finite(v) for v in value]
    return value


def _as_text(value: dict) -> str:
    return "\n".join(f"{key}: {json.dumps(v, allow_nan=False)}" for key, v in value.items())


def _bench_transport(args: argparse.Namespace) -> int:
    from .bench import run

    return run(args)
