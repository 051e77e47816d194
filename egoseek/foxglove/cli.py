"""``egoseek log export --foxglove`` and ``egoseek play --foxglove`` (registered by
egoseek/logs/cli.py, which owns the other log verbs)."""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from pathlib import Path
from typing import Any

EXIT_ERROR = 2
EXPORT_EPILOG = """examples:
  egoseek log export run.mcap --foxglove                       # -> run.foxglove.mcap
  egoseek log export run.mcap --foxglove -o run.foxglove.mcap --only-foxglove
  egoseek log export run.mcap --foxglove --scene 3 --json      # the home of seed 3

Open the file in Foxglove (File > Open local file) with the layout that `--json` and the last
line name (Layouts > Import from file...). What each channel holds: docs/foxglove.md."""


def add_export(verbs: Any) -> None:
    p = verbs.add_parser(
        "export",
        help="convert a log for Foxglove (images, 3D scene, plots, logs)",
        description=textwrap.fill(
            "Write a derived MCAP file that Foxglove shows without configuring anything: the "
            "depth and mask as foxglove.RawImage, the home, body, head frustum, plan and target "
            "as foxglove.SceneUpdate with foxglove.FrameTransforms (world -> body -> head -> "
            "camera), node logs as foxglove.Log and the episode's progress for plots. The raw "
            "log is only read. The raw channels are copied beside the Foxglove ones (so the "
            "file still plays with `egoseek play`) unless --only-foxglove. A log without some "
            "topic exports what it can and lists what is missing.",
            88,
        ),
        epilog=EXPORT_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("file", help="the MCAP log (egoseek record, or launch ... record:=)")
    p.add_argument("--foxglove", action="store_true", help="export for Foxglove (required: the "
                   "only format so far)")  # fmt: skip
    p.add_argument(
        "-o", "--output", default=None, help="file to write (default FILE.foxglove.mcap)"
    )
    p.add_argument("--only-foxglove", action="store_true",
                   help="leave the raw egoseek channels out (a smaller file)")  # fmt: skip
    p.add_argument("--overwrite", action="store_true", help="replace OUTPUT if it exists")
    p.add_argument("--scene", default=None, metavar="SEED|PATH",
                   help="the home (a seed, or a mesh file) when the log's metadata does not say "
                   "or its mesh moved")  # fmt: skip
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.set_defaults(func=export_command)


def export_command(args: argparse.Namespace) -> int:
    from egoseek.logs.reader import LogError

    from .export import ExportError, export_foxglove
    from .layout import LAYOUT_PATH

    if not args.foxglove:
        return _fail("say which format: --foxglove (the only one so far)")
    output = args.output or str(_default_output(args.file))
    bar = _bar(args.file)
    try:
        report = export_foxglove(args.file, output, only_foxglove=args.only_foxglove,
                                 overwrite=args.overwrite, scene=args.scene,
                                 progress=None if bar is None else bar.update_to)  # fmt: skip
    except (ExportError, LogError) as exc:
        return _fail(str(exc))
    except KeyboardInterrupt:
        print(f"\ninterrupted: nothing written to {output}", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print(json.dumps({**report.to_dict(), "layout": str(LAYOUT_PATH)}, indent=2))
        return 0
    print(_summary(report), file=sys.stderr)
    print(f"open {output} in Foxglove with the layout {LAYOUT_PATH}", file=sys.stderr)
    return 0


def _default_output(path: str) -> Path:
    source = Path(path)
    return source.with_name(source.stem + ".foxglove.mcap")


def _summary(report) -> str:
    lines = [
        f"exported {report.source} ({report.log_duration_s:.1f} s of log, {report.messages} "
        f"messages) to {report.output} in {report.seconds:.2f} s ({report.speedup:.0f}x the "
        "log's pace)",
        f"  foxglove: {sum(report.foxglove.values())} messages on {len(report.foxglove)} "
        f"channels ({', '.join(sorted(report.foxglove))})",
        f"  raw:      {sum(report.raw.values())} messages on {len(report.raw)} channels"
        + (" (left out: --only-foxglove)" if report.only_foxglove else ""),
        f"  scene:    {report.scene}",
    ]
    for topic, why in sorted(report.unconverted.items()):
        lines.append(f"  {topic}: {why}")
    for topic, needs in sorted(report.missing.items()):
        lines.append(f"  missing: {topic} (needs {', '.join(needs)})")
    for topic, bad in sorted(report.bad.items()):
        lines.append(f"  not shown: {bad['count']} {topic} messages ({bad['first']})")
    if report.truncated:
        lines.append("  the log is truncated (its recorder was killed): exported what it holds")
    return "\n".join(lines)


def _bar(path: str):
    """A tqdm bar in log seconds on a terminal (None elsewhere, or for a file it cannot read:
    the export says what is wrong with it)."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    from egoseek.logs.reader import LogError, LogReader

    try:
        info = LogReader(path).info()
    except LogError:
        return None
    if info.start_s is None:
        return None
    bar = tqdm(total=round(info.duration_s, 2), unit="s", desc="export", file=sys.stderr)

    def update_to(msg) -> None:
        done = round(min(msg.log_time - info.start_s, info.duration_s), 2)
        if done > bar.n:
            bar.update(done - bar.n)

    bar.update_to = update_to
    return bar


# -- play --foxglove ------------------------------------------------------------------------------


def add_play_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--foxglove", action="store_true",
                   help="play to Foxglove on a WebSocket server instead of into a graph")  # fmt: skip
    p.add_argument("--port", type=int, default=8765, help="--foxglove: the server's port (8765)")
    p.add_argument("--host", default="127.0.0.1",
                   help="--foxglove: the address to bind (127.0.0.1; 0.0.0.0 for every "
                   "interface)")  # fmt: skip


def play_command(args: argparse.Namespace, reader, options) -> int:
    """Serve ``reader`` to Foxglove on its timeline (``options``: egoseek.logs.PlayOptions)."""
    import threading

    import foxglove

    from egoseek.logs.player import Player
    from egoseek.logs.signals import stop_on_signals

    from .convert import scene_output
    from .export import scene_for_log
    from .layout import LAYOUT_PATH
    from .live import LogToFoxglove, ServeError, serve, url, wait_for_client
    from .sink import FoxgloveSink

    if args.clock:
        return _fail("--clock publishes /clock into a graph; --foxglove plays without one")
    context = foxglove.Context()
    try:
        server, watchers = serve(context, args.host, args.port, time_capability=True)
    except ServeError as exc:
        return _fail(f"{exc} with --port PORT")
    sink = FoxgloveSink(context, eager=True)
    say = lambda text: print(text, file=sys.stderr, flush=True)  # noqa: E731
    say(f"Foxglove: open {url(args.host, args.port)} (layout: {LAYOUT_PATH})")
    mesh, where = scene_for_log(reader)
    if mesh is None:
        say(f"warning: no home in the 3D view: {where}")
    scene = None if mesh is None else scene_output(mesh, 0, where)
    stop = threading.Event()
    publish = LogToFoxglove(sink, server, watchers, scene)
    stats = None
    with stop_on_signals(stop.set):
        if wait_for_client(watchers, stop, say) and not stop.wait(args.delay):
            stats = Player(reader, publish, options, stop).run()
            stop.wait(0.5)  # let the last messages out
    server.stop()
    if stats is None:
        say("stopped before a client connected: nothing played")
        return 0
    if args.json:
        print(json.dumps({**stats.to_dict(), "foxglove_messages": publish.sent}))
    say(f"played {stats.messages} msgs ({stats.log_s:.2f} s of log) to Foxglove in "
        f"{stats.wall_s:.2f} s at rate {args.rate:g}: {publish.sent} messages sent; lag "
        f"{stats.lag_s:.3f} s ({stats.slowdowns} slowdowns)")  # fmt: skip
    return 0


def _fail(text: str) -> int:
    print(f"error: {text}", file=sys.stderr)
    return EXIT_ERROR
