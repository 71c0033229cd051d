"""The ``rosbags`` type store the bags are written and checked with: ROS 2 Jazzy's types, built once."""
from __future__ import annotations

from functools import lru_cache
from typing import Any


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ``rosbags`` type store the bags are written and checked with (ROS 2 Jazzy's types)."""
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415 (builds the store: only when a bag is written or read)

    return get_typestore(Stores.ROS2_JAZZY)
