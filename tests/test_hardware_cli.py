"""The servo verbs: emulator process, scan, calibrate (both modes), reboot, bench, bad input."""

import json
import signal
import subprocess
import sys

import pytest

from egoseek.cli import main
from egoseek.hardware import control_table as ct
from egoseek.hardware.calibration import load_rig, save_rig
from egoseek.hardware.calibration_steps import calibrate_interactive
from egoseek.hardware.emulator import ServoEmulator
from egoseek.hardware.testing import emulated_rig

# a dead emulator or bus thread must fail the test, not just warn
pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")


@pytest.fixture
def emulator():
    with ServoEmulator(ids=(1, 2)) as emu:
        yield emu


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_servo_emulator_process_prints_its_port_and_stops_on_sigterm(capsys):
    proc = subprocess.Popen(
        [sys.executable, "-m", "egoseek.cli", "servo-emulator", "--ids", "3,4", "--json"],
        stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        info = json.loads(proc.stdout.readline())
        assert info["ids"] == [3, 4]
        code, out, _ = run(
            capsys, "servo", "scan", "--port", info["port"], "--baud", "1000000", "--json"
        )
        assert code == 0
        assert [(s["id"], s["name"], s["baud"]) for s in json.loads(out)] == [
            (3, "XM430-W350", 1_000_000),
            (4, "XM430-W350", 1_000_000),
        ]
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0


def emulator_process(*flags: str) -> tuple[subprocess.Popen, dict]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "egoseek.cli", "servo-emulator", "--ids", "1", "--json", *flags],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    return proc, json.loads(proc.stdout.readline())


def stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(10) == 0


@pytest.mark.parametrize("flag", ["--drop-rate", "--corrupt-rate"])
def test_emulator_flags_that_lose_every_reply_leave_a_scan_empty(capsys, flag):
    proc, info = emulator_process(flag, "1")
    try:
        code, out, _ = run(capsys, "servo", "scan", "--port", info["port"], "--baud", "1000000")
        assert code == 1 and "no servos answered" in out
    finally:
        stop(proc)


def test_emulator_error_bit_is_latched_for_the_sdk_to_read(capsys):
    from egoseek.hardware.bus import Bus, open_port

    proc, info = emulator_process("--error-bit", "1:overload", "--delay-ms", "1")
    try:
        bus = Bus(open_port(info["port"], 1_000_000))
        try:
            assert bus.read(1, ct.HARDWARE_ERROR_STATUS) == ct.OVERLOAD
        finally:
            bus.close()
        code, out, _ = run(capsys, "servo", "reboot", "--port", info["port"], "--id", "1")
        assert code == 0 and "rebooted" in out  # what a user does about it
    finally:
        stop(proc)


def test_emulator_unplug_after_makes_the_port_vanish(tmp_path):
    link = tmp_path / "ttyDXL"
    proc, info = emulator_process("--link", str(link), "--unplug-after", "0.2")
    try:
        assert info["port"] == str(link)
        assert "unplugged" in proc.stderr.readline()
        assert not link.exists()
    finally:
        stop(proc)


def test_scan_at_the_wrong_baud_finds_nothing(capsys, emulator):
    code, out, _ = run(capsys, "servo", "scan", "--port", emulator.port, "--baud", "57600")
    assert code == 1 and "no servos answered" in out


def test_calibrate_zero_current_and_limits(capsys, emulator, tmp_path):
    emulator.move_by_hand(1, 2100)
    emulator.move_by_hand(2, 1900)
    config = tmp_path / "rig.yaml"
    save_rig(emulated_rig(emulator), config)
    code, out, err = run(
        capsys, "servo", "calibrate", "--port", emulator.port, "--config", str(config),
        "--zero-current", "--limits", "pan=-1.5:1.25,tilt=-0.5:0.6", "--direction", "tilt=-1",
    )  # fmt: skip
    assert code == 0, err
    rig = load_rig(config)
    assert (rig.joints["pan"].zero, rig.joints["tilt"].zero) == (2100, 1900)
    assert (rig.joints["pan"].min, rig.joints["pan"].max) == (-1.5, 1.25)
    assert rig.joints["tilt"].direction == -1
    assert rig.port == emulator.port


