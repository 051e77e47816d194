"""Example graph: publishes an 84x84 float32 ``egoseek/DepthImage`` on ``camera/depth``."""

PARAMS = {"rate": 30.0, "size": 84, "speed": 1.0}
RANGES = {"rate": "(0, inf)", "size": "[1, 4096]", "speed": "[0, inf)"}


def main() -> None:
    import numpy as np

    from egoseek.launch.example import moving_pattern
    from egoseek.messages import DepthImage
    from egoseek.runtime import Node

    node = Node("example_camera")
    p = {name: node.param(name, default) for name, default in PARAMS.items()}
    rate, size, speed = p["rate"], p["size"], p["speed"]
    pub = node.publisher("camera/depth", DepthImage)
    mask = np.zeros((size, size), np.uint8)
    frames = iter(range(10**12))

    def publish() -> None:
        stamp = node.now()
        depth = moving_pattern(stamp, size, speed)
        pub.publish(DepthImage(stamp=stamp, depth=depth, mask=mask, step=next(frames)))

    node.timer(rate, publish)
    node.log.info(
        "publishing %dx%d depth on %s at %g Hz", size, size, node.resolve("camera/depth"), rate
    )
    node.spin()


if __name__ == "__main__":
    main()
