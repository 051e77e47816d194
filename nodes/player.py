"""Player node: a log's messages into the live graph (``egoseek play`` in a launch file).

Params: ``path`` (the MCAP log), ``topics`` (comma-separated; empty: all), ``rate``, ``loop``,
``start`` (s into the log), ``clock`` (publish ``/clock``), ``delay`` (s to wait for
subscribers). The node exits when the log ends (mark it ``required`` to end the launch too).
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """Which log is played, which of its topics, how fast and from where."""

    path: str = param("", "the MCAP log to play")
    topics: str = param("", "topics to play, comma-separated (empty: all)")
    rate: float = param(1.0, "playback speed (2: twice as fast)", "(0, inf)")
    loop: bool = param(False, "start again at the end")
    start: float = param(0.0, "seconds into the log to start at", "[0, inf)")
    clock: bool = param(False, "publish /clock from the log's stamps (for use_sim_time nodes)")
    delay: float = param(
        1.0, "seconds to wait before the first message (subscribers connect)", "[0, inf)"
    )


def main() -> None:
    import sys

    from egoseek.logs import LogError, LogReader, PlayOptions, play, truncation_warning
    from egoseek.runtime import Node

    node = Node("player")
    p = node.params(Params)
    try:
        reader = LogReader(p.path or "(no path parameter given)")
        if reader.truncated:
            node.log.warning("%s", truncation_warning(reader.info()))
        names = [t.strip() for t in p.topics.split(",") if t.strip()] or None
        options = PlayOptions(
            rate=p.rate, loop=p.loop, topics=names, start_s=p.start, clock=p.clock
        )
        node.log.info("playing %s at rate %g", p.path, p.rate)
        stats = play(node, reader, options, delay_s=p.delay)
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
