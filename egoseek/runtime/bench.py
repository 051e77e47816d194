"""``egoseek bench transport``: pub -> sub latency and throughput, graph vs bare pyzmq.

For each message size, with the publisher and the subscriber as two separate processes (that is
what users run), three paths are measured:

- ``graph``: ``Publisher.publish`` -> ``Node.subscribe`` callback, codec included (encode,
  header, type check, decode): the publisher stamps each message with ``time.monotonic_ns()``
  just before ``publish``; the subscriber's callback subtracts it from its own clock
  (CLOCK_MONOTONIC is shared by the processes of one machine);
- ``raw``: a bare pyzmq PUB bound on ipc -> SUB, the same payload, no codec, no hub: the floor
  the graph is measured against (``ratio_p50`` = graph / raw);
- ``hop``: bare pyzmq through the hub's proxy, no codec: splits the graph's cost into the hub's
  hop (hop - raw) and the Node API and codec (graph - hop).

Each path runs over each transport asked for (``--transports``, default all three): ``ipc``;
``tcp`` on 127.0.0.1 without keys (a hub started with --insecure); ``curve``, the same tcp with
CURVE keys (every socket a CURVE server or client, a ZAP handler admitting the key). A result
row per size and transport says which (``transport``, ``curve``); a curve row's
``curve_ratio_p50`` is its graph p50 over the plain tcp row's, measured in the same rounds.

Latency messages are paced (1 per ms; 1 per 5 ms from 256 KiB) so the numbers are latency, not
queueing, and graph/raw/hop alternate in rounds so a burst of load from other programs hits all
alike. Throughput: the publisher sends as fast as it can; the subscriber counts what arrives in
one second. Run ``python -m egoseek.runtime.bench pub|sub ...`` for one side by hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import numpy as np
import zmq

from egoseek.messages import Message, NDArray, message, ndarray

from .address import parse_hub_address
from .keys import load as load_keys
from .security import KEYS_ENV, Transport

TOPIC = "bench/payload"
DEFAULT_SIZES = (100, 84 * 84 * 4, 1 << 20)  # 100 B, one 84x84 float32 frame, 1 MiB
WARMUP = 50  # messages dropped before measuring (connections, caches)
HWM = 100  # bounds the memory queued for 1 MiB messages in the throughput runs


@message("egoseek/BenchPayload")
class BenchPayload(Message):
    """A benchmark message: a float32 array and the publisher's monotonic send time."""

    data: NDArray = ndarray("float32", None)
    stamp_ns: int = 0


def _restamp(msg: BenchPayload) -> None:
    """Stamp the message just before publish(): building a message is the application's work
    (and the same with any transport), so latency counts from the publish call, as it counts
    from the send call for bare pyzmq."""
    object.__setattr__(msg, "stamp_ns", time.monotonic_ns())


