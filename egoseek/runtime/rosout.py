"""``rosout``: a node's log records as ``egoseek/Log`` messages on a topic, like ROS's /rosout.

A node whose environment has ``EGOSEEK_ROSOUT=1`` (the launcher sets it for every node it
starts) publishes each record of its logger (``node.log``, at the level ``EGOSEEK_LOG_LEVEL``
lets through) on ``rosout`` as well as printing it. So ``egoseek topic echo rosout`` shows the
graph's logs, the recorder keeps them in the log, and the Foxglove bridge shows them.
Publishing a record never raises into the code that logged it, and a record logged while one
is being published (from the same thread) is not published again.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from egoseek.messages import Log

ROSOUT_TOPIC = "rosout"


class RosoutHandler(logging.Handler):
    """A logging handler that publishes records through ``publish(Log)``."""

    def __init__(self, publish: Callable[[Log], None], node: str) -> None:
        super().__init__()
        self._publish, self._node = publish, node
        self._busy = threading.local()
        self.setFormatter(logging.Formatter("%(message)s"))  # the message, and a traceback

    def emit(self, record: logging.LogRecord) -> None:
        if getattr(self._busy, "on", False):
            return
        self._busy.on = True
        try:
            self._publish(
                Log(
                    stamp=record.created,
                    level=record.levelno,
                    message=self.format(record),
                    name=record.name,
                    node=self._node,
                    file=record.pathname,
                    line=record.lineno or 0,
                )
            )
        except Exception:  # a closed socket at shutdown, say: the record is still printed
            pass
        finally:
            self._busy.on = False


def attach_rosout(node: Any) -> RosoutHandler:
    """Publish ``node.log``'s records on ``rosout`` from now on (Node does this when its
    environment has EGOSEEK_ROSOUT=1; :meth:`Node.close` removes the handler)."""
    handler = RosoutHandler(node.publisher(ROSOUT_TOPIC, Log).publish, node.name)
    node.log.addHandler(handler)
    return handler
