"""Player node: a log's messages into the live graph (``egoseek play`` in a launch file).

Params: ``path`` (the MCAP log), ``topics`` (comma-separated; empty: all), ``rate``, ``loop``,
``start`` (s into the log), ``clock`` (publish ``/clock``), ``delay`` (s to wait for
subscribers). The node exits when the log ends (mark it ``required`` to end the launch too).
"""

PARAMS = {
    "path": "",
    "topics": "",
    "rate": 1.0,
    "loop": False,
    "start": 0.0,
    "clock": False,
    "delay": 1.0,
}
RANGES = {"rate": "(0, inf)", "start": "[0, inf)", "delay": "[0, inf)"}


def main() -> None:
    import sys

    from egoseek.logs import LogError, LogReader, PlayOptions, play, truncation_warning
    from egoseek.runtime import Node

    node = Node("player")
    path, topics, rate, loop, start, clock, delay = (node.param(k, v) for k, v in PARAMS.items())
    try:
        reader = LogReader(path or "(no path parameter given)")
        if reader.truncated:
            node.log.warning("%s", truncation_warning(reader.info()))
        names = [t.strip() for t in topics.split(",") if t.strip()] or None
        options = PlayOptions(rate=rate, loop=loop, topics=names, start_s=start, clock=clock)
        node.log.info("playing %s at rate %g", path, rate)
        stats = play(node, reader, options, delay_s=delay)
    except (LogError, ValueError) as exc:
        node.log.error("%s", exc)
        node.close()
        sys.exit(2)
    node.log.info(
        "played %d msgs in %.2f s; lag %.3f s behind the log's timeline (%d slowdowns)",
        stats.messages, stats.wall_s, stats.lag_s, stats.slowdowns,
    )  # fmt: skip
    node.close()


if __name__ == "__main__":
    main()
