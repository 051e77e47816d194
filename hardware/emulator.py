"""Dynamixel servos on a pseudo-terminal: a Protocol 2.0 bus for the real dynamixel-sdk to talk to.

``ServoEmulator(ids=(1, 2)).start()`` opens a pty pair and answers on the master side from a
thread; the SDK's PortHandler opens :attr:`ServoEmulator.port` (the slave, or a stable symlink to
it) like any serial adapter. The servos (:class:`~egoseek.hardware.servo_model.Servo`) keep the
XM430-W350 control table and move in real time.

Like a real bus, the servos only hear a client whose line speed (the baud the SDK set on the
port) matches their Baud Rate register; bytes are delivered with the wire time of the baud unless
``wire_time=False``; each reply waits the servo's Return Delay Time.

Faults for tests and rehearsals (:class:`Faults`; ``egoseek servo-emulator --drop-rate ...``):
dropped replies, replies with a bad CRC (each the next N, or each reply with a probability),
extra delay, silent servos; :meth:`ServoEmulator.unplug` / :meth:`replug` make the port vanish and come back (on the
same symlink path, as a USB adapter does under /dev/serial/by-id).
"""

from __future__ import annotations

import dataclasses
import os
import random
import select
import termios
import threading
import time
import tty
from collections.abc import Iterable
from pathlib import Path

from . import control_table as ct
from . import protocol as proto
from .servo_model import Servo

MODELS = {"xm430-w350": ct.MODEL_XM430_W350}


@dataclasses.dataclass
class Faults:
    """What the emulator does wrong on purpose. Counters count down as replies go out."""

    drop_replies: int = 0  # swallow the next N status packets
    corrupt_replies: int = 0  # flip the CRC of the next N status packets
    delay_s: float = 0.0  # extra delay before every status packet
    silent_ids: set[int] = dataclasses.field(default_factory=set)  # these servos never answer
    drop_rate: float = 0.0  # swallow each status packet with this probability
    corrupt_rate: float = 0.0  # flip the CRC of each status packet with this probability
    rng: random.Random = dataclasses.field(default_factory=lambda: random.Random(0))

    def drops(self) -> bool:
        if self.drop_replies > 0:
            self.drop_replies -= 1
            return True
        return self.drop_rate > 0 and self.rng.random() < self.drop_rate

    def corrupts(self) -> bool:
        if self.corrupt_replies > 0:
            self.corrupt_replies -= 1
            return True
        return self.corrupt_rate > 0 and self.rng.random() < self.corrupt_rate


