"""``egoseek record``, ``egoseek play``, ``egoseek log info``, ``egoseek log compare`` and
``egoseek log export`` (egoseek/foxglove/cli.py, with ``play --foxglove``)."""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import textwrap
from typing import Any

from egoseek.foxglove.cli import add_export, add_play_options
from egoseek.runtime.cli import add_key_options, apply_key_options

EXIT_ERROR = 2


def register(commands: Any, bench: Any) -> None:
    """Add the log verbs to the ``egoseek`` parser (see egoseek/cli.py)."""
    _add_record(commands)
    _add_play(commands)
    log = commands.add_parser(
        "log",
        help="inspect and compare MCAP logs",
        description="Inspect MCAP logs (`log info`) and compare a topic between two (`log compare`).",
    )
    verbs = log.add_subparsers(dest="log_command", metavar="VERB")
    log.set_defaults(func=lambda args: log.print_help() or EXIT_ERROR)
    _add_info(verbs)
    _add_compare(verbs)
    add_export(verbs)
    if bench is not None:
        _add_bench(bench)


def _parser(commands: Any, name: str, help: str, description: str, epilog: str):
    return commands.add_parser(
        name,
        help=help,
        description=textwrap.fill(description, 88),
        epilog=epilog,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )


# -- record ------------------------------------------------------------------------------------


def _add_record(commands: Any) -> None:
    p = _parser(
        commands,
        "record",
        "record topics of the live graph to an MCAP file",
        "Record the graph's messages, undecoded, to a chunked zstd MCAP file. With no TOPIC, "
        "every topic is recorded, including topics that appear later. Ctrl-C, SIGTERM or "
        "--duration stop cleanly. If the recorder is killed (SIGKILL, the OOM killer), "
        "the file stays readable and loses at most about the last --flush-interval seconds.",
        "examples:\n"
        "  egoseek record -o run.mcap                      # everything, until Ctrl-C\n"
        "  egoseek record -o run.mcap --duration 5 camera/depth head/state\n"
        "  EGOSEEK_HUB=/tmp/egoseek-run egoseek record -o run.mcap   # another graph",
    )
    p.add_argument("topics", nargs="*", metavar="TOPIC", help="topics to record (default: all)")
    p.add_argument("-o", "--output", default=None, help="file to write (default: run-DATE.mcap)")
    p.add_argument("--duration", type=_positive, default=None, metavar="S", help="stop after S s")
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it exists")
    p.add_argument("--compression", choices=["zstd", "lz4", "none"], default="zstd")
    p.add_argument(
        "--flush-interval",
        type=_positive,
        default=0.5,
        metavar="S",
        help="close a chunk at least this often; bounds what a crash loses (default 0.5 s)",
    )
    add_key_options(p)
    p.set_defaults(func=_record)


def _record(args: argparse.Namespace) -> int:
    from egoseek.runtime import AddressError, Node
    from egoseek.runtime.security import Transport

    apply_key_options(args)
    try:
        Transport.from_environ()  # tcp without keys, bad keys, an unsafe folder: before the file
    except AddressError as exc:
        return _fail(str(exc))

    from .recorder import Recorder
    from .writer import LogWriteError, LogWriter

    path = args.output or datetime.datetime.now().strftime("run-%Y%m%d-%H%M%S.mcap")
    try:
        writer = LogWriter(
            path,
            flush_interval_s=args.flush_interval,
            compression=args.compression,
            overwrite=args.overwrite,
        )
    except LogWriteError as exc:
        return _fail(str(exc))
    node = Node("recorder")
    recorder = Recorder(node, writer, args.topics or None)
    what = ", ".join(args.topics) if args.topics else "all topics"
    print(f"recording {what} to {path} (Ctrl-C to stop)", file=sys.stderr, flush=True)
    tty = sys.stderr.isatty()

    def progress(recorder) -> None:
        end = "\r" if tty else "\n"
        print(recorder.progress(), end=end, file=sys.stderr, flush=True)

    try:
        recorder.run(args.duration, progress, 1.0 if tty else 5.0)
    finally:
        node.close()
    stats = writer.stats
    if tty:
        print(file=sys.stderr)
    line = (
        f"wrote {path}: {stats.messages} msgs, {stats.bytes / 1e6:.1f} MB, "
        f"{len(stats.topics)} topics"
    )
    if recorder.dropped:
        line += f"; {recorder.dropped} msgs dropped because the recorder fell behind"
    if recorder.refused:
        line += f"; {recorder.refused} malformed msgs not recorded"
    print(line, file=sys.stderr)
    return _fail(recorder.error) if recorder.error else 0


# -- play --------------------------------------------------------------------------------------


