"""The bag-only topics in a recording: a fresh :class:`SceneTopics` per bag, on one geometry per task (no rclpy)."""
from __future__ import annotations

from typing import Callable

from facet0_ros.bag.recorder import Derive
from facet0_ros.viewer.frames import CellGeometry
from facet0_ros.viewer.scene_topics import SceneTopics


def scene_deriver(task: str) -> Callable[[], Derive]:
    """``new() -> derive``: each call a new deriver (a bag starts with no state of the last), the task's geometry
    read once (its cell model: about 0.15 s)."""
    geometry = CellGeometry.for_task(task)
    return lambda: SceneTopics(geometry).on_message
