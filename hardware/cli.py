"""``egoseek servo-emulator``, ``egoseek servo scan|calibrate|reboot`` and ``egoseek bench servo``."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from pathlib import Path

RAW = argparse.RawDescriptionHelpFormatter
CLI_MARGIN_MS = (
    50.0  # one-off commands: wait generously for replies (adapters without the udev rule)
)


class CliError(Exception):
    """One line for stderr; exit code 2."""


def _guard(func):
    def run(args) -> int:
        from .bus import BusError
        from .calibration import ConfigError

        try:
            return func(args)
        except (CliError, BusError, ConfigError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2

    return run


def register(commands, bench) -> None:
    """Add the servo verbs and the ``bench servo`` target."""
    p = commands.add_parser(
        "servo-emulator",
        help="emulated Dynamixel servos on a pseudo-terminal (Protocol 2.0, XM430-W350)",
        description="Start emulated servos on a pty, print its path, serve until Ctrl-C.",
        epilog="examples:\n  egoseek servo-emulator --ids 1,2 --model xm430-w350\n"
        "  PORT=$(egoseek servo-emulator --json | head -1 | jq -r .port)  # (keep it running)\n"
        "  egoseek servo-emulator --link /tmp/ttyDXL   # a stable path to the pty\n",
        formatter_class=RAW,
    )
    p.add_argument("--ids", default="1,2", help="servo IDs, comma separated (default 1,2)")
    p.add_argument("--model", default="xm430-w350", help="servo model (default xm430-w350)")
    p.add_argument("--baud", type=int, default=1_000_000, help="the servos' baud (default 1000000)")
    p.add_argument("--link", help="also make this path a symlink to the pty")
    p.add_argument("--no-wire-time", action="store_true", help="deliver bytes instantly")
    p.add_argument("--json", action="store_true", help="print {port, ids, model, baud} as JSON")
    faults = p.add_argument_group("faults (rehearse failures)")
    faults.add_argument("--drop-rate", type=float, default=0.0, metavar="P",
                        help="swallow each reply with probability P (0-1)")  # fmt: skip
    faults.add_argument("--corrupt-rate", type=float, default=0.0, metavar="P",
                        help="send each reply with a bad CRC with probability P (0-1)")  # fmt: skip
    faults.add_argument("--delay-ms", type=float, default=0.0, metavar="MS",
                        help="extra delay before every reply")  # fmt: skip
    faults.add_argument("--error-bit", action="append", default=[], metavar="ID:BIT",
                        help=f"latch a hardware error at start ({'|'.join(ERROR_BITS)}); repeatable")  # fmt: skip
    faults.add_argument("--unplug-after", type=float, metavar="S",
                        help="the port vanishes after S seconds (as a pulled USB cable)")  # fmt: skip
    faults.add_argument("--seed", type=int, default=0, help="of the drop and corrupt draws")
    p.set_defaults(func=_guard(emulator_command))

    servo = commands.add_parser("servo", help="find, calibrate and reboot Dynamixel servos")
    verbs = servo.add_subparsers(dest="verb", metavar="VERB", required=True)
    p = verbs.add_parser(
        "scan",
        help="find the servos on a port: IDs, models, baud",
        description="Broadcast-ping at each baud rate (about 1 s each) and list what answers.",
        epilog="examples:\n  egoseek servo scan --port /dev/ttyUSB0\n"
        "  egoseek servo scan --port /dev/ttyUSB0 --baud 57600 --baud 1000000 --json\n",
        formatter_class=RAW,
    )
    p.add_argument("--port", required=True, help="serial port, e.g. /dev/ttyUSB0")
    p.add_argument(
        "--baud", type=int, action="append", help="baud to try (repeatable; default: all but 9600)"
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_guard(scan_command))

    p = verbs.add_parser(
        "calibrate",
        help="zero offsets and limits, written to a rig config",
        description=(
            "Write zero offsets and limits to a rig YAML. Non-interactive: --zero-current takes "
            "the present positions as 0 rad, --limits sets the limits. Interactive (the default "
            "when neither is given): torque goes off and you move the head by hand."
        ),
        epilog="examples:\n  egoseek servo calibrate --port /dev/ttyUSB0 --config my-rig.yaml\n"
        "  egoseek servo calibrate --port $PORT --config rig.yaml --zero-current "
        "--limits pan=-2.0:2.0,tilt=-0.6:0.7\n",
        formatter_class=RAW,
    )
    p.add_argument("--port", required=True)
    p.add_argument("--config", required=True, help="rig YAML to update (created from the default)")
    p.add_argument("--baud", type=int, help="default: the config's")
    p.add_argument("--zero-current", action="store_true", help="present positions become 0 rad")
    p.add_argument("--limits", help="pan=MIN:MAX,tilt=MIN:MAX in radians")
    p.add_argument("--direction", help="pan=1,tilt=-1 (+ pan turns left, + tilt looks up)")
    p.add_argument("--json", action="store_true", help="print the new joints as JSON")
    p.set_defaults(func=_guard(calibrate_command))

    p = verbs.add_parser(
        "reboot",
        help="reboot a servo (clears a latched hardware error: the blinking LED)",
        epilog="examples:\n  egoseek servo reboot --port /dev/ttyUSB0 --id 2\n",
        formatter_class=RAW,
    )
    p.add_argument("--port", required=True)
    p.add_argument("--id", type=int, required=True)
    p.add_argument("--baud", type=int, default=1_000_000)
    p.set_defaults(func=_guard(reboot_command))

    p = verbs.add_parser(
        "set",
        help="change a servo's ID or baud rate (EEPROM; torque goes off)",
        description="Give a new servo its rig ID and baud. Connect one servo at a time when "
        "several share an ID (factory: ID 1, 57600 baud).",
        epilog="examples:\n  egoseek servo set --port /dev/ttyUSB0 --baud 57600 --id 1 --new-id 2 "
        "--new-baud 1000000\n",
        formatter_class=RAW,
    )
    p.add_argument("--port", required=True)
    p.add_argument("--id", type=int, required=True, help="the servo's present ID")
    p.add_argument("--baud", type=int, default=57_600, help="its present baud (default 57600)")
    p.add_argument("--new-id", type=int, help="ID to give it (0..252)")
    p.add_argument("--new-baud", type=int, help="baud to give it, e.g. 1000000")
    p.set_defaults(func=_guard(set_command))

    p = bench.add_parser(
        "servo",
        help="bus loop rate and command-to-state latency vs the SDK's plain loop",
        description=(
            "Measure the Dynamixel head's bus loop (unthrottled, and at the rig's loop_hz) and "
            "dynamixel-sdk's plain per-servo read/write loop on the same port, same run. "
            "With no --port, an emulator is started as a child process."
        ),
        epilog="examples:\n  egoseek bench servo --json\n"
        "  egoseek bench servo --port /dev/ttyUSB0 --config my-rig.yaml --seconds 5\n",
        formatter_class=RAW,
    )
    p.add_argument("--port", help="serial port (default: start an emulator)")
    p.add_argument("--config", help="rig YAML (default: the packaged one)")
    p.add_argument("--baud", type=int)
    p.add_argument("--seconds", type=float, default=2.0, help="per run (three runs)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_guard(bench_command))


# Hardware Error Status bits (control_table.OVERLOAD, OVERHEATING, INPUT_VOLTAGE)
ERROR_BITS = {"overload": 1 << 5, "overheating": 1 << 2, "input_voltage": 1 << 0}


def _fault_settings(args, ids: list[int]) -> dict:
    """The fault flags checked: each bad one is a CliError naming the flag and its range."""
    for flag in ("drop_rate", "corrupt_rate"):
        value = getattr(args, flag)
        if not 0.0 <= value <= 1.0:  # also refuses nan
            raise CliError(f"--{flag.replace('_', '-')} {value}: give a probability in [0, 1]")
    for flag in ("delay_ms", "unplug_after"):
        value = getattr(args, flag)
        if value is not None and not 0.0 <= value < float("inf"):
            raise CliError(f"--{flag.replace('_', '-')} {value}: give a finite number >= 0")
    errors = [_parse_error_bit(text, ids) for text in args.error_bit]
    return {"errors": errors, "unplug_after": args.unplug_after}


def _parse_error_bit(text: str, ids: list[int]) -> tuple[int, int]:
    servo, _, name = text.partition(":")
    if (
        not servo.strip().isdigit()
        or int(servo) not in ids
        or name.strip().lower() not in ERROR_BITS
    ):
        raise CliError(
            f"--error-bit {text!r}: write ID:BIT with ID one of {ids} and BIT one of "
            f"{', '.join(ERROR_BITS)} (e.g. --error-bit {ids[0]}:overload)"
        )
    return int(servo), ERROR_BITS[name.strip().lower()]


def _inject_faults(emulator, args, settings: dict) -> None:
    faults = emulator.faults
    faults.drop_rate, faults.corrupt_rate = args.drop_rate, args.corrupt_rate
    faults.delay_s = args.delay_ms / 1000.0
    faults.rng.seed(args.seed)
    for servo_id, bits in settings["errors"]:
        emulator.raise_hardware_error(servo_id, bits)


def _parse_ids(text: str) -> list[int]:
    try:
        ids = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise CliError(f"--ids {text!r}: use comma-separated integers such as 1,2") from None
    if not ids or any(not 0 <= i <= 252 for i in ids) or len(set(ids)) != len(ids):
        raise CliError(f"--ids {text!r}: need distinct IDs between 0 and 252")
    return ids


def emulator_command(args) -> int:
    from .emulator import ServoEmulator

    ids = _parse_ids(args.ids)
    settings = _fault_settings(args, ids)
    try:
        emulator = ServoEmulator(ids, args.model, args.baud, args.link, not args.no_wire_time)
        _inject_faults(emulator, args, settings)
        emulator.start()
    except ValueError as exc:
        raise CliError(str(exc)) from None
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    unplug_at = None if args.unplug_after is None else time.monotonic() + args.unplug_after
    try:
        info = {"port": emulator.port, "ids": ids, "model": args.model, "baud": args.baud}
        if args.json:
            print(json.dumps(info), flush=True)
        else:
            print(
                f"{len(ids)} x {args.model} (ids {args.ids}, {args.baud} baud) on {emulator.port}"
            )
            print(f"  egoseek servo scan --port {emulator.port} --baud {args.baud}", flush=True)
            print("Ctrl-C to stop.", file=sys.stderr, flush=True)
        while not stop.wait(0.05 if unplug_at else 0.5):
            if unplug_at is not None and time.monotonic() >= unplug_at:
                emulator.unplug()
                print(f"unplugged {info['port']} (--unplug-after)", file=sys.stderr, flush=True)
                unplug_at = None
    except KeyboardInterrupt:
        pass
    finally:
        emulator.stop()
    return 0


def scan_command(args) -> int:
    from tqdm import tqdm

    from . import control_table as ct
    from .bus import Bus, open_port

    bauds = args.baud or [b for b in ct.BAUD_RATES.values() if b != 9600]
    found = []
    for baud in tqdm(bauds, desc="scanning", unit="baud", file=sys.stderr, disable=len(bauds) < 2):
        bus = Bus(open_port(args.port, baud, margin_ms=CLI_MARGIN_MS))
        try:
            for servo_id, (model, firmware) in sorted(bus.scan().items()):
                name = ct.MODEL_NAMES.get(model, "unknown")
                found.append(
                    {
                        "id": servo_id,
                        "model": model,
                        "name": name,
                        "firmware": firmware,
                        "baud": baud,
                    }
                )
        finally:
            bus.close()
    if args.json:
        print(json.dumps(found))
    elif not found:
        print(f"no servos answered on {args.port} at {', '.join(map(str, bauds))} baud")
    else:
        print(f"{'id':>3}  {'model':<12} {'number':>6}  {'fw':>3}  baud")
        for s in found:
            print(f"{s['id']:>3}  {s['name']:<12} {s['model']:>6}  {s['firmware']:>3}  {s['baud']}")
    return 0 if found else 1


def _pairs(text: str | None, flag: str) -> dict[str, str]:
    if not text:
        return {}
    pairs = {}
    for part in text.split(","):
        name, sep, value = part.partition("=")
        if not sep or name.strip() not in ("pan", "tilt"):
            raise CliError(f"{flag} {text!r}: use pan=...,tilt=...")
        pairs[name.strip()] = value.strip()
    return pairs


def calibrate_command(args) -> int:
    from .calibration import DEFAULT_RIG, load_rig, save_rig
    from .calibration_steps import calibrate_interactive, read_positions

    config_path = Path(args.config)
    rig = load_rig(
        config_path if config_path.exists() else DEFAULT_RIG, port=args.port, baud=args.baud
    )
    for name, value in _pairs(args.direction, "--direction").items():
        if value not in ("1", "-1"):
            raise CliError(f"--direction {name}={value}: use 1 or -1")
        rig.joints[name].direction = int(value)
    limits = {}
    for name, value in _pairs(args.limits, "--limits").items():
        try:
            low, high = (float(v) for v in value.split(":"))
        except ValueError:
            raise CliError(
                f"--limits {name}={value}: use MIN:MAX in radians, e.g. -0.8:0.8"
            ) from None
        limits[name] = (low, high)
    if args.zero_current or limits:
        if args.zero_current:
            for name, ticks in read_positions(rig).items():
                rig.joints[name].zero = ticks
        for name, (low, high) in limits.items():
            rig.joints[name].min, rig.joints[name].max = low, high
    elif not sys.stdin.isatty():
        raise CliError(
            "interactive calibration needs a terminal; without one use --zero-current and "
            "--limits pan=MIN:MAX,tilt=MIN:MAX"
        )
    else:
        calibrate_interactive(rig, input_fn=input, print_fn=print)
    save_rig(rig.validate(), config_path)
    joints = {name: vars(j) for name, j in rig.joints.items()}
    if args.json:
        print(json.dumps(joints))
    else:
        for name, j in joints.items():
            print(
                f"{name}: id {j['id']} zero {j['zero']} direction {j['direction']:+d} limits [{j['min']:.3f}, {j['max']:.3f}] rad"
            )
        print(f"written to {config_path}")
    return 0


def reboot_command(args) -> int:
    from .bus import Bus, open_port

    bus = Bus(open_port(args.port, args.baud, margin_ms=CLI_MARGIN_MS))
    try:
        bus.reboot(args.id)
    finally:
        bus.close()
    print(f"servo {args.id} rebooted (torque is off until a driver enables it)")
    return 0


def set_command(args) -> int:
    from . import control_table as ct
    from .bus import Bus, BusError, open_port

    index = {rate: i for i, rate in ct.BAUD_RATES.items()}
    if args.new_id is None and args.new_baud is None:
        raise CliError("nothing to change: give --new-id and/or --new-baud")
    if args.new_id is not None and not 0 <= args.new_id <= 252:
        raise CliError(f"--new-id {args.new_id}: use 0..252")
    if args.new_baud is not None and args.new_baud not in index:
        raise CliError(f"--new-baud {args.new_baud}: use one of {sorted(index)}")
    bus = Bus(open_port(args.port, args.baud, margin_ms=CLI_MARGIN_MS))
    servo_id = args.id if args.new_id is None else args.new_id
    try:
        bus.ping(args.id)
        bus.write(args.id, ct.TORQUE_ENABLE, 0)  # EEPROM is writable only with torque off
        if servo_id != args.id:
            try:
                bus.write(args.id, ct.ID, servo_id)
            except BusError:  # the reply was lost, or the write was: ask under the new ID
                bus.ping(servo_id)
        if args.new_baud is not None and args.new_baud != args.baud:
            try:
                bus.write(servo_id, ct.BAUD_RATE, index[args.new_baud])
            except BusError:  # it may already listen at the new baud: ask there
                bus.close()
                bus = Bus(open_port(args.port, args.new_baud, margin_ms=CLI_MARGIN_MS))
                bus.ping(servo_id)
    finally:
        bus.close()
    print(f"servo now id {servo_id} at {args.new_baud or args.baud} baud")
    return 0


def bench_command(args) -> int:
    from tqdm import tqdm

    from .bench import run_bench, start_emulator_process
    from .calibration import load_rig

    emulator = None
    port = args.port
    margin = None
    if not port:
        emulator, port = start_emulator_process(baud=args.baud or 1_000_000)
        margin = 20.0  # the emulator process may wait for a core; a servo never does
    try:
        rig = load_rig(args.config, port=port, baud=args.baud, timeout_margin_ms=margin)
        with tqdm(total=3, desc="bench servo", unit="run", file=sys.stderr) as bar:
            result = run_bench(rig, seconds=args.seconds, progress=bar)
    finally:
        if emulator is not None:
            emulator.send_signal(signal.SIGTERM)
            emulator.wait(5)
    result["emulated"] = emulator is not None
    if args.json:
        print(json.dumps(result))
        return 0
    base = result["baseline"]
    print(f"{'loop':<40} {'loop Hz':>8} {'cmd->state p50 ms':>18} {'errors':>6} {'CPU %':>6}")
    rows = [
        ("ours, unthrottled", result),
        (f"ours, at loop_hz {result['target_hz']:.0f}", result["at_target"]),
        (base["name"], base),
    ]
    for label, r in rows:
        print(
            f"{label:<40} {r['loop_hz']:>8.1f} {r['command_to_state_ms_p50']:>18.2f} {r['errors']:>6} {r['cpu_percent']:>6.1f}"
        )
    return 0
