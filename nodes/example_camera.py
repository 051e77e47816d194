"""Example graph: publishes an 84x84 float32 ``egoseek/DepthImage`` on ``camera/depth``."""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """The example camera's frame rate, image size and pattern speed."""

    rate: float = param(30.0, "frames per second", "(0, inf)")
    size: int = param(84, "image side (pixels)", "[1, 4096]")
    speed: float = param(
        1.0, "how fast the pattern drifts (radians of phase per second)", "[0, inf)"
    )


def main() -> None:
    import numpy as np

    from egoseek.launch.example import moving_pattern
    from egoseek.messages import DepthImage
    from egoseek.runtime import Node

    node = Node("example_camera")
    p = node.params(Params)
    pub = node.publisher("camera/depth", DepthImage)
    mask = np.zeros((p.size, p.size), np.uint8)
    frames = iter(range(10**12))

    def publish() -> None:
        stamp = node.now()
        depth = moving_pattern(stamp, p.size, p.speed)
        pub.publish(DepthImage(stamp=stamp, depth=depth, mask=mask, step=next(frames)))

    node.timer(p.rate, publish)
    node.log.info(
        "publishing %dx%d depth on %s at %g Hz",
        p.size,
        p.size,
        node.resolve("camera/depth"),
        p.rate,
    )
    node.spin()


if __name__ == "__main__":
    main()