def _add_play(commands: Any) -> None:
    p = _parser(
        commands,
        "play",
        "publish a log's messages into the live graph",
        "Publish a log's messages on their original topics with their original timing (or "
        "--rate times faster). All topics are played in one log-time order: when playback "
        "cannot keep up, the whole timeline slows down (nothing is reordered or dropped) and "
        "the total lag is reported at the end. With --foxglove there is no graph: the log "
        "plays to Foxglove on a WebSocket server (docs/foxglove.md), once a client connects.",
        "examples:\n"
        "  egoseek play run.mcap\n"
        "  egoseek play run.mcap --rate 2 --loop --topics camera/depth,head/state\n"
        "  egoseek play run.mcap --start 1.5 --clock     # nodes with use_sim_time follow it\n"
        "  egoseek play run.mcap --json                  # stats as JSON at the end\n"
        "  egoseek play run.mcap --foxglove              # to Foxglove on ws://localhost:8765",
    )
    p.add_argument("file", help="the MCAP log")
    p.add_argument("--rate", type=_positive, default=1.0, help="speed factor (default 1)")
    p.add_argument("--loop", action="store_true", help="play again from the start, until Ctrl-C")
    p.add_argument("--topics", type=_topic_list, default=None, help="comma-separated topics")
    p.add_argument("--start", type=_non_negative, default=0.0, metavar="S",
                   help="start S seconds into the log")  # fmt: skip
    p.add_argument("--clock", action="store_true", help="publish the log's time on /clock")
    p.add_argument("--clock-hz", type=_positive, default=100.0, help="/clock rate (default 100)")
    p.add_argument("--delay", type=_non_negative, default=1.0, metavar="S",
                   help="wait S s for subscribers to connect before the first message (default 1)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the playback stats as JSON")
    add_key_options(p)
    add_play_options(p)
    p.set_defaults(func=_play)


def _play(args: argparse.Namespace) -> int:
    from egoseek.runtime import AddressError, HubUnavailable, Node, parse_hub_address
    from egoseek.runtime.registry import require_hub

    from .player import PlayOptions, play
    from .reader import LogError, LogReader, damage_warning, truncation_warning

    apply_key_options(args)

    try:
        reader = LogReader(args.file)
        info = reader.info()
    except LogError as exc:
        return _fail(str(exc))
    if info.truncated:
        print(truncation_warning(info), file=sys.stderr)
    if info.damaged_chunks:  # the reader leaves them out: what is played is intact
        print(damage_warning(info).replace("warning:", "warning: skipping", 1), file=sys.stderr)
    missing = sorted(set(args.topics or ()) - set(info.topics))
    if missing:
        return _fail(
            f"{args.file} has no topic {', '.join(missing)}; it has: {', '.join(sorted(info.topics))}"
        )
    options = PlayOptions(
        rate=args.rate, loop=args.loop, topics=args.topics, start_s=args.start,
        clock=args.clock, clock_hz=args.clock_hz,
    )  # fmt: skip
    if args.foxglove:
        from egoseek.foxglove.cli import play_command

        return play_command(args, reader, options)
    try:
        require_hub(parse_hub_address())  # says why: nothing there, or our keys refused
        node = Node("player")
    except (AddressError, HubUnavailable) as exc:  # also tcp without keys, an unsafe folder
        return _fail(str(exc))
    bar = _play_bar(info, args)
    try:
        stats = play(node, reader, options, args.delay, None if bar is None else bar.update_to)
    except LogError as exc:
        return _fail(str(exc))
    finally:
        if bar is not None:
            bar.close()
        node.close()
    if args.json:
        print(json.dumps(stats.to_dict()))
    line = (
        f"played {stats.messages} msgs ({stats.log_s:.2f} s of log) in {stats.wall_s:.2f} s at "
        f"rate {args.rate:g}; lag {stats.lag_s:.3f} s behind the log's timeline "
        f"({stats.slowdowns} slowdowns)"
    )
    if stats.skipped:
        line += f"; skipped {stats.skipped} (other tools' encodings, or damaged)"
    print(line, file=sys.stderr)
    return 0


def _play_bar(info, args):
    """A tqdm bar in log seconds (only on a terminal; never with --loop)."""
    if args.loop or not sys.stderr.isatty() or info.start_s is None:
        return None
    from tqdm import tqdm

    bar = tqdm(total=round(info.duration_s, 2), unit="s", desc="play", file=sys.stderr)
    start = info.start_s

    def update_to(msg) -> None:
        done = round(min(msg.log_time - start, info.duration_s), 2)
        bar.update(max(0.0, done - bar.n))

    bar.update_to = update_to
    return bar


# -- log info ----------------------------------------------------------------------------------


def _add_info(verbs: Any) -> None:
    p = _parser(
        verbs,
        "info",
        "summarise a log: duration, topics, types, counts",
        "Summarise an MCAP log. A truncated log (its recorder was killed) is read up to its "
        "last complete chunk, with a warning saying what was recovered.",
        "examples:\n  egoseek log info run.mcap\n  egoseek log info run.mcap --json | jq .topics",
    )
    p.add_argument("file", help="the MCAP log")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_info)


def _info(args: argparse.Namespace) -> int:
    from .reader import LogError, LogReader, damage_warning, truncation_warning

    try:
        info = LogReader(args.file).info()
    except LogError as exc:
        return _fail(str(exc))
    if info.truncated:
        print(truncation_warning(info), file=sys.stderr)
    if info.damaged_chunks:
        print(damage_warning(info), file=sys.stderr)
    print(json.dumps(info.to_dict(), indent=2) if args.json else _info_text(info))
    return 1 if info.damaged_chunks else 0


