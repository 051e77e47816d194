"""Foxglove: see a run live or from a log (docs/foxglove.md).

``convert`` turns egoseek messages into Foxglove's well-known schemas (foxglove-sdk); the log
export (``export_foxglove``), the live bridge (``run_bridge``, the ``foxglove_bridge`` node)
and the log player (``LogToFoxglove``) all use it. ``LAYOUT_PATH`` is the shipped layout.
Names are imported on first use (the SDK is a compiled extension).
"""

from egoseek.lazy import lazy_exports

_EXPORTS = {
    "CHANNELS": "convert",
    "Converter": "convert",
    "Output": "convert",
    "SOURCES": "convert",
    "ExportError": "export",
    "ExportReport": "export",
    "export_foxglove": "export",
    "LAYOUT_PATH": "layout",
    "layout_topics": "layout",
    "Bridge": "live",
    "LogToFoxglove": "live",
    "ServeError": "live",
    "run_bridge": "live",
    "serve": "live",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS, globals())