class ServoEmulator:
    """A bus of emulated servos on a pty; use as a context manager or start()/stop()."""

    def __init__(
        self,
        ids: Iterable[int] = (1, 2),
        model: str = "xm430-w350",
        baud: int = 1_000_000,
        link: str | os.PathLike | None = None,
        wire_time: bool = True,
    ):
        if model not in MODELS:
            raise ValueError(f"unknown servo model {model!r}; known: {', '.join(MODELS)}")
        self.servos = {i: Servo(i, MODELS[model], baud) for i in ids}
        self.faults = Faults()
        self.link = Path(link) if link else None
        self.wire_time = wire_time
        self.stats = {"packets": 0, "bad_crc": 0, "replies": 0}
        self._lock = threading.RLock()
        self._master = self._slave = -1
        self._thread: threading.Thread | None = None
        self._running = False
        self._parser = proto.PacketParser()

    # -- lifecycle ------------------------------------------------------------------------
    @property
    def port(self) -> str:
        """The device path a client opens (the symlink when ``link`` was given)."""
        return str(self.link) if self.link else self._slave_name

    def start(self) -> ServoEmulator:
        self._open_pty()
        self._running = True
        self._thread = threading.Thread(target=self._serve, name="servo-emulator", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running = False
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_pty()

    def __enter__(self) -> ServoEmulator:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def unplug(self) -> None:
        """The adapter vanishes: the pty closes and the path disappears."""
        with self._lock:
            self._close_pty()

    def replug(self) -> None:
        """The adapter comes back (a new pty behind the same symlink)."""
        with self._lock:
            self._open_pty()

    # -- test helpers ---------------------------------------------------------------------
    def servo(self, servo_id: int) -> Servo:
        return self.servos[servo_id]

    def now(self) -> float:
        return time.monotonic()

    def read_field(self, servo_id: int, field: ct.Field) -> int:
        """A control-table value as it is now (the motor advanced to the present)."""
        with self._lock:
            servo = self.servos[servo_id]
            servo.advance(self.now())
            return servo.get(field)

    def raise_hardware_error(self, servo_id: int, bits: int) -> None:
        with self._lock:
            self.servos[servo_id].raise_hardware_error(bits, self.now())

    def move_by_hand(self, servo_id: int, ticks: float) -> None:
        with self._lock:
            self.servos[servo_id].move_by_hand(ticks, self.now())

    # -- pty ------------------------------------------------------------------------------
    def _open_pty(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        self._slave_name = os.ttyname(self._slave)
        self._parser = proto.PacketParser()
        if self.link is not None:
            if self.link.exists() and not self.link.is_symlink():
                self._close_fds()
                raise ValueError(
                    f"--link {self.link} exists and is not a symlink; pick a free path"
                )
            tmp = self.link.with_name(self.link.name + ".new")
            tmp.unlink(missing_ok=True)
            tmp.symlink_to(self._slave_name)
            tmp.replace(self.link)

    def _close_pty(self) -> None:
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()
        self._close_fds()

    def _close_fds(self) -> None:
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1

    def _line_baud(self) -> int | None:
        """The baud the client set on its end of the pty (None if it is not a standard rate)."""
        speed = termios.tcgetattr(self._master)[4]
        for baud in ct.BAUD_RATES.values():
            if getattr(termios, f"B{baud}", None) == speed:
                return baud
        return None

    # -- serving --------------------------------------------------------------------------
    def _serve(self) -> None:
        while self._running:
            master = self._master
            if master < 0:
                time.sleep(0.005)
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.005)
                data = os.read(master, 4096) if ready else b""
            except OSError:  # unplugged under our feet, or the client hung up
                time.sleep(0.002)
                continue
            with self._lock:
                if data and self._master == master:  # not unplugged since the read
                    self._handle_bytes(data)
                now = self.now()
                for servo in self.servos.values():
                    servo.advance(now)  # the bus watchdog fires while the bus is quiet

    def _handle_bytes(self, data: bytes) -> None:
        baud = self._line_baud()
        if self.wire_time and baud:
            time.sleep(len(data) * 10.0 / baud)
        for packet in self._parser.feed(data):
            self.stats["packets"] += 1
            if not packet.crc_ok:
                self.stats["bad_crc"] += 1
                continue  # a real servo ignores a packet with a bad CRC
            listeners = [s for s in self.servos.values() if s.baud == baud]
            replies = self._dispatch(packet, listeners, self.now())
            for servo, reply in replies:
                self._send(servo, reply, baud)

    def _dispatch(self, packet: proto.Packet, servos: list[Servo], now: float) -> list:
        """Apply one instruction; returns ``[(servo, status packet bytes), ...]`` in bus order."""
        by_id = {s.servo_id: s for s in servos if s.listening(now)}
        inst, params = packet.instruction, packet.params
        if packet.servo_id == proto.BROADCAST_ID:
            return self._broadcast(inst, params, by_id, now)
        servo = by_id.get(packet.servo_id)
        if servo is None:
            return []
        servo.touch(now)
        return [(servo, self._unicast(servo, inst, params, now))]

    def _unicast(self, servo: Servo, inst: int, params: bytes, now: float) -> bytes:
        sid = servo.servo_id
        if inst == proto.PING:
            model = servo.get(ct.MODEL_NUMBER)
            body = bytes([model & 0xFF, model >> 8, servo.get(ct.FIRMWARE_VERSION)])
            return proto.build_status(sid, servo.alert(), body)
        if inst == proto.READ and len(params) == 4:
            address, length = _u16(params, 0), _u16(params, 2)
            error, data = servo.read(address, length, now)
            return proto.build_status(sid, error | servo.alert(), data)
        if inst == proto.WRITE and len(params) > 2:
            error = servo.write(_u16(params, 0), params[2:], now)
            return proto.build_status(sid, error | servo.alert())
        if inst == proto.REBOOT:
            servo.reboot(now)
            return proto.build_status(sid, 0)
        return proto.build_status(sid, proto.INSTRUCTION_ERROR | servo.alert())

    def _broadcast(self, inst: int, params: bytes, by_id: dict[int, Servo], now: float) -> list:
        handlers = {
            proto.PING: self._broadcast_ping,
            proto.SYNC_READ: self._sync_read,
            proto.SYNC_WRITE: self._sync_write,
            proto.BULK_READ: self._bulk_read,
            proto.BULK_WRITE: self._bulk_write,
        }
        handler = handlers.get(inst)
        return handler(params, by_id, now) if handler else []

    def _broadcast_ping(self, params: bytes, by_id: dict[int, Servo], now: float) -> list:
        listed = self._touch_listed(bytes(sorted(by_id)), by_id, now)
        return [(s, self._unicast(s, proto.PING, b"", now)) for s in listed]

    def _sync_read(self, params: bytes, by_id: dict[int, Servo], now: float) -> list:
        """``addr(2) len(2) id...``: each listed servo answers in turn, in the listed order."""
        if len(params) < 4:
            return []
        listed = self._touch_listed(params[4:], by_id, now)
        return [(s, self._unicast(s, proto.READ, params[:4], now)) for s in listed]

    def _sync_write(self, params: bytes, by_id: dict[int, Servo], now: float) -> list:
        """``addr(2) len(2) [id data(len)]...``: no replies."""
        if len(params) < 4:
            return []
        address, length = _u16(params, 0), _u16(params, 2)
        for i in range(4, len(params) - length, length + 1):
            servo = by_id.get(params[i])
            if servo is not None:
                servo.touch(now)
                servo.write(address, params[i + 1 : i + 1 + length], now)
        return []

    def _bulk_read(self, params: bytes, by_id: dict[int, Servo], now: float) -> list:
        """``[id addr(2) len(2)]...``: each servo reads its own range."""
        replies = []
        for i in range(0, len(params) - 4, 5):
            servo = by_id.get(params[i])
            if servo is not None:
                servo.touch(now)
                replies.append(
                    (servo, self._unicast(servo, proto.READ, params[i + 1 : i + 5], now))
                )
        return replies

    def _bulk_write(self, params: bytes, by_id: dict[int, Servo], now: float) -> list:
        """``[id addr(2) len(2) data(len)]...``: no replies."""
        i = 0
        while i + 5 <= len(params):
            length = _u16(params, i + 3)
            servo = by_id.get(params[i])
            if servo is not None:
                servo.touch(now)
                servo.write(_u16(params, i + 1), params[i + 5 : i + 5 + length], now)
            i += 5 + length
        return []

    @staticmethod
    def _touch_listed(ids: bytes, by_id: dict[int, Servo], now: float) -> list[Servo]:
        listed = [by_id[i] for i in ids if i in by_id]
        for servo in listed:
            servo.touch(now)
        return listed

    def _send(self, servo: Servo, reply: bytes, baud: int | None) -> None:
        faults = self.faults
        if servo.servo_id in faults.silent_ids:
            return
        if faults.drops():
            self.stats["dropped"] = self.stats.get("dropped", 0) + 1
            return
        if faults.corrupts():
            self.stats["corrupted"] = self.stats.get("corrupted", 0) + 1
            reply = reply[:-1] + bytes([reply[-1] ^ 0xFF])
        delay = servo.get(ct.RETURN_DELAY_TIME) * ct.RETURN_DELAY_UNIT_S + faults.delay_s
        if self.wire_time and baud:
            delay += len(reply) * 10.0 / baud
        if delay > 0:
            time.sleep(delay)
        try:
            os.write(self._master, reply)
            self.stats["replies"] += 1
        except (OSError, ValueError):
            pass  # the client went away mid-reply, or the port was unplugged


def _u16(data: bytes, offset: int) -> int:
    return data[offset] | (data[offset + 1] << 8)
