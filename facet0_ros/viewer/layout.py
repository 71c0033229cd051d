"""The shipped Foxglove layout (``facet0_ros/viewer/foxglove_layout.json``): the three views, a 3-D panel, the
wrench against F_max, sub-goal and judge state, safety events; and the topics its panels name."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterator


def layout_path() -> Path:
    """Where the layout file is (Foxglove: Layouts, Import from file)."""
    return Path(__file__).resolve().parent / "foxglove_layout.json"


def _strings(value: Any) -> Iterator[str]:
    if isinstance(value, str):
        yield value
    elif isinstance(value, dict):
        for key, item in value.items():
            yield key
            yield from _strings(item)
    elif isinstance(value, list):
        for item in value:
            yield from _strings(item)


def layout_topics(path: Path | None = None) -> tuple[str, ...]:
    """Every topic a panel of the layout names (a topic, or the head of a message path such as
    ``/ft/wrench.wrench.force.x``), sorted."""
    panels = json.loads((path or layout_path()).read_text(encoding="utf-8"))["configById"]
    return tuple(sorted({text.split(".")[0] for text in _strings(panels) if text.startswith("/") and " " not in text}))
