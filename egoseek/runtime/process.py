"""What every node process shares: logging to stderr, one-line configuration errors, closing
nodes at exit, and SIGINT/SIGTERM shutting the nodes down (see docs/runtime.md, Shutdown)."""

from __future__ import annotations

import atexit
import logging
import os
import signal
import sys
import weakref
from typing import Any

from .address import AddressError
from .params import ParamError
from .queues import QueueError

LIVE_NODES: weakref.WeakSet = weakref.WeakSet()  # the open nodes of this process


def configure_logging() -> None:
    """Log to stderr, once per process, unless the program configured logging itself; a
    configuration error (a bad parameter or address) ends the process with one line, exit 2."""
    root = logging.getLogger()
    if not root.handlers:
        level = os.environ.get("EGOSEEK_LOG_LEVEL", "INFO").upper()
        handler = logging.StreamHandler()
        handler.setFormatter(_NodeFormatter(os.environ.get("EGOSEEK_NODE_NAME", "")))
        logging.basicConfig(level=level, handlers=[handler])
    if sys.excepthook is sys.__excepthook__:
        sys.excepthook = _config_error_hook


class _NodeFormatter(logging.Formatter):
    """``LEVEL [logger] message``, leaving out the logger's name when it is the node's own: the
    launcher already prefixes each line with the node's name."""

    def __init__(self, node_name: str) -> None:
        super().__init__()
        self.node_name = node_name

    def format(self, record: logging.LogRecord) -> str:
        text = super().format(record)
        if record.name == self.node_name:
            return f"{record.levelname} {text}"
        return f"{record.levelname} [{record.name}] {text}"


def _config_error_hook(kind: type, error: BaseException, tb: Any) -> None:
    if issubclass(kind, (ParamError, AddressError, QueueError)):
        print(f"error: {error}", file=sys.stderr)
        sys.stderr.flush()
        _close_live_nodes()
        os._exit(2)  # no traceback: the message says what to fix
    sys.__excepthook__(kind, error, tb)


@atexit.register
def _close_live_nodes() -> None:
    """A program that never called close() still leaves the hub (and its sockets) cleanly."""
    for node in list(LIVE_NODES):
        node.close()


_signals_installed = False


def install_signal_handlers() -> None:
    """SIGINT/SIGTERM shut every node of this process down. A node inside spin() returns from
    it; a program that loops by itself (no spin) gets Python's usual KeyboardInterrupt, or
    SystemExit(0) for SIGTERM, after its nodes were asked to stop. Signals after the first
    are ignored, so they cannot cut a node's clean-up short (a killed launcher sends two: the
    kernel's death signal and its guardian's); the launcher's SIGKILL still bounds a hung one."""
    global _signals_installed
    if _signals_installed:
        return
    _signals_installed = True
    stopping = False

    def on_signal(signum: int, frame: object) -> None:
        nonlocal stopping
        if stopping:
            return
        stopping = True
        nodes = list(LIVE_NODES)
        for node in nodes:
            node.shutdown()
        if not any(node._spinning for node in nodes):
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            raise SystemExit(0)

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
