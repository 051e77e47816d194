"""The process supervisor: start, watch, prefix, respawn and stop the graph's processes.

One Python thread, one loop (``select`` over the children's output pipes and a signal wake-up
pipe), so that forking is safe (no other Python thread can hold a lock the child's pre-exec hook
needs) and PR_SET_PDEATHSIG is tied to a thread that lives as long as the launcher.

Stopping is ordered: the nodes first, then the hub, each with the same escalation -- SIGINT to the
process group, SIGTERM after ``sigint_timeout``, SIGKILL after ``sigterm_timeout``. Another Ctrl-C
while stopping skips to the next step.
"""

from __future__ import annotations

import dataclasses
import os
import selectors
import signal
import socket
import subprocess
import sys
import time
from typing import BinaryIO, TextIO

from .child import Child, ProcessSpec
from .output import Printer
from .processes import Guardian, child_preexec, group_members, live_groups, signal_group

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
ESCALATION = (signal.SIGINT, signal.SIGTERM, signal.SIGKILL)
POLL_S = 0.25  # the longest the loop sleeps without a wake-up
MAX_LINE = 65536  # bytes of output without a newline before they are printed anyway


@dataclasses.dataclass
class _Stream:
    """A child's output pipe and the partial line read from it so far."""

    name: str
    file: BinaryIO
    buffer: bytes = b""


@dataclasses.dataclass
class Timeouts:
    sigint: float = 5.0  # after SIGINT, wait this long before SIGTERM
    sigterm: float = 3.0  # after SIGTERM, wait this long before SIGKILL
    sigkill: float = 2.0  # after SIGKILL, wait this long before giving up


