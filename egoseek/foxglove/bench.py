"""Foxglove's benchmarks. ``egoseek bench logs``: how fast a log exports, against the log's own
duration (the target: at least 5 times faster) and against only reading it, and whether memory
stays flat when the log is ten times longer. ``egoseek bench pipeline --foxglove``: the graph's
control rate with and without the bridge node, in the same run (:func:`bridge_windows`).

Each export is the real command, ``egoseek log export SRC --foxglove``, in a process of its
own: its time is the wall time of that process (start-up, imports and the home's mesh
included) and its peak resident memory is its own (``os.wait4``).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from egoseek.logs.reader import LogReader
from egoseek.logs.writer import LogWriter
from egoseek.messages import Header

DEMO_LOG = Path("demo_out/run.mcap")


def bench_export(log: str | None, repeat: int = 10) -> dict:
    """Export ``log`` (default: the demo's, demo_out/run.mcap) with and without the raw
    channels, read it alone for the floor, and export it ``repeat`` times over for memory."""
    path = Path(log) if log else DEMO_LOG
    if not path.is_file():
        return {"skipped": f"no log at {path}: run `egoseek demo` first or pass --export-log FILE"}
    info = LogReader(path).info()
    with tempfile.TemporaryDirectory(prefix="eg-bench-fox-") as tmp:
        full = _export_process(path, Path(tmp) / "full.mcap", [])
        only = _export_process(path, Path(tmp) / "only.mcap", ["--only-foxglove"])
        longer = Path(tmp) / "longer.mcap"
        _repeat_log(path, longer, repeat)
        long_run = _export_process(longer, Path(tmp) / "longer.foxglove.mcap", ["--only-foxglove"])
    began = time.perf_counter()
    for msg in LogReader(path).messages():
        msg.decode() if msg.playable else None
    read_s = time.perf_counter() - began
    duration = info.duration_s
    return {
        "log": str(path),
        "log_duration_s": round(duration, 2),
        "messages": info.message_count,
        "export_s": full["seconds"],
        "speedup": round(duration / full["seconds"], 1),
        "only_foxglove_s": only["seconds"],
        "read_and_decode_s": round(read_s, 3),
        "peak_rss_mb": full["peak_rss_mb"],
        "repeat": repeat,
        "repeated_log_duration_s": round(LogReader(longer).info().duration_s, 1)
        if longer.exists()
        else round(duration * repeat, 1),
        "repeated_export_s": long_run["seconds"],
        "repeated_peak_rss_mb": long_run["peak_rss_mb"],
        "only_foxglove_peak_rss_mb": only["peak_rss_mb"],
    }


def _export_process(source: Path, output: Path, extra: list[str]) -> dict:
    argv = [sys.executable, "-m", "egoseek", "log", "export", str(source), "--foxglove",
            "-o", str(output), "--overwrite", "--json", *extra]  # fmt: skip
    with tempfile.TemporaryFile("w+") as out:
        began = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.DEVNULL)
        _, status, usage = os.wait4(proc.pid, 0)
        seconds = time.perf_counter() - began
        proc.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        report = out.read()
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} exited {proc.returncode}")
    return {"seconds": round(seconds, 3), "peak_rss_mb": round(usage.ru_maxrss / 1024, 1),
            "report": json.loads(report)}  # fmt: skip


def _repeat_log(source: Path, output: Path, repeat: int) -> None:
    """``source`` ``repeat`` times back to back on one timeline (a long log of the same run)."""
    info = LogReader(source).info()
    span = int((info.duration_s + 0.1) * 1e9)
    with LogWriter(output, flush_interval_s=60.0) as writer:
        for k in range(repeat):
            for msg in LogReader(source).messages():
                if not msg.playable:
                    continue
                header, body, arrays = msg.wire()
                header = Header(header.type, header.hash, header.seq, header.stamp + k * span / 1e9)
                writer.write(msg.topic, header, body, arrays, msg.log_time_ns + k * span)


# -- the bridge's cost to the graph (egoseek bench pipeline --foxglove) ---------------------------


def bridge_windows(
    env: dict, logs: Path, spin: Callable[[float], None], measure: Callable[[float], float],
    duration: float,
) -> dict:  # fmt: skip
    """Control rates of a running graph without and with the bridge node, in turn: the bridge
    with no viewer, with a viewer subscribed to every channel, with a slow viewer (it sleeps
    50 ms before each message it reads, far slower than the bridge sends), then without the
    bridge again. ``measure(seconds)`` returns the graph's control rate over that window;
    ``spin(seconds)`` keeps the caller's watcher node running meanwhile."""
    from egoseek.runtime.testing import NodeProcess, node_environment

    from .client import FoxgloveClient

    port = _free_port()
    params = {"port": port, "stats_period": 0.0}
    rates: dict[str, float] = {"off": measure(duration)}
    bridge = NodeProcess("egoseek.nodes.foxglove_bridge", node_environment(env, "foxglove", params),
                         logs / "foxglove.log")  # fmt: skip
    try:
        _spin_until(spin, lambda: "Foxglove: open" in bridge.output() or bridge.poll() is not None)
        if bridge.poll() is not None:
            raise RuntimeError(f"the bridge did not start; its log: {logs / 'foxglove.log'}")
        cpu_before, wall_before = _cpu_seconds(bridge.pid), time.monotonic()
        rates["bridge"] = measure(duration)
        received = {}
        for name, delay in (("viewer", 0.0), ("slow_viewer", 0.05)):
            with FoxgloveClient(port, None, read_delay=delay, keep=False) as client:
                _spin_until(spin, lambda client=client: sum(client.counts.values()) > 0)
                rates[name] = measure(duration)
                received[name] = sum(client.counts.values())
        cpu = (_cpu_seconds(bridge.pid) - cpu_before) / (time.monotonic() - wall_before)
    finally:
        bridge.stop(signal.SIGINT)
    rates["off_again"] = measure(duration)
    off = (rates["off"] + rates["off_again"]) / 2
    stopped = [line for line in bridge.output().splitlines() if "stopped:" in line]
    return {
        "control_hz": {k: round(v, 2) for k, v in rates.items()},
        "ratio_bridge": round(rates["bridge"] / off, 3),
        "ratio_viewer": round(rates["viewer"] / off, 3),
        "ratio_slow_viewer": round(rates["slow_viewer"] / off, 3),
        "bridge_cpu_share": round(cpu, 3),  # of one core, while it ran
        "viewer_messages": received,
        "bridge": stopped[-1].split("stopped: ", 1)[1] if stopped else "",
    }


def _spin_until(spin: Callable[[float], None], done: Callable[[], bool], timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        spin(0.2)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a running process (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
