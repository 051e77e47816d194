"""The servo emulator, driven by the real dynamixel-sdk client over a pseudo-terminal."""

import dynamixel_sdk as sdk
import pytest

from egoseek.hardware import control_table as ct
from egoseek.hardware import protocol as proto
from egoseek.hardware.bus import Bus, BusError, open_port
from egoseek.hardware.emulator import ServoEmulator
from egoseek.hardware.testing import TEST_MARGIN_MS, wait_until

# a dead emulator or bus thread must fail the test, not just warn
pytestmark = pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")


@pytest.fixture
def emulator():
    with ServoEmulator(ids=(1, 2)) as emu:
        yield emu


@pytest.fixture
def bus(emulator):
    bus = Bus(open_port(emulator.port, 1_000_000, margin_ms=TEST_MARGIN_MS))
    yield bus
    bus.close()


def test_ping_answers_with_the_model_and_absent_ids_time_out(bus, emulator):
    assert bus.ping(1) == ct.MODEL_XM430_W350
    emulator.faults.drop_replies = 1
    assert bus.ping(2) == ct.MODEL_XM430_W350  # a lost reply is retried
    bus.retries = 0
    with pytest.raises(BusError) as info:
        bus.ping(3)
    assert info.value.timed_out


def test_broadcast_scan_lists_every_servo(bus):
    assert bus.scan() == {1: (1020, 46), 2: (1020, 46)}


def test_read_write_and_read_only_fields(bus):
    bus.write(1, ct.PROFILE_VELOCITY, 123)
    assert bus.read(1, ct.PROFILE_VELOCITY) == 123
    assert bus.read(2, ct.PROFILE_VELOCITY) == 0
    with pytest.raises(BusError, match="refused"):
        bus.write(1, ct.PRESENT_POSITION, 5)


def test_eeprom_is_refused_with_torque_on(bus, emulator):
    bus.write(1, ct.RETURN_DELAY_TIME, 0)  # torque off: fine
    bus.write(1, ct.TORQUE_ENABLE, 1)
    with pytest.raises(BusError, match="refused") as info:
        bus.write(1, ct.MAX_POSITION_LIMIT, 3000)
    assert info.value.error == proto.ACCESS_ERROR
    assert emulator.read_field(1, ct.MAX_POSITION_LIMIT) == 4095
    assert emulator.read_field(1, ct.RETURN_DELAY_TIME) == 0


def test_goal_outside_position_limits_and_speed_above_velocity_limit_are_refused(bus):
    bus.write(1, ct.MAX_POSITION_LIMIT, 3000)
    bus.write(1, ct.TORQUE_ENABLE, 1)
    with pytest.raises(BusError) as info:
        bus.write(1, ct.GOAL_POSITION, 3500)
    assert info.value.error == proto.DATA_LIMIT_ERROR
    with pytest.raises(BusError) as info:
        bus.write(1, ct.PROFILE_VELOCITY, 201)  # Velocity Limit is 200
    assert info.value.error == proto.DATA_LIMIT_ERROR


def test_sync_write_moves_both_servos_along_the_profile(bus, emulator):
    for servo_id in (1, 2):
        bus.write(servo_id, ct.PROFILE_ACCELERATION, 50)
        bus.write(servo_id, ct.TORQUE_ENABLE, 1)
    writer = sdk.GroupSyncWrite(bus.port, bus.packets, *ct.COMMAND_BLOCK)
    for servo_id, goal in ((1, 2600), (2, 1500)):
        writer.addParam(servo_id, list((200).to_bytes(4, "little") + goal.to_bytes(4, "little")))
    bus.sync_write(writer)
    reader = sdk.GroupSyncRead(bus.port, bus.packets, *ct.STATE_BLOCK)
    reader.addParam(1)
    reader.addParam(2)

    def present():
        replies = bus.sync_read(reader, [1, 2], ct.STATE_BLOCK[1])
        return {
            i: int.from_bytes(data[6:10], "little", signed=True) for i, (data, _) in replies.items()
        }

    assert bus.read(1, ct.MOVING) == 1
    midway = present()
    assert 2048 <= midway[1] < 2600 and 1500 < midway[2] <= 2048
    assert wait_until(lambda: present() == {1: 2600, 2: 1500}, timeout=5.0)
    # the present position rounds to the goal a moment before the last sliver of motion ends:
    # like a real servo it reports moving until its velocity is zero
    assert wait_until(lambda: bus.read(1, ct.MOVING) == 0, timeout=1.0)
    assert bus.read(1, ct.PRESENT_VELOCITY) == 0
    assert present() == {1: 2600, 2: 1500}


