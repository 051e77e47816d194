"""Head node: drives the pan-tilt head (simulated or Dynamixel) from ``head/command``.

Subscribes ``head/command`` (HeadCommand); publishes ``head/state`` (HeadState) at 50 Hz for the
simulated head and at the bus loop rate for the Dynamixel head: the same contract for both, so
``head:=dynamixel`` in a launch file swaps one for the other. A bad command (NaN, a negative
speed) is logged and dropped; out-of-limit goals are clamped and flagged in the state. On
SIGINT/SIGTERM the servos hold or go limp as the rig config says (docs/hardware.md).
"""

PARAMS = {
    "driver": "sim",  # sim | dynamixel
    "port": "",  # serial port; "" = the rig config's
    "baud": 0,  # 0 = the rig config's
    "config": "",  # rig YAML; "" = the packaged hardware/rig.yaml
    "rate": 0.0,  # state publishing rate (Hz); 0 = the driver's (50 sim, loop_hz dynamixel)
    "on_shutdown": "",  # hold | limp; "" = the rig config's
}
RANGES = {"rate": "[0, inf)", "baud": "[0, inf)"}  # 0: the driver's / the rig config's


def main() -> None:
    import signal

    from egoseek.hardware.head_driver import apply_command
    from egoseek.hardware.heads import make_head
    from egoseek.messages import HeadCommand, HeadState
    from egoseek.runtime import Node

    node = Node("head")
    p = {name: node.param(name, default) for name, default in PARAMS.items()}
    try:
        head, rate = make_head(
            p["driver"], node.now, p["port"], p["baud"], p["config"], p["on_shutdown"]
        )
    except (ValueError, RuntimeError) as exc:  # a bad rig config, servos that do not answer
        node.log.error("%s", exc)
        node.close()
        raise SystemExit(2) from None
    try:
        state = node.publisher("head/state", HeadState)
        node.subscribe("head/command", HeadCommand, lambda msg: apply_command(head, msg, node.log))
        node.timer(p["rate"] or rate, lambda: state.publish(head.read()))
        node.log.info(
            "head ready: driver %s, publishing at %.0f Hz", p["driver"], p["rate"] or rate
        )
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