def payload(nbytes: int) -> np.ndarray:
    if nbytes == 84 * 84 * 4:
        return np.random.default_rng(0).random((84, 84), dtype=np.float32)
    return np.random.default_rng(0).random(max(nbytes // 4, 1), dtype=np.float32)


# -- the two sides -----------------------------------------------------------------------


def _raw_socket(kind: int, mode: str, endpoint: str) -> zmq.Socket:
    """raw: the publisher binds ``endpoint``; hop: both sides connect to the hub at ``endpoint``.
    On tcp with EGOSEEK_KEYS set, both are CURVE sockets (the publisher with its ZAP handler)."""
    sock = zmq.Context.instance().socket(kind)
    sock.sndhwm = sock.rcvhwm = HWM
    if mode == "raw":
        folder = os.environ.get(KEYS_ENV) if endpoint.startswith("tcp://") else None
        keys = load_keys(folder) if folder else None
        if kind == zmq.PUB:
            if keys is not None:
                Transport(parse_hub_address(endpoint), keys).serve(sock)
            sock.bind(endpoint)
        elif keys is not None:
            Transport(parse_hub_address(endpoint), keys).connect(sock, endpoint, keys.public)
        else:
            sock.connect(endpoint)
    else:
        hub = parse_hub_address(endpoint)
        sock.connect(hub.publish if kind == zmq.PUB else hub.subscribe)
    return sock


def publish(mode: str, endpoint: str, nbytes: int, interval: float) -> None:
    """Publish until killed: every ``interval`` s, or as fast as possible when it is 0."""
    data = payload(nbytes)
    if mode == "graph":
        from .node import Node

        node = Node(
            "bench_pub", environ={**os.environ, "EGOSEEK_HUB": endpoint, "EGOSEEK_HWM": str(HWM)}
        )
        pub = node.publisher(TOPIC, BenchPayload)
        msg = BenchPayload(data=data)

        def send() -> None:
            _restamp(msg)
            pub.publish(msg)

    else:
        sock, topic = _raw_socket(zmq.PUB, mode, endpoint), TOPIC.encode()
        send = lambda: sock.send_multipart(  # noqa: E731
            [topic, time.monotonic_ns().to_bytes(8, "little"), data], copy=False
        )
    while True:
        send()
        if interval:
            time.sleep(interval)


def subscribe(mode: str, endpoint: str, count: int, window: float) -> dict:
    """Latency percentiles of ``count`` messages, or throughput over ``window`` s if count=0."""
    arrivals: list[int] = []
    latencies: list[int] = []

    def record(stamp_ns: int) -> bool:
        now = time.monotonic_ns()
        arrivals.append(now)
        if len(arrivals) > WARMUP:
            latencies.append(now - stamp_ns)
        if count:
            return len(latencies) >= count
        return len(arrivals) > WARMUP and now - arrivals[WARMUP] >= window * 1e9

    if mode == "graph":
        from .node import Node

        node = Node(
            "bench_sub", environ={**os.environ, "EGOSEEK_HUB": endpoint, "EGOSEEK_HWM": str(HWM)}
        )
        node.subscribe(TOPIC, BenchPayload, lambda m: record(m.stamp_ns) and node.shutdown())
        node.spin()
    else:
        sock = _raw_socket(zmq.SUB, mode, endpoint)
        sock.subscribe(TOPIC.encode())
        while not record(int.from_bytes(sock.recv_multipart(copy=False)[1].bytes, "little")):
            pass
    if count:
        return {"latencies_us": [round(ns / 1000.0, 2) for ns in latencies[:count]]}
    span_s = (arrivals[-1] - arrivals[WARMUP]) / 1e9
    return {"msgs_per_s": (len(arrivals) - WARMUP - 1) / span_s}


# -- the orchestrator ----------------------------------------------------------------------


def _measure(
    mode: str, endpoint: str, nbytes: int, count: int, timeout: float, env: dict[str, str]
) -> dict:
    """One subscriber process and one publisher process; returns the subscriber's numbers."""
    common = [sys.executable, "-m", "egoseek.runtime.bench"]
    sub = subprocess.Popen(
        [*common, "sub", mode, endpoint, "--count", str(count)],
        stdout=subprocess.PIPE,
        text=True,
        env=env,
    )
    interval = (0.001 if nbytes < 256 * 1024 else 0.005) if count else 0.0
    pub = subprocess.Popen(
        [*common, "pub", mode, endpoint, str(nbytes), "--interval", str(interval)], env=env
    )
    try:
        out, _ = sub.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        sub.kill()
        raise RuntimeError(f"{mode}: too few {nbytes}-byte messages in {timeout} s") from None
    finally:
        pub.kill()
        pub.wait()
    if sub.returncode != 0:
        raise RuntimeError(f"{mode} subscriber failed (exit {sub.returncode})")
    return json.loads(out.strip().splitlines()[-1])


def cpu_per_message(nbytes: int, n: int = 3000) -> dict[str, float]:
    """CPU microseconds per message to publish and to receive (+decode), graph vs bare pyzmq,
    in one process over inproc: the Python work alone, which other programs' load cannot
    inflate the way it inflates wall-clock latency."""
    import logging

    from .topics import Dispatcher, Publisher, Subscription, recv_parts, send_parts

    ctx = zmq.Context.instance()
    pub, sub = ctx.socket(zmq.PUB), ctx.socket(zmq.SUB)
    pub.sndhwm = sub.rcvhwm = 0  # never drop: every message sent is received
    pub.bind(f"inproc://bench-cpu-{nbytes}")
    sub.connect(f"inproc://bench-cpu-{nbytes}")
    sub.subscribe(b"")
    time.sleep(0.05)
    data, topic = payload(nbytes), TOPIC.encode()
    publisher = Publisher(lambda parts: send_parts(pub, parts), TOPIC, BenchPayload, "bench")
    dispatcher = Dispatcher(logging.getLogger("bench"))
    dispatcher.typed[topic] = [Subscription(TOPIC, BenchPayload, lambda msg: None)]

    msg = BenchPayload(data=data)

    def graph_pub() -> None:
        _restamp(msg)
        publisher.publish(msg)

    def raw_pub() -> None:
        pub.send_multipart([topic, time.monotonic_ns().to_bytes(8, "little"), data], copy=False)

    def graph_sub() -> None:
        dispatcher.dispatch(recv_parts(sub))

    def raw_sub() -> None:
        int.from_bytes(sub.recv_multipart(copy=False)[1].bytes, "little")

    out = {}
    batch = 50  # send a batch, then receive it: little memory queued, caches as in real use
    for name, send, receive in (("graph", graph_pub, graph_sub), ("raw", raw_pub, raw_sub)):
        sending = receiving = 0.0
        for _ in range(n // batch):
            start = time.process_time()
            for _ in range(batch):
                send()
            middle = time.process_time()
            for _ in range(batch):
                receive()
            sending += middle - start
            receiving += time.process_time() - middle
        out[f"{name}_cpu_pub_us"] = round(sending / n * 1e6, 1)
        out[f"{name}_cpu_sub_us"] = round(receiving / n * 1e6, 1)
    pub.close(linger=0)
    sub.close(linger=0)
    return out


@dataclasses.dataclass
class Setup:
    """One transport the paths run over: its hub, the environment its processes get (keys or
    --insecure), a fresh endpoint for each bare pyzmq pair, and the paths measured."""

    name: str  # ipc | tcp | curve
    hub: str
    env: dict[str, str]
    raw_endpoint: Callable[[], str]
    modes: tuple[str, ...]


def measure_size(setups: list[Setup], nbytes: int, count: int, rounds: int = 5) -> list[dict]:
    """Every setup's paths for one size, alternating in rounds; latency samples of all rounds
    are pooled. One result row per setup."""
    timeout = 120.0
    per_round = max(count // rounds, 10)
    paths = [(setup, mode) for setup in setups for mode in setup.modes]
    latency: dict[tuple[str, str], list[float]] = {(s.name, m): [] for s, m in paths}

    def endpoint(setup: Setup, mode: str) -> str:
        return setup.raw_endpoint() if mode == "raw" else setup.hub

    for _ in range(rounds):
        for setup, mode in paths:
            latency[setup.name, mode] += _measure(
                mode, endpoint(setup, mode), nbytes, per_round, timeout, setup.env
            )["latencies_us"]
    rate = {
        (s.name, m): _measure(m, endpoint(s, m), nbytes, 0, timeout, s.env)["msgs_per_s"]
        for s, m in paths
        if m != "hop"
    }
    p50 = {path: float(np.percentile(samples, 50)) for path, samples in latency.items()}
    p99 = {path: float(np.percentile(samples, 99)) for path, samples in latency.items()}
    cpu = cpu_per_message(nbytes)
    rows = []
    for setup in setups:
        name = setup.name
        row = {
            "bytes": nbytes,
            "transport": "ipc" if name == "ipc" else "tcp",
            "curve": name == "curve",
            "graph_p50_us": round(p50[name, "graph"], 1),
            "graph_p99_us": round(p99[name, "graph"], 1),
            "raw_p50_us": round(p50[name, "raw"], 1),
            "raw_p99_us": round(p99[name, "raw"], 1),
            "ratio_p50": round(p50[name, "graph"] / p50[name, "raw"], 2),
            "hop_p50_us": round(p50[name, "hop"], 1) if (name, "hop") in p50 else None,
            "graph_msgs_per_s": round(rate[name, "graph"]),
            "raw_msgs_per_s": round(rate[name, "raw"]),
            "graph_mb_per_s": round(rate[name, "graph"] * nbytes / 1e6, 1),
            "raw_mb_per_s": round(rate[name, "raw"] * nbytes / 1e6, 1),
            "samples": len(latency[name, "graph"]),
            # the Python work per message (inproc): the same for every transport
            **(cpu if name == "ipc" else dict.fromkeys(cpu)),
            "load_1m": round(os.getloadavg()[0], 2),  # other programs' load while measuring
        }
        if name == "curve" and ("tcp", "graph") in p50:
            row["curve_ratio_p50"] = round(p50["curve", "graph"] / p50["tcp", "graph"], 2)
        rows.append(row)
    return rows


TRANSPORTS = ("ipc", "tcp", "curve")


def run(args: argparse.Namespace) -> int:
    """The ``egoseek bench transport`` verb: private hubs, then every size and transport."""
    from contextlib import ExitStack

    from tqdm import tqdm

    from .testing import HubProcess, free_tcp_port, key_folders

    sizes = [int(s) for s in str(args.sizes).split(",") if s.strip()]
    names = [t.strip() for t in str(args.transports).split(",") if t.strip()]
    unknown = sorted(set(names) - set(TRANSPORTS))
    if unknown or not names:
        print(f"error: --transports takes {', '.join(TRANSPORTS)}; got {args.transports!r}",
              file=sys.stderr)  # fmt: skip
        return 2
    base = {k: v for k, v in os.environ.items() if not k.startswith("EGOSEEK_")}
    base.update(EGOSEEK_HWM=str(HWM), EGOSEEK_LOG_LEVEL="ERROR")  # not the --insecure warnings
    logging.getLogger("egoseek.security").setLevel(logging.ERROR)
    results = []
    with ExitStack() as stack:
        scratch = stack.enter_context(tempfile.TemporaryDirectory(prefix="eg-bench-"))
        folder = key_folders(scratch, "bench")["bench"]
        setups = []
        for name in names:
            if name == "ipc":
                hub = stack.enter_context(HubProcess(hwm=HWM))
                raw = f"ipc://{hub.directory}/raw-bench"
                setups.append(Setup(name, hub.address, base, lambda raw=raw: raw,
                                    ("graph", "raw", "hop")))  # fmt: skip
                continue
            keyed = {KEYS_ENV: str(folder)} if name == "curve" else {"EGOSEEK_INSECURE": "1"}
            address = f"tcp://127.0.0.1:{free_tcp_port()}"
            hub = stack.enter_context(
                HubProcess(address, hwm=HWM, keys=keyed.get(KEYS_ENV),
                           insecure=name == "tcp")
            )  # fmt: skip
            setups.append(Setup(name, hub.address, {**base, **keyed},
                                lambda: f"tcp://127.0.0.1:{free_tcp_port(span=1)}",
                                ("graph", "raw")))  # fmt: skip
        for nbytes in tqdm(sizes, desc="bench transport", unit="size", file=sys.stderr):
            results += measure_size(setups, nbytes, args.count, args.rounds)
    if args.json:
        print(json.dumps({"results": results}))
        return 0
    columns = {
        "bytes": "bytes", "transport": "transport", "curve": "curve",
        "graph_p50_us": "graph p50 us", "graph_p99_us": "graph p99 us",
        "raw_p50_us": "raw p50 us", "ratio_p50": "ratio", "hop_p50_us": "hop p50 us",
        "curve_ratio_p50": "curve/tcp", "graph_msgs_per_s": "graph msg/s",
        "raw_msgs_per_s": "raw msg/s", "graph_mb_per_s": "graph MB/s", "raw_mb_per_s": "raw MB/s",
        "load_1m": "load",
    }  # fmt: skip
    print("  ".join(f"{title:>12}" for title in columns.values()))
    for r in results:
        print("  ".join(f"{_cell(r.get(key)):>12}" for key in columns))
    return 0


def _cell(value) -> str:
    return "" if value is None else str(value)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m egoseek.runtime.bench")
    roles = parser.add_subparsers(dest="role", required=True)
    p = roles.add_parser("pub", help="publish until killed")
    p.add_argument("mode", choices=["graph", "raw", "hop"])
    p.add_argument("endpoint", help="hub address (graph, hop) or ipc endpoint to bind (raw)")
    p.add_argument("bytes", type=int)
    p.add_argument("--interval", type=float, default=0.001)
    s = roles.add_parser("sub", help="measure, print one JSON line, exit")
    s.add_argument("mode", choices=["graph", "raw", "hop"])
    s.add_argument("endpoint", help="hub address (graph, hop) or ipc endpoint to connect (raw)")
    s.add_argument("--count", type=int, default=1000, help="latency samples; 0 = throughput")
    s.add_argument("--window", type=float, default=1.0, help="throughput window in seconds")
    args = parser.parse_args(argv)
    if args.role == "pub":
        publish(args.mode, args.endpoint, args.bytes, args.interval)
        return 0
    print(json.dumps(subscribe(args.mode, args.endpoint, args.count, args.window)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
