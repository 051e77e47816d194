"""``egoseek bench logs``: what recording costs, what a SIGKILL loses, how well playback keeps time.

Three measurements, all on this machine in one run:

- **write**: messages per second through :class:`LogWriter` (timed chunk closing, channel
  lookup, ``join``) against mcap's plain ``Writer`` with the same chunk size and compression on
  the same pre-encoded messages: the floor. Depth frames are random (the worst case for zstd).
- **kill**: a writer process logs ``HeadState`` at 100 Hz and is SIGKILLed after 1.5-2.5 s; the
  loss is the kill time minus the last recovered message's log time (each file is read back).
- **play**: a 500 Hz two-topic log played into an in-process sink; the error of the spacing
  between consecutive messages against the log's 2 ms (p50, p99), and the player's reported lag
  (how far the whole timeline slowed down).
- **export**: ``egoseek log export --foxglove`` of the demo's log (``--export-log``), against the
  log's own duration and against only reading it (egoseek/foxglove/bench.py).

``python -m egoseek.logs.bench writer PATH`` is the writer process of the kill measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.writer import Writer

from egoseek.messages import DepthImage, Header, HeadState, encode, join

from .player import Player
from .reader import LogReader
from .writer import LogWriter

CHUNK_SIZE = 4 * 1024 * 1024
REPEATS = 3


def run(args: argparse.Namespace) -> int:
    from egoseek.foxglove.bench import bench_export

    results = {
        "write": [bench_write(kind, args.count) for kind in ("head_state", "depth_84x84")],
        "kill": bench_kill(args.kill_runs),
        "play": bench_play(),
        "export": bench_export(args.export_log, args.export_repeat),
    }
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        print(_table(results))
    return 0


# -- write -------------------------------------------------------------------------------------


def _messages(kind: str, count: int) -> list[tuple[Header, bytes, list[bytes]]]:
    """``count`` distinct encoded messages (identical ones would flatter zstd)."""
    rng = np.random.default_rng(0)
    out = []
    for i in range(count):
        if kind == "head_state":
            msg = HeadState(stamp=time.time(), pan=float(rng.random()), tilt=float(rng.random()))
        else:
            depth = rng.random((84, 84), dtype=np.float32)
            msg = DepthImage(stamp=time.time(), depth=depth, mask=(depth > 0.9).astype(np.uint8))
        body, arrays = encode(msg)
        out.append((Header(msg.TYPE, msg.SCHEMA_HASH, i, msg.stamp, "bench"), body,
                    [bytes(a) for a in arrays]))  # fmt: skip
    return out


def bench_write(kind: str, count: int) -> dict:
    messages = _messages(kind, count)
    plain_s, ours_s = float("inf"), float("inf")
    for _ in range(REPEATS):  # interleaved, best of each: this machine is shared
        with tempfile.TemporaryDirectory(prefix="eg-bench-") as tmp:
            plain_s = min(plain_s, _time_plain(Path(tmp) / "plain.mcap", messages))
            seconds, size = _time_ours(Path(tmp) / "ours.mcap", messages)
            ours_s = min(ours_s, seconds)
    nbytes = sum(len(join(body, arrays)) for _, body, arrays in messages) / count
    return {
        "message": kind,
        "bytes": round(nbytes),
        "count": count,
        "ours_msgs_per_s": round(count / ours_s),
        "plain_mcap_msgs_per_s": round(count / plain_s),
        "ratio": round(ours_s / plain_s, 2),
        "ours_mb_per_s": round(count * nbytes / ours_s / 1e6, 1),
        "file_bytes_per_msg": round(size / count),
    }


def _time_plain(path: Path, messages) -> float:
    with open(path, "wb") as f:
        began = time.perf_counter()
        writer = Writer(f, chunk_size=CHUNK_SIZE)
        writer.start()
        schema = writer.register_schema("bench", "", b"")
        channel = writer.register_channel("bench", "egoseek-msgpack", schema)
        for header, body, arrays in messages:
            now = time.time_ns()
            writer.add_message(channel, now, join(body, arrays), now, header.seq)
        writer.finish()
        return time.perf_counter() - began


def _time_ours(path: Path, messages) -> tuple[float, int]:
    began = time.perf_counter()
    with LogWriter(path, chunk_size=CHUNK_SIZE) as log:
        for header, body, arrays in messages:
            log.write("bench", header, body, arrays)
    return time.perf_counter() - began, path.stat().st_size


# -- kill --------------------------------------------------------------------------------------


def writer_process(path: str, rate: float = 100.0) -> None:
    """Log HeadState at ``rate`` Hz until killed (the victim of the kill measurement)."""
    with LogWriter(path) as log:
        print("ready", flush=True)
        seq = 0
        while True:
            log.write_message("head/state", HeadState(stamp=time.time(), pan=0.0, tilt=0.0), seq)
            seq += 1
            time.sleep(1.0 / rate)


def bench_kill(runs: int) -> dict:
    losses = []
    with tempfile.TemporaryDirectory(prefix="eg-bench-") as tmp:
        for i in range(runs):
            path = Path(tmp) / f"killed-{i}.mcap"
            proc = subprocess.Popen(
                [sys.executable, "-m", "egoseek.logs.bench", "writer", str(path)],
                stdout=subprocess.PIPE, text=True,
            )  # fmt: skip
            proc.stdout.readline()  # "ready"
            time.sleep(random.uniform(1.5, 2.5))
            os.kill(proc.pid, signal.SIGKILL)
            killed_at = time.time()
            proc.wait()
            info = LogReader(path).info()
            losses.append(killed_at - (info.end_s or killed_at))
    return {
        "runs": runs,
        "rate_hz": 100,
        "flush_interval_s": 0.5,
        "loss_max_s": round(max(losses), 3),
        "loss_mean_s": round(sum(losses) / len(losses), 3),
    }


# -- play --------------------------------------------------------------------------------------


def bench_play(n: int = 1000, hz: float = 500.0) -> dict:
    t0 = 1_800_000_000 * 10**9
    with tempfile.TemporaryDirectory(prefix="eg-bench-") as tmp:
        path = Path(tmp) / "play.mcap"
        with LogWriter(path) as log:
            for i in range(n):
                msg = HeadState(stamp=i, pan=0.0, tilt=0.0)
                log.write_message("a" if i % 2 else "b", msg, i, i, t0 + int(i / hz * 1e9))
        sent: list[float] = []
        stats = Player(LogReader(path), lambda *msg: sent.append(time.monotonic())).run()
    spacing_error = np.abs(np.diff(sent) - 1.0 / hz)  # jitter between consecutive messages
    return {
        "messages": n,
        "rate_hz": hz,
        "spacing_error_p50_us": round(float(np.percentile(spacing_error, 50)) * 1e6),
        "spacing_error_p99_us": round(float(np.percentile(spacing_error, 99)) * 1e6),
        "lag_s": round(stats.lag_s, 4),
        "slowdowns": stats.slowdowns,
    }


def _table(results: dict) -> str:
    lines = ["write (msgs/s)     bytes    ours   plain mcap  ratio   MB/s  file B/msg"]
    for w in results["write"]:
        lines.append(
            f"  {w['message']:<14} {w['bytes']:>7} {w['ours_msgs_per_s']:>7} "
            f"{w['plain_mcap_msgs_per_s']:>11} {w['ratio']:>6} {w['ours_mb_per_s']:>6} "
            f"{w['file_bytes_per_msg']:>10}"
        )
    k = results["kill"]
    lines.append(
        f"kill: {k['runs']} SIGKILLs of a 100 Hz writer: lost at most {k['loss_max_s']} s "
        f"(mean {k['loss_mean_s']} s; flush interval {k['flush_interval_s']} s)"
    )
    p = results["play"]
    lines.append(
        f"play: {p['messages']} msgs at {p['rate_hz']:g} Hz: spacing error p50 "
        f"{p['spacing_error_p50_us']} us, p99 {p['spacing_error_p99_us']} us; "
        f"lag {p['lag_s']} s ({p['slowdowns']} slowdowns)"
    )
    e = results["export"]
    if "skipped" in e:
        lines.append(f"export: skipped: {e['skipped']}")
    else:
        lines.append(
            f"export --foxglove: {e['log']} ({e['log_duration_s']} s, {e['messages']} msgs) in "
            f"{e['export_s']} s: {e['speedup']}x faster than the log (target 5x); "
            f"--only-foxglove {e['only_foxglove_s']} s; reading and decoding alone "
            f"{e['read_and_decode_s']} s; peak RSS {e['peak_rss_mb']} MB, "
            f"{e['repeated_peak_rss_mb']} MB for the log {e['repeat']} times over "
            f"({e['repeated_log_duration_s']} s, exported in {e['repeated_export_s']} s)"
        )
    return "\n".join(lines)


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "writer":
        writer_process(sys.argv[2])