class Supervisor:
    """Runs ``hub`` (if any) then ``nodes`` until a stop signal, ``duration`` or a required exit."""

    def __init__(
        self,
        nodes: list[ProcessSpec],
        hub: ProcessSpec | None = None,
        *,
        duration: float | None = None,
        timeouts: Timeouts | None = None,
        out: TextIO | None = None,
        err: TextIO | None = None,
        color: bool | None = None,
    ):
        self.hub = Child(hub) if hub else None
        self.nodes = [Child(spec) for spec in nodes]
        self.duration = duration
        self.timeouts = timeouts or Timeouts()
        names = [c.spec.name for c in self.children] + ["launch"]
        self.printer = Printer(names, out or sys.stdout, err or sys.stderr, color)
        self.selector = selectors.DefaultSelector()
        self.streams: dict[int, _Stream] = {}
        self.signals: list[int] = []
        self.stop_reason = ""
        self.exit_code = 0
        self.stop_began: float | None = None  # monotonic time _stop_all began
        self.guardian: Guardian | None = None

    @property
    def children(self) -> list[Child]:
        return ([self.hub] if self.hub else []) + self.nodes

    # ---------------------------------------------------------------- the run
    def run(self) -> int:
        """Run the graph to its end; returns the launcher's exit code (0: all went well)."""
        wake_read, wake_write = socket.socketpair()
        wake_read.setblocking(False)
        wake_write.setblocking(False)
        self.selector.register(wake_read, selectors.EVENT_READ, None)
        previous = self._install_signals(wake_write)
        self.guardian = Guardian(self.timeouts.sigterm)
        try:
            self._start_all()
            deadline = time.monotonic() + self.duration if self.duration is not None else None
            while not self.stop_reason:
                self._step(deadline)
            self._stop_all()
        finally:
            for child in self.children:  # only after an internal error: make sure
                if child.running:
                    signal_group(child.pgid, signal.SIGKILL)
                    self._reap(child, block=True)
            self.guardian.close()
            self._restore_signals(previous)
            wake_read.close()
            wake_write.close()
        self._report_crash_loops()
        self.printer.summary(self.children, self.stop_reason)
        return self.exit_code

    def _report_crash_loops(self) -> None:
        """A respawned node that never had a healthy run (none outlasted its back-off) was
        crash-looping the whole run: the launch failed, though the node was always restarted."""
        for child in self.nodes:
            if child.failed or child.crashes < 2 or child.crashes < child.starts - 1:
                continue  # stayed down (already a failure), crashed once, or ran healthy
            if child.crashes_in_a_row < child.crashes or self._ran_healthy(child):
                continue  # a healthy run in between, or the last run was one
            self.printer.launch(
                f"{child.spec.name} crash-looped the whole run: {child.crashes} crashes in "
                f"{child.starts} starts (last: {child.outcome})"
            )
            self.exit_code = 1

    def _step(self, deadline: float | None) -> None:
        now = time.monotonic()
        wake_times = [c.restart_at for c in self.children if c.restart_at is not None]
        if deadline is not None:
            wake_times.append(deadline)
        timeout = min([POLL_S] + [max(t - now, 0.0) for t in wake_times])
        self._pump(timeout)
        for child in self.children:
            if child.running and self._reap(child):
                self._on_exit(child)
        self._respawn_due()
        if self.signals:
            self.stop_reason = f"{signal.Signals(self.signals.pop(0)).name} received"
        elif deadline is not None and time.monotonic() >= deadline:
            self.stop_reason = f"--duration {self.duration:g} s reached"
        elif self.nodes and not any(c.running or c.restart_at is not None for c in self.nodes):
            self.stop_reason = "every node has exited"

    def _start_all(self) -> None:
        for child in self.children:
            if self.stop_reason or self.signals:  # Ctrl-C while starting, or the hub failed
                return
            self._start(child)
            if child.spec.ready is not None:
                self._wait_ready(child)

    def _wait_ready(self, child: Child) -> None:
        deadline = time.monotonic() + child.spec.ready_timeout
        while not child.spec.ready():
            if time.monotonic() > deadline or self.signals:
                self.printer.launch(
                    f"{child.spec.name} not ready after {child.spec.ready_timeout:g} s"
                )
                return
            self._pump(0.02)
            if child.running and self._reap(child):
                self._on_exit(child)
                return

    # ---------------------------------------------------------------- one child
    def _start(self, child: Child) -> None:
        child.restart_at = None
        child.stopping, child.stop_signal, child.returncode = False, 0, None
        try:
            child.popen = subprocess.Popen(
                child.spec.argv,
                env=child.spec.env,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.STDOUT,
                process_group=0,
                preexec_fn=child_preexec(os.getpid()),
            )
        except OSError as exc:
            child.popen, child.returncode = None, 127
            child.outcome, child.failed = f"could not start: {exc.strerror}", True
            self.printer.launch(
                f"{child.spec.name}: cannot run {child.spec.argv[0]!r}: {exc.strerror}"
            )
            self._after_failure(child)
            return
        child.starts += 1
        child.started_at = time.monotonic()
        child.outcome = "running"
        self.guardian.watch(child.pgid)
        fd = child.fd = child.popen.stdout.fileno()
        os.set_blocking(fd, False)
        self.streams[fd] = _Stream(child.spec.name, child.popen.stdout)
        self.selector.register(fd, selectors.EVENT_READ, "output")
        again = f" (restart {child.starts - 1})" if child.starts > 1 else ""
        self.printer.launch(f"started {child.spec.name} pid {child.popen.pid}{again}")

    def _reap(self, child: Child, block: bool = False) -> bool:
        """Collect the child's exit and its last output; True when it has exited."""
        code = child.popen.wait() if block else child.popen.poll()
        if code is None:
            return False
        child.returncode = code
        self._read(child.fd)
        if not child.stopping:  # it ended on its own: grandchildren it left go with it
            leftovers = group_members(child.pgid)
            if leftovers:
                self.printer.launch(
                    f"{child.spec.name}: killing {len(leftovers)} leftover process(es) of its group"
                )
                signal_group(child.pgid, signal.SIGKILL)
            self.guardian.forget(child.pgid)
        return True

    def _ran_healthy(self, child: Child) -> bool:
        """Its last run was still up when the stop began, and outlasted the back-off."""
        respawn = child.spec.respawn
        if respawn is None or not child.stopping or self.stop_began is None:
            return False
        return self.stop_began - child.started_at > respawn.max_delay

    def _on_exit(self, child: Child) -> None:
        """A child ended on its own: respawn it, shut down (required), or note it."""
        code, name = child.returncode, child.spec.name
        child.outcome = describe_exit(code)
        if code == 0:
            self.printer.launch(f"{name} exited ({child.outcome})")
            if child.spec.required:
                self.stop_reason = f"required node {name} exited"
            return
        respawn = child.spec.respawn
        if respawn is not None:
            if time.monotonic() - child.started_at > respawn.max_delay:
                child.crashes_in_a_row = 0  # it had been healthy: start the back-off afresh
            child.crashes_in_a_row += 1
            child.crashes += 1
            if respawn.max_retries is None or child.crashes_in_a_row <= respawn.max_retries:
                delay = respawn.delay_after(child.crashes_in_a_row)
                child.restart_at = time.monotonic() + delay
                self.printer.launch(f"{name} crashed ({child.outcome}); restarting in {delay:g} s")
                return
            child.outcome += f", gave up after {respawn.max_retries} restart(s)"
        self.printer.launch(f"{name} crashed ({child.outcome})")
        child.failed = True
        self._after_failure(child)

    def _after_failure(self, child: Child) -> None:
        self.exit_code = 1
        if child.spec.required:
            self.stop_reason = f"required node {child.spec.name} failed"

    def _respawn_due(self) -> None:
        now = time.monotonic()
        for child in self.children:
            if child.restart_at is not None and now >= child.restart_at and not self.stop_reason:
                self._start(child)

    # ---------------------------------------------------------------- stopping
    def _stop_all(self) -> None:
        self.stop_began = time.monotonic()
        self.printer.launch(f"stopping: {self.stop_reason}")
        for child in self.children:
            child.restart_at = None
        self._stop_group(self.nodes)
        if self.hub:
            self._stop_group([self.hub])
        for child in self.children:
            if child.popen is not None:
                self.guardian.forget(child.pgid)
        deadline = time.monotonic() + 0.5  # the last lines of processes that just exited
        while self.streams and time.monotonic() < deadline:
            self._pump(0.02)

    def _stop_group(self, children: list[Child]) -> None:
        waits = (self.timeouts.sigint, self.timeouts.sigterm, self.timeouts.sigkill)
        for sig, wait in zip(ESCALATION, waits, strict=True):
            groups = live_groups()
            alive = [c for c in children if c.running or (c.popen and c.pgid in groups)]
            if not alive:
                return
            if sig != signal.SIGINT:
                names = ", ".join(c.spec.name for c in alive)
                self.printer.launch(f"{names} still running: sending {sig.name}")
            for child in alive:
                child.stopping, child.stop_signal = True, sig
                signal_group(child.pgid, sig)
            self._wait_exit(alive, wait)
        for child in children:
            if child.running:
                self.printer.launch(f"{child.spec.name} (pid {child.popen.pid}) survived SIGKILL")

    def _wait_exit(self, children: list[Child], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for child in children:
                if child.running and self._reap(child):
                    child.outcome = (
                        f"stopped by {child.stop_signal.name} ({describe_exit(child.returncode)})"
                    )
            groups = live_groups()
            if not any(c.running or c.pgid in groups for c in children):
                return
            if self.signals:  # another Ctrl-C: go to the next step now
                self.signals.clear()
                return
            self._pump(0.02)

    # ---------------------------------------------------------------- output and signals
    def _pump(self, timeout: float) -> None:
        for key, _ in self.selector.select(timeout):
            if key.data is None:
                try:
                    key.fileobj.recv(4096)
                except BlockingIOError:
                    pass
            else:
                self._read(key.fd)

    def _read(self, fd: int) -> None:
        """Forward complete lines from one output pipe (a node's, or a former run's)."""
        stream = self.streams.get(fd)
        if stream is None:
            return
        while True:
            try:
                chunk = os.read(fd, 65536)
            except BlockingIOError:
                return
            if not chunk:  # EOF: the node and every process that inherited the pipe closed it
                if stream.buffer:
                    self.printer.line(stream.name, stream.buffer)
                self.selector.unregister(fd)
                stream.file.close()
                del self.streams[fd]
                return
            stream.buffer += chunk
            *lines, stream.buffer = stream.buffer.split(b"\n")
            if len(stream.buffer) > MAX_LINE:  # no newline in sight: show it in pieces
                lines.append(stream.buffer)
                stream.buffer = b""
            for line in lines:
                self.printer.line(stream.name, line)

    def _install_signals(self, wake: socket.socket) -> dict:
        previous = {sig: signal.getsignal(sig) for sig in (*STOP_SIGNALS, signal.SIGCHLD)}
        for sig in STOP_SIGNALS:
            signal.signal(sig, lambda signum, frame: self.signals.append(signum))
        signal.signal(signal.SIGCHLD, lambda signum, frame: None)  # only to wake the loop
        previous["wakeup_fd"] = signal.set_wakeup_fd(wake.fileno(), warn_on_full_buffer=False)
        return previous

    def _restore_signals(self, previous: dict) -> None:
        signal.set_wakeup_fd(previous.pop("wakeup_fd"))
        for sig, handler in previous.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


def describe_exit(returncode: int | None) -> str:
    """``exit 0``, ``exit 3`` or ``killed by SIGKILL``."""
    if returncode is None:
        return "running"
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit {returncode}"
