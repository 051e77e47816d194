"""Example graph: ``camera/depth`` -> ``camera/stats`` (Scalar) and ``camera/depth_half``.

Serves ``transformer/set_gain`` (request ``egoseek/Scalar``, the new gain in ``value``; reply
``egoseek/Trigger``).
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """The transformer's starting gain (``transformer/set_gain`` changes it while running)."""

    gain: float = param(1.0, "factor applied to the mean depth published on camera/stats")


def main() -> None:
    from egoseek.launch.example import STATS_LABEL, half_size, scaled_mean
    from egoseek.messages import DepthImage, Scalar, Trigger
    from egoseek.runtime import Node

    node = Node("example_transformer")
    state = {"gain": node.params(Params).gain}  # set_gain changes it
    stats = node.publisher("camera/stats", Scalar)
    half = node.publisher("camera/depth_half", DepthImage)

    def on_depth(msg: DepthImage) -> None:
        value = scaled_mean(msg.depth, state["gain"])
        stats.publish(Scalar(stamp=msg.stamp, value=value, label=STATS_LABEL))
        small = half_size(msg.depth)
        half.publish(
            DepthImage(stamp=msg.stamp, depth=small, mask=half_size(msg.mask), step=msg.step)
        )

    def set_gain(request: Scalar) -> Trigger:
        state["gain"] = request.value
        node.log.info("gain set to %g", request.value)
        return Trigger(success=True, message=f"gain = {request.value:g}")

    node.subscribe("camera/depth", DepthImage, on_depth)
    node.service("transformer/set_gain", Scalar, Trigger, set_gain)
    node.spin()


if __name__ == "__main__":
    main()