def _info_text(info) -> str:
    def when(t: float | None) -> str:
        if t is None:
            return "-"
        return datetime.datetime.fromtimestamp(t).isoformat(sep=" ", timespec="milliseconds")

    lines = [
        f"file:        {info.path} ({info.size_bytes / 1e6:.2f} MB"
        f"{', truncated' if info.truncated else ''})",
        f"duration:    {info.duration_s:.3f} s ({when(info.start_s)} -> {when(info.end_s)})",
        f"messages:    {info.message_count}",
        f"chunks:      {info.chunk_count} ({', '.join(info.compression) or 'none'})"
        + (f", {len(info.damaged_chunks)} DAMAGED" if info.damaged_chunks else ""),
        "topics:",
    ]
    width = max((len(name) for name in info.topics), default=0)
    for name, topic in sorted(info.topics.items()):
        lines.append(f"  {name:<{width}}  {topic.count:>8}  {topic.type}")
    return "\n".join(lines)


# -- log compare -------------------------------------------------------------------------------


def _add_compare(verbs: Any) -> None:
    p = _parser(
        verbs,
        "compare",
        "compare one topic's messages between two logs",
        "Compare TOPIC message by message between two logs: floats within tolerance, the rest "
        "exactly, `stamp` fields ignored. Exit code 0 when they match, 1 when they differ. "
        "Use it to check that replaying a run's observations reproduces its decisions.",
        "examples:\n"
        "  egoseek log compare run.mcap replay.mcap --topic policy/action\n"
        "  egoseek log compare a.mcap b.mcap --topic camera/depth --atol 1e-4 --json",
    )
    p.add_argument("a", help="the reference log")
    p.add_argument("b", help="the log to check")
    p.add_argument("--topic", required=True, help="the topic to compare")
    p.add_argument("--atol", type=_non_negative, default=1e-6, help="absolute float tolerance")
    p.add_argument("--rtol", type=_non_negative, default=1e-5, help="relative float tolerance")
    p.add_argument("--ignore", type=_topic_list, default=["stamp"],
                   help="comma-separated fields to skip (default: stamp)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_compare)


def _compare(args: argparse.Namespace) -> int:
    from .compare import compare_logs
    from .reader import LogError

    try:
        result = compare_logs(
            args.a, args.b, args.topic, args.atol, args.rtol, tuple(args.ignore or ())
        )
    except LogError as exc:
        return _fail(str(exc))
    if result.count_a == 0:
        return _fail(f"{args.a} has no messages on {args.topic!r}")
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
    else:
        verdict = "match" if result.equal else "DIFFER"
        print(
            f"{args.topic}: {verdict}: {result.count_a} vs {result.count_b} messages, "
            f"{result.mismatch_count} field mismatches in {result.compared} compared"
        )
        for m in result.mismatches:
            print(f"  message {m.index}, {m.field}: {m.detail}")
    return 0 if result.equal else 1


# -- bench logs -------------------------------------------------------------------------------


def _add_bench(bench: Any) -> None:
    p = _parser(
        bench,
        "logs",
        "recording cost vs plain mcap, SIGKILL loss, playback timing",
        "Measure, in one run: write throughput of egoseek's LogWriter against mcap's plain "
        "Writer on the same messages; what a SIGKILLed 100 Hz writer loses; how late a "
        "500 Hz playback keeps the spacing of messages; how fast the demo's log exports for "
        "Foxglove (against the log's duration). Takes about a minute.",
        "examples:\n  egoseek bench logs\n  egoseek bench logs --json --kill-runs 5\n"
        "  egoseek bench logs --export-log runs/long.mcap",
    )
    p.add_argument("--count", type=int, default=2000, help="messages per write measurement")
    p.add_argument("--kill-runs", type=int, default=3, help="SIGKILL trials (default 3)")
    p.add_argument("--export-log", default=None, metavar="FILE",
                   help="the log to export (default: demo_out/run.mcap, from `egoseek demo`)")  # fmt: skip
    p.add_argument("--export-repeat", type=int, default=10, metavar="N",
                   help="also export the log N times over, for memory (default 10)")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_bench_logs)


def _bench_logs(args: argparse.Namespace) -> int:
    from .bench import run

    return run(args)


# -- helpers -----------------------------------------------------------------------------------


def _fail(text: str) -> int:
    print(f"error: {text}", file=sys.stderr)
    return EXIT_ERROR


def _positive(text: str) -> float:
    value = _number(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _non_negative(text: str) -> float:
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be 0 or more, got {text}")
    return value


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None


def _topic_list(text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise argparse.ArgumentTypeError("give at least one name, e.g. camera/depth,head/state")
    return items


def main(argv: list[str] | None = None) -> int:
    """Only the log verbs: ``python -m egoseek.logs.cli play run.mcap`` (same as ``egoseek``)."""
    parser = argparse.ArgumentParser(prog="egoseek", description="egoseek's log verbs")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    register(commands, None)
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return EXIT_ERROR
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
