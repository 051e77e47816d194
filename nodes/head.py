"""Head node: drives the pan-tilt head (simulated or Dynamixel) from ``head/command``.

Subscribes ``head/command`` (HeadCommand); publishes ``head/state`` (HeadState) at 50 Hz for the
simulated head and at the bus loop rate for the Dynamixel head: the same contract for both, so
``head:=dynamixel`` in a launch file swaps one for the other. A bad command (NaN, a negative
speed) is logged and dropped; out-of-limit goals are clamped and flagged in the state. On
SIGINT/SIGTERM the servos hold or go limp as the rig config says (docs/hardware.md).
"""

from dataclasses import dataclass

from egoseek.runtime.node_params import param


@dataclass(frozen=True)
class Params:
    """Which head driver runs, on which port and rig config, and how often it reports."""

    driver: str = param("sim", "the head driver: sim | dynamixel")
    port: str = param("", "serial port (empty: the rig config's)")
    baud: int = param(0, "serial baud rate (0: the rig config's)", "[0, inf)")
    config: str = param("", "rig YAML (empty: the packaged hardware/rig.yaml)")
    rate: float = param(
        0.0,
        "head/state publishing rate in Hz (0: the driver's, 50 sim, loop_hz dynamixel)",
        "[0, inf)",
    )
    on_shutdown: str = param(
        "", "what the servos do on exit: hold | limp (empty: the rig config's)"
    )


def main() -> None:
    import signal

    from egoseek.hardware.head_driver import apply_command
    from egoseek.hardware.heads import make_head
    from egoseek.messages import HeadCommand, HeadState
    from egoseek.runtime import Node

    node = Node("head")
    p = node.params(Params)
    try:
        head, rate = make_head(p.driver, node.now, p.port, p.baud, p.config, p.on_shutdown)
    except (ValueError, RuntimeError) as exc:  # a bad rig config, servos that do not answer
        node.log.error("%s", exc)
        node.close()
        raise SystemExit(2) from None
    try:
        state = node.publisher("head/state", HeadState)
        node.subscribe("head/command", HeadCommand, lambda msg: apply_command(head, msg, node.log))
        node.timer(p.rate or rate, lambda: state.publish(head.read()))
        node.log.info("head ready: driver %s, publishing at %.0f Hz", p.driver, p.rate or rate)
        node.spin()
    finally:
        # a second signal (the launcher's death signal, then its guardian's) must not cut the
        # shutdown short: it takes a few bus transfers
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        head.close()
        node.log.info("head stopped: driver closed")


if __name__ == "__main__":
    main()