def test_interactive_calibration_finds_zero_direction_and_limits(emulator):
    rig = emulated_rig(emulator)
    # the user's hands: level first, then pan left/right, tilt up/down (this tilt servo is mounted
    # upside down: looking up decreases its ticks)
    moves = iter([(1, 2000, 2, 2200), (1, 2900, 2, 2200), (1, 1200, 2, 2200),
                  (1, 2000, 2, 1800), (1, 2000, 2, 2600)])  # fmt: skip

    def answer(prompt: str) -> str:
        pan_id, pan, tilt_id, tilt = next(moves)
        emulator.move_by_hand(pan_id, pan)
        emulator.move_by_hand(tilt_id, tilt)
        return ""

    calibrate_interactive(rig, input_fn=answer, print_fn=lambda *a: None)
    pan, tilt = rig.joints["pan"], rig.joints["tilt"]
    assert (pan.zero, pan.direction, tilt.zero, tilt.direction) == (2000, 1, 2200, -1)
    assert pan.max == pytest.approx(900 * ct.RAD_PER_TICK - 0.02, abs=1e-3)
    assert pan.min == pytest.approx(-800 * ct.RAD_PER_TICK + 0.02, abs=1e-3)
    assert tilt.max == pytest.approx(400 * ct.RAD_PER_TICK - 0.02, abs=1e-3)
    assert emulator.read_field(1, ct.TORQUE_ENABLE) == 0
    save_rig(rig.validate(), "/dev/null")


def test_reboot_clears_a_hardware_error(capsys, emulator):
    emulator.raise_hardware_error(2, ct.OVERLOAD)
    code, out, _ = run(capsys, "servo", "reboot", "--port", emulator.port, "--id", "2")
    assert code == 0 and "rebooted" in out
    assert emulator.read_field(2, ct.HARDWARE_ERROR_STATUS) == 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["servo", "scan", "--port", "/dev/nonexistent-adapter", "--baud", "1000000"],
            "cannot open",
        ),
        (["servo-emulator", "--ids", "1,x"], "--ids"),
        (["servo-emulator", "--link", "/etc/hostname"], "not a symlink"),
        (["servo-emulator", "--model", "ax-12a"], "unknown servo model"),
        (["servo-emulator", "--drop-rate", "1.5"], "--drop-rate 1.5: give a probability in [0, 1]"),
        (["servo-emulator", "--corrupt-rate", "nan"], "--corrupt-rate nan: give a probability"),
        (["servo-emulator", "--delay-ms", "-3"], "--delay-ms -3.0: give a finite number >= 0"),
        (["servo-emulator", "--error-bit", "7:overload"], "write ID:BIT with ID one of [1, 2]"),
        (["servo-emulator", "--error-bit", "1:hot"], "BIT one of overload, overheating"),
        (
            ["servo", "calibrate", "--port", "P", "--config", "c.yaml", "--limits", "pan=1"],
            "MIN:MAX",
        ),
        (
            ["servo", "calibrate", "--port", "P", "--config", "c.yaml", "--limits", "yaw=0:1"],
            "pan=...,tilt=...",
        ),
        (["servo", "calibrate", "--port", "P", "--config", "c.yaml"], "needs a terminal"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, argv, message):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert message in err and err.count("\n") == 1 and "Traceback" not in err


def test_bench_servo_json_against_its_own_emulator(capsys):
    code, out, err = run(capsys, "bench", "servo", "--seconds", "0.3", "--json")
    assert code == 0, err
    result = json.loads(out)
    for key in ("loop_hz", "command_to_state_ms_p50", "errors", "baseline", "at_target"):
        assert key in result
    assert result["emulated"] and result["loop_hz"] > 0 and result["baseline"]["loop_hz"] > 0


def test_set_gives_a_factory_servo_its_rig_id_and_baud(capsys):
    with ServoEmulator(ids=(1,), baud=57_600) as emulator:
        code, out, err = run(
            capsys, "servo", "set", "--port", emulator.port, "--id", "1", "--new-id", "2",
            "--new-baud", "1000000",
        )  # fmt: skip
        assert code == 0, err
        code, out, _ = run(
            capsys, "servo", "scan", "--port", emulator.port, "--baud", "1000000", "--json"
        )
        assert [(s["id"], s["baud"]) for s in json.loads(out)] == [(2, 1_000_000)]
