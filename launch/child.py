"""One supervised process: what to run (`ProcessSpec`) and what became of it (`Child`).

Its own module so that the supervisor, which runs children, and the printer, which summarises
how they ended, both read it without importing each other.
"""

from __future__ import annotations

import dataclasses
import subprocess
from collections.abc import Callable

from .fields import Respawn


@dataclasses.dataclass
class ProcessSpec:
    """What the supervisor needs to run one process."""

    name: str
    argv: list[str]
    env: dict[str, str] | None = None
    respawn: Respawn | None = None
    required: bool = False
    ready: Callable[[], bool] | None = None  # wait for this after starting (the hub's sockets)
    ready_timeout: float = 5.0


@dataclasses.dataclass
class Child:
    """A process and its history: runs, crashes in a row, how it last ended."""

    spec: ProcessSpec
    popen: subprocess.Popen | None = None
    started_at: float = 0.0
    starts: int = 0
    crashes_in_a_row: int = 0
    crashes: int = 0  # over the whole run
    restart_at: float | None = None
    stopping: bool = False  # we signalled it: its exit is not a crash
    stop_signal: int = 0  # the strongest signal we sent
    returncode: int | None = None
    outcome: str = "not started"
    failed: bool = False  # crashed and stayed down
    fd: int = -1  # the read end of its output pipe

    @property
    def running(self) -> bool:
        return self.popen is not None and self.returncode is None

    @property
    def pgid(self) -> int:
        return self.popen.pid
