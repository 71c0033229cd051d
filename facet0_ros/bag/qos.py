"""rosbag2's serialised ``offered_qos_profiles`` (metadata version 9): to and from YAML.

The profile conversions themselves (rclpy profile <-> dict, replay QoS) are in :mod:`facet0_ros.plumbing.qos`.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import yaml

from facet0_ros.bag.errors import BagError


def qos_list_to_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The YAML string MCAP channel metadata carries under ``offered_qos_profiles``."""
    if not profiles:
        return ""
    return yaml.safe_dump([dict(p) for p in profiles], sort_keys=False, default_flow_style=False).strip()


def parse_qos_list(raw: Any) -> list[dict[str, Any]]:
    """``offered_qos_profiles`` from metadata.yaml or channel metadata (a list or a YAML string)."""
    if not raw:
        return []
    items = yaml.safe_load(raw) if isinstance(raw, str) else raw
    if not isinstance(items, list) or not all(isinstance(i, Mapping) for i in items):
        raise BagError(f"offered_qos_profiles is not a list of QoS mappings: {str(raw)[:80]!r}")
    return [dict(i) for i in items]
