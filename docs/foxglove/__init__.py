"""Package data, installed as ``egoseek.layouts``: the Foxglove layout (docs/foxglove.md)."""
