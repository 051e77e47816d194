"""The Foxglove layout egoseek ships: ``docs/foxglove/egoseek-layout.json``, installed as the
package data of ``egoseek.layouts`` (Layouts > Import from file... in Foxglove), and the topics
its panels read."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

LAYOUT_NAME = "egoseek-layout.json"


def layout_path() -> Path:
    """Where the installed layout file is."""
    return Path(str(resources.files("egoseek.layouts").joinpath(LAYOUT_NAME)))


def load_layout(path: str | Path | None = None) -> dict[str, Any]:
    return json.loads(Path(path or layout_path()).read_text())


def layout_topics(layout: dict[str, Any] | None = None) -> dict[str, set[str]]:
    """Every topic a panel of ``layout`` reads, with the panels that read it."""
    layout = load_layout() if layout is None else layout
    topics: dict[str, set[str]] = {}
    for panel, config in layout["configById"].items():
        names = list(config.get("topics", {}))
        names += [config.get("imageMode", {}).get("imageTopic")]
        names += [path["value"].split(".")[0] for path in config.get("paths", [])]
        names += [config.get("topicToRender")]
        for name in filter(None, names):
            topics.setdefault(name, set()).add(panel)
    return topics


LAYOUT_PATH = layout_path()
