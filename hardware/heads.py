"""The head drivers by name ("sim", "dynamixel"): the registry that imports the implementations.

It sits apart from ``head_driver`` (the protocol and the command checks both drivers use), so the
drivers import that module and nothing imports back in a circle (docs/architecture.md).
"""

from __future__ import annotations

from .head_driver import HeadDriver


def make_head(
    driver: str,
    clock=None,
    port: str = "",
    baud: int = 0,
    config: str = "",
    on_shutdown: str = "",
) -> tuple[HeadDriver, float]:
    """Build the head named by ``driver`` ("sim" or "dynamixel"); returns ``(driver, rate)``,
    the rate (Hz) at which its state is worth publishing: 50 for sim, the bus loop for dynamixel.

    Both take their limits, speed and acceleration from the rig YAML ``config`` (default: the
    packaged hardware/rig.yaml); ``port``, ``baud``, ``on_shutdown`` override it when given.
    """
    from .calibration import load_rig

    if driver == "sim":
        from .sim_head import SimHead, SimHeadConfig

        sim_config = SimHeadConfig.from_rig(load_rig(config or None))
        return SimHead(sim_config, clock=clock) if clock else SimHead(sim_config), 50.0
    if driver == "dynamixel":
        from .dynamixel_head import DynamixelHead

        rig = load_rig(config or None, port=port, baud=baud or None, on_shutdown=on_shutdown)
        return DynamixelHead(rig), rig.loop_hz
    raise ValueError(f"driver {driver!r} is unknown; use 'sim' or 'dynamixel'")
