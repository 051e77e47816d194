"""``egoseek log export --foxglove``: a log, streamed into a Foxglove-ready MCAP file.

The raw log is only read. The derived file is written by the foxglove-sdk's MCAP writer to
``OUT.partial`` and renamed to ``OUT`` when complete, so an interrupted export leaves no
half-written file under the name asked for. Messages are read one at a time in log-time
order, converted and written (memory does not grow with the log's length). Every raw channel
is copied beside the Foxglove ones (unless ``only_foxglove``), with its payloads and log times,
so ``egoseek play`` and ``egoseek log info`` read the derived file too. The home's mesh is
written once, at the log's start, from the first ``episode/status`` (its procedural seed or
mesh path) or from ``scene``.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from egoseek import __version__
from egoseek.logs.reader import LogMessage, LogReader
from egoseek.messages import DecodeError, message_type

from .convert import CHANNELS, SOURCES, Converter, load_scene_mesh, scene_output, scene_source
from .sink import FoxgloveSink

EXPORT_METADATA = "egoseek.foxglove_export"


class ExportError(ValueError):
    """The export cannot start (a bad input, an output it may not write); one line."""


@dataclasses.dataclass
class ExportReport:
    """What an export did (``egoseek log export --json`` prints :meth:`to_dict`)."""

    source: str
    output: str
    log_duration_s: float = 0.0
    truncated: bool = False
    messages: int = 0  # records read from the raw log
    seconds: float = 0.0  # wall time of the export
    foxglove: dict[str, int] = dataclasses.field(default_factory=dict)  # Foxglove topic -> count
    raw: dict[str, int] = dataclasses.field(default_factory=dict)  # raw topic -> records copied
    missing: dict[str, list[str]] = dataclasses.field(default_factory=dict)  # topic -> needs
    unconverted: dict[str, str] = dataclasses.field(default_factory=dict)  # topic -> why raw only
    bad: dict[str, dict] = dataclasses.field(default_factory=dict)  # topic -> count, first reason
    scene: str = ""  # where the home came from, or why there is none
    only_foxglove: bool = False

    @property
    def speedup(self) -> float:
        """How many times faster than the log's own duration the export ran."""
        return self.log_duration_s / self.seconds if self.seconds > 0 else float("inf")

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["seconds"] = round(self.seconds, 3)
        out["speedup"] = round(self.speedup, 1) if self.seconds > 0 else None
        return out


def export_foxglove(
    source: str | os.PathLike,
    output: str | os.PathLike,
    *,
    only_foxglove: bool = False,
    overwrite: bool = False,
    scene: str | None = None,
    progress: Callable[[LogMessage], None] | None = None,
) -> ExportReport:
    """Export ``source`` to ``output``; raises ExportError (or LogError) before writing anything
    when the input or output is unusable. ``scene``: a home seed or a mesh path overriding the
    log's episode metadata."""
    began = time.perf_counter()
    source, output = Path(source), Path(output)
    reader = LogReader(source)  # LogError: missing, empty, not MCAP
    _check_output(source, output, overwrite)
    info = reader.info()
    report = ExportReport(str(source), str(output), info.duration_s, info.truncated,
                          only_foxglove=only_foxglove)  # fmt: skip
    report.missing = {
        topic: [t for t in needs if t not in info.topics] for topic, (_, needs) in CHANNELS.items()
    }
    mesh, report.scene = scene_for_log(reader, scene)
    if mesh is None:
        report.missing["/scene/home"] = [report.scene]
    report.missing = {topic: needs for topic, needs in report.missing.items() if needs}
    partial = output.with_name(output.name + ".partial")
    context = foxglove.Context()
    options = MCAPWriteOptions(compression=MCAPCompression.Zstd, profile="")
    try:
        writer = foxglove.open_mcap(partial, allow_overwrite=True, context=context,
                                    writer_options=options)  # fmt: skip
    except Exception as exc:  # the SDK raises its own error types
        raise ExportError(f"cannot write {output}: {exc}") from None
    try:
        writer.write_metadata(EXPORT_METADATA, {"source": str(source), "egoseek_version": __version__,
                                                "only_foxglove": str(only_foxglove).lower()})  # fmt: skip
        sink = FoxgloveSink(context)
        if mesh is not None and info.start_s is not None:
            sink.log(scene_output(mesh, round(info.start_s * 1e9), report.scene))
        _stream(reader, sink, Converter(), report, progress)
        writer.close()
    except BaseException:
        writer.close()
        partial.unlink(missing_ok=True)
        raise
    partial.replace(output)
    report.seconds = time.perf_counter() - began
    report.foxglove, report.raw = dict(sink.counts), dict(sink.raw_counts)
    return report


