"""Recorder node: the graph's topics into a crash-safe MCAP log (``egoseek record`` in a launch file).

Params: ``path`` (empty: run-DATE.mcap), ``topics`` (comma-separated; empty: every topic,
including later ones), ``duration`` (s; 0: until stopped), ``overwrite``, ``flush_interval`` (s:
what a SIGKILL can lose at most).
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """Where the log goes, what it records and for how long."""

    path: str = param("", "the MCAP file to write (empty: run-DATE-TIME.mcap)")
    topics: str = param("", "topics to record, comma-separated (empty: every topic)")
    duration: float = param(0.0, "seconds to record (0: until stopped)")
    overwrite: bool = param(False, "replace an existing file")
    flush_interval: float = param(0.5, "seconds between flushes to disk")


def main() -> None:
    import datetime
    import sys

    from egoseek.logs import LogWriteError, LogWriter, Recorder
    from egoseek.runtime import Node

    node = Node("recorder")
    p = node.params(Params)
    path = p.path or datetime.datetime.now().strftime("run-%Y%m%d-%H%M%S.mcap")
    try:
        writer = LogWriter(path, flush_interval_s=p.flush_interval, overwrite=p.overwrite)
    except LogWriteError as exc:
        node.log.error("%s", exc)
        node.close()
        sys.exit(2)
    names = [t.strip() for t in p.topics.split(",") if t.strip()] or None
    recorder = Recorder(node, writer, names)
    node.log.info("recording %s to %s", ", ".join(names) if names else "all topics", path)
    recorder.run(p.duration or None, lambda r: node.log.info("%s", r.progress()), 10.0)
    node.log.info("stopped: %s", recorder.progress())
    node.close()
    sys.exit(2 if recorder.error else 0)


if __name__ == "__main__":
    main()