def test_profile_speed_is_respected(emulator):
    servo = emulator.servo(1)
    servo.write(ct.TORQUE_ENABLE.address, b"\x01", now=0.0)
    servo.write(ct.PROFILE_VELOCITY.address, (100).to_bytes(4, "little"), now=0.0)
    servo.write(ct.GOAL_POSITION.address, (4000).to_bytes(4, "little"), now=0.0)
    servo.advance(1.0)
    ticks_per_s = 100 * ct.VELOCITY_UNIT_RPM * 4096 / 60  # unlimited acceleration: no ramp
    assert servo.get(ct.PRESENT_POSITION) == pytest.approx(2048 + ticks_per_s, abs=2)
    assert servo.get(ct.PRESENT_VELOCITY) == 100


def test_hardware_error_sets_the_alert_bit_drops_torque_and_reboot_clears_it(bus, emulator):
    bus.write(2, ct.TORQUE_ENABLE, 1)
    emulator.raise_hardware_error(2, ct.OVERLOAD)
    value, result, error = bus.packets.read1ByteTxRx(bus.port, 2, ct.HARDWARE_ERROR_STATUS.address)
    assert (value, result, error & proto.ALERT) == (ct.OVERLOAD, sdk.COMM_SUCCESS, proto.ALERT)
    assert ct.decode_hardware_error(value) == ["overload"]
    assert bus.read(2, ct.TORQUE_ENABLE) == 0
    with pytest.raises(BusError):
        bus.write(2, ct.TORQUE_ENABLE, 1)  # shut down until rebooted
    bus.reboot(2)
    assert bus.read(2, ct.HARDWARE_ERROR_STATUS) == 0
    bus.write(2, ct.TORQUE_ENABLE, 1)


def test_bus_watchdog_stops_a_servo_the_bus_forgot(bus, emulator):
    bus.write(1, ct.PROFILE_VELOCITY, 20)  # slow: still moving when the watchdog fires
    bus.write(1, ct.TORQUE_ENABLE, 1)
    bus.write(1, ct.BUS_WATCHDOG, 5)  # 100 ms
    bus.write(1, ct.GOAL_POSITION, 4000)
    assert wait_until(lambda: emulator.read_field(1, ct.BUS_WATCHDOG) == 255, timeout=2.0)
    stopped = emulator.read_field(1, ct.PRESENT_POSITION)
    assert 2048 < stopped < 4000
    assert emulator.read_field(1, ct.GOAL_POSITION) == stopped
    with pytest.raises(BusError):
        bus.write(1, ct.GOAL_POSITION, 4000)  # goals are locked until the watchdog is cleared
    bus.write(1, ct.BUS_WATCHDOG, 0)
    bus.write(1, ct.GOAL_POSITION, 4000)


def test_faults_dropped_and_corrupt_replies(bus, emulator):
    bus.retries = 0
    emulator.faults.drop_replies = 1
    with pytest.raises(BusError) as info:
        bus.ping(1)
    assert info.value.timed_out
    emulator.faults.corrupt_replies = 1
    with pytest.raises(BusError) as info:
        bus.ping(1)
    assert info.value.result == sdk.COMM_RX_CORRUPT
    assert bus.ping(1) == ct.MODEL_XM430_W350


def test_unplug_makes_the_port_vanish_and_replug_brings_it_back(tmp_path):
    link = tmp_path / "ttyDXL"
    with ServoEmulator(ids=(1,), link=link) as emu:
        bus = Bus(open_port(str(link), 1_000_000, margin_ms=TEST_MARGIN_MS))
        assert bus.ping(1) == ct.MODEL_XM430_W350
        emu.unplug()
        assert not link.exists()
        with pytest.raises(BusError):
            bus.ping(1)
        bus.close()
        emu.replug()
        bus = Bus(open_port(str(link), 1_000_000, margin_ms=TEST_MARGIN_MS))
        assert bus.ping(1) == ct.MODEL_XM430_W350
        bus.close()


def test_a_reply_later_than_the_timeout_is_a_timeout(emulator):
    bus = Bus(open_port(emulator.port, 1_000_000, margin_ms=TEST_MARGIN_MS), retries=0)
    try:
        emulator.faults.delay_s = 0.002
        assert bus.ping(1) == ct.MODEL_XM430_W350  # late, but within the timeout
        emulator.faults.delay_s = 0.5
        with pytest.raises(BusError) as info:
            bus.ping(1)
        assert info.value.timed_out
    finally:
        emulator.faults.delay_s = 0.0
        bus.close()


def test_bulk_write_and_bulk_read_address_each_servo_separately(bus):
    writer = sdk.GroupBulkWrite(bus.port, bus.packets)
    writer.addParam(1, ct.PROFILE_VELOCITY.address, 4, list((77).to_bytes(4, "little")))
    writer.addParam(2, ct.LED.address, 1, [1])
    assert writer.txPacket() == sdk.COMM_SUCCESS
    reader = sdk.GroupBulkRead(bus.port, bus.packets)
    reader.addParam(1, ct.PROFILE_VELOCITY.address, 4)
    reader.addParam(2, ct.LED.address, 1)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert reader.getData(1, ct.PROFILE_VELOCITY.address, 4) == 77
    assert reader.getData(2, ct.LED.address, 1) == 1