def _check_output(source: Path, output: Path, overwrite: bool) -> None:
    if output.suffix != ".mcap":
        raise ExportError(f"{output}: the output must be an .mcap file (e.g. run.foxglove.mcap)")
    if output.exists() and output.resolve() == source.resolve():
        raise ExportError(f"{output} is the log being exported: the raw log is never modified; "
                          "name another file with -o")  # fmt: skip
    if output.is_dir():
        raise ExportError(f"{output} is a directory; name a file with -o")
    if output.exists() and not overwrite:
        raise ExportError(f"{output} already exists; choose another name or pass --overwrite")
    if not output.parent.is_dir():
        raise ExportError(f"cannot write {output}: no folder {output.parent}")


def scene_for_log(reader: LogReader, override: str | None = None) -> tuple[Any, str]:
    """The home's mesh from ``override`` (a seed or a mesh path) or the log's first
    episode/status, and where it came from; ``(None, why not)`` when there is none."""
    if override is not None:
        where = ("seed", int(override)) if override.strip().isdigit() else ("path", override)
    else:
        where = None
        for msg in reader.messages(topics=["episode/status"]):
            try:
                where = scene_source(_decode(msg))
            except (DecodeError, KeyError):
                continue
            break
        if where is None:
            return None, "the log names no scene (no episode/status); give --scene SEED|PATH"
    try:
        mesh = load_scene_mesh(where)
    except Exception as exc:  # a moved mesh file, an unreadable one
        return None, f"cannot build the scene {where[1]}: {exc}; give --scene SEED|PATH"
    return mesh, (f"home seed {where[1]}" if where[0] == "seed" else str(where[1]))


def _decode(msg: LogMessage):
    """The message object, for this build's version of the type (DecodeError/KeyError otherwise)."""
    cls = message_type(msg.type)
    if msg.schema_hash and msg.schema_hash != cls.SCHEMA_HASH:
        try:
            return msg.decode()  # an older version that still fits: fields added since
        except DecodeError as exc:
            raise DecodeError(f"recorded with another version of {msg.type} ({exc})") from None
    return msg.decode()


def _stream(reader, sink: FoxgloveSink, converter: Converter, report: ExportReport, progress):
    keep_raw = not report.only_foxglove
    for msg in reader.messages():
        report.messages += 1
        if keep_raw and msg.playable:
            sink.log_raw(msg.topic, msg.type, msg.schema_hash, msg.data, msg.log_time_ns)
        expected = SOURCES.get(msg.topic)
        if expected is None or msg.type != expected.TYPE:
            if msg.topic not in report.unconverted:
                report.unconverted[msg.topic] = _why_raw(msg, expected, keep_raw)
        else:
            try:
                for out in converter.convert(msg.topic, _decode(msg), msg.log_time_ns):
                    sink.log(out)
            except (DecodeError, KeyError, ValueError) as exc:
                entry = report.bad.setdefault(msg.topic, {"count": 0, "first": str(exc)})
                entry["count"] += 1
        if progress is not None:
            progress(msg)


def _why_raw(msg: LogMessage, expected: type | None, keep_raw: bool) -> str:
    if not msg.playable:
        return f"encoding {msg.encoding!r} is not egoseek's: left out"
    kept = "kept raw" if keep_raw else "left out (--only-foxglove)"
    try:
        message_type(msg.type)
    except KeyError:
        return f"type {msg.type} is unknown to this build: {kept}"
    if expected is not None:
        return f"{msg.type} where {expected.TYPE} was expected: {kept}"
    return f"{msg.type} has no Foxglove view: {kept}"
