"""Foxglove bridge node: the running graph on a Foxglove WebSocket server (foxglove-sdk).

Subscribes ``camera/depth``, ``body/pose``, ``head/state``, ``character/pose``, ``plan``,
``episode/status`` and ``rosout`` through the Node API and serves their Foxglove conversions
(docs/foxglove.md) on ``ws://host:port``; binds 127.0.0.1 unless ``host`` says otherwise. A slow
or absent viewer never slows the graph: only the newest message of a topic waits to be sent
(the ones it replaces are dropped and counted), at most ``rate`` times a second, and the node
runs at ``nice`` (lower priority than the graph). It logs its counts every ``stats_period`` s.
A port in use ends it at start-up with one line (exit 2). The logic is in
:mod:`egoseek.foxglove.live`. Standalone, against a running graph::

    EGOSEEK_HUB=DIR python -m egoseek.nodes.foxglove_bridge --port 8766
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """Where the bridge serves, how often and how much it queues, and its priority."""

    host: str = param("127.0.0.1", "the address to bind; 0.0.0.0 serves every interface")
    port: int = param(8765, "the WebSocket port (0: any free one)", "[0, 65535]")
    rate: float = param(
        30.0, "sends per second at most (the newest message of each topic)", "(0, inf)"
    )
    backlog: int = param(
        256, "messages queued per client before its oldest are dropped", "[1, inf)"
    )
    nice: int = param(10, "added to the process's niceness (0: leave it)", "[0, 19]")
    stats_period: float = param(
        10.0, "seconds between count lines (0: only at the end)", "[0, inf)"
    )


def main(argv: list[str] | None = None) -> None:
    import argparse
    import dataclasses
    import os

    from egoseek.foxglove.live import ServeError, run_bridge
    from egoseek.runtime import Node

    parser = argparse.ArgumentParser(
        prog="python -m egoseek.nodes.foxglove_bridge",
        description="Serve the graph at EGOSEEK_HUB to Foxglove (overrides the launch params).",
    )
    parser.add_argument("--port", type=int, help=f"default {Params.port}")
    parser.add_argument("--host", help=f"default {Params.host}")
    args = parser.parse_args(argv)
    node = Node("foxglove")
    p = node.params(Params)
    p = dataclasses.replace(p, port=p.port if args.port is None else args.port,
                            host=p.host if args.host is None else args.host)  # fmt: skip
    if p.nice:
        os.nice(p.nice)
    try:
        run_bridge(node, p.host, p.port, p.rate, p.backlog, p.stats_period)
    except ServeError as exc:
        node.log.error("%s (foxglove_port:=PORT when launching, --port PORT here)", exc)
        node.close()
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
