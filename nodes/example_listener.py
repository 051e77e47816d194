"""Example graph: counts ``camera/depth`` frames and logs one line per ``period`` seconds."""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """How often the listener reports what it received."""

    period: float = param(1.0, "seconds between report lines", "(0, inf)")


def main() -> None:
    from egoseek.messages import DepthImage, Scalar
    from egoseek.runtime import Node

    node = Node("example_listener")
    seen = {"frames": 0, "stat": float("nan"), "shape": None}

    def on_depth(msg: DepthImage) -> None:
        seen["frames"] += 1
        seen["shape"] = msg.depth.shape

    def on_stats(msg: Scalar) -> None:
        seen["stat"] = msg.value

    def report() -> None:
        node.log.info("received %d depth frames %s, last %s %.3f",
                      seen["frames"], seen["shape"], "camera/stats", seen["stat"])  # fmt: skip

    node.subscribe("camera/depth", DepthImage, on_depth)
    node.subscribe("camera/stats", Scalar, on_stats)
    node.timer(1.0 / node.params(Params).period, report)
    node.spin()


if __name__ == "__main__":
    main()
