"""The launcher's terminal output: each node's lines prefixed ``[name]`` and coloured.

Colour only when the stream is a terminal and ``NO_COLOR`` is unset or empty (https://no-color.org).
The launcher's own lines (``[launch] ...``) and the exit summary go to stderr, node output to
stdout, so ``egoseek launch ... > run.log`` keeps the nodes' output apart.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, TextIO

if TYPE_CHECKING:
    from .child import Child

# bright cyan, green, yellow, blue, magenta, then the normal ones; red is kept for failures
PALETTE = ("96", "92", "93", "94", "95", "36", "32", "33", "34", "35")
LAUNCH_COLOR = "1"  # bold
FAIL_COLOR = "91"


def use_color(stream: TextIO) -> bool:
    if os.environ.get("NO_COLOR"):
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class Printer:
    """Writes prefixed lines; one colour per name, names padded to a common width."""

    def __init__(self, names: list[str], out: TextIO, err: TextIO, color: bool | None = None):
        self.out, self.err = out, err
        self.is_tty = {out: use_color(out), err: use_color(err)} if color is None else {}
        self.forced = color  # True/False from the caller overrides the terminal test
        self.width = max((len(n) for n in names), default=0) + 2
        self.colors = {name: PALETTE[i % len(PALETTE)] for i, name in enumerate(names)}
        self.colors["launch"] = LAUNCH_COLOR

    def _colored(self, stream: TextIO) -> bool:
        return self.forced if self.forced is not None else self.is_tty.get(stream, False)

    def _prefix(self, stream: TextIO, name: str, color: str | None = None) -> str:
        tag = f"[{name}]".ljust(self.width)
        if not self._colored(stream):
            return tag + " "
        return f"\033[{color or self.colors.get(name, '0')}m{tag}\033[0m "

    def line(self, name: str, raw: bytes) -> None:
        """One line of a node's output (without its newline)."""
        text = raw.decode("utf-8", errors="replace").rstrip("\r")
        self._write(self.out, self._prefix(self.out, name) + text)

    def launch(self, text: str, failure: bool = False) -> None:
        """One line of the launcher's own."""
        prefix = self._prefix(self.err, "launch", FAIL_COLOR if failure else None)
        self._write(self.err, prefix + text)

    def summary(self, children: list[Child], reason: str) -> None:
        """Which process ended how, one line each."""
        self.launch(f"summary ({reason}):")
        width = max((len(c.spec.name) for c in children), default=0)
        for child in children:
            restarts = child.starts - 1
            again = f", restarted {restarts}x" if restarts > 0 else ""
            self.launch(f"  {child.spec.name.ljust(width)}  {child.outcome}{again}", child.failed)

    def _write(self, stream: TextIO, text: str) -> None:
        try:
            stream.write(text + "\n")
            stream.flush()
        except (BrokenPipeError, ValueError):  # the reader went away (| head); keep supervising
            pass
