"""Plain message fields the wire encoders return, and the text grammar of DiagnosticStatus values.

An encoder returns one of these dataclasses (no ROS types); :mod:`facet0_ros.plumbing.messages` turns it into
the rclpy message. A decoder reads any object with the message's fields (an rclpy message, a
``rosbags`` message, an ``mcap-ros2-support`` decoded object, a ``SimpleNamespace``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

STATUS_OK = 0  # diagnostic_msgs/DiagnosticStatus.OK


@dataclass(frozen=True)
class StatusFields:
    """The fields of a ``diagnostic_msgs/msg/DiagnosticStatus``; ``values`` are the KeyValue pairs, in order."""

    name: str
    message: str
    hardware_id: str
    values: Mapping[str, str] = field(default_factory=dict)
    level: int = STATUS_OK


@dataclass(frozen=True, eq=False)
class TrajectoryFields:
    """The fields of a ``trajectory_msgs/msg/JointTrajectory`` (the header stamp is the caller's).

    Args:
        frame_id: header.frame_id.
        joint_names: the column names.
        positions: (N, len(joint_names)) float64, row i = points[i].positions.
        time_from_start_ns: N durations, ns, points[i].time_from_start.
    """

    frame_id: str
    joint_names: tuple[str, ...]
    positions: np.ndarray
    time_from_start_ns: tuple[int, ...]


@dataclass(frozen=True)
class ArrayDim:
    """One ``std_msgs/msg/MultiArrayDimension``."""

    label: str
    size: int
    stride: int


@dataclass(frozen=True, eq=False)
class Float64ArrayFields:
    """The fields of a ``std_msgs/msg/Float64MultiArray``: layout.dim, layout.data_offset, data (float64)."""

    dims: tuple[ArrayDim, ...]
    data: np.ndarray
    data_offset: int = 0


# ----- the DiagnosticStatus value grammar (msg_schemas/topics.yaml "encoding") -----------------------

def status_values(msg: Any) -> dict[str, str]:
    """The key/value pairs of a DiagnosticStatus-like object (``msg.values[i].key`` / ``.value``)."""
    return {kv.key: kv.value for kv in msg.values}


def format_value(value: Any) -> str:
    """A value as the contract writes it: repr for floats (exact round trip), lowercase bools,
    space-separated reprs for an array."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.ndarray):
        return " ".join(repr(float(v)) for v in value.reshape(-1))
    return str(value)


def status_fields(name: str, message: str, hardware_id: str, values: Mapping[str, Any]) -> StatusFields:
    """A StatusFields with every value written by :func:`format_value`."""
    return StatusFields(name, message, hardware_id, {k: format_value(v) for k, v in values.items()})


def parse_floats(text: str, count: int, key: str) -> np.ndarray:
    """``count`` finite numbers (space- or comma-separated); ValueError naming ``key``."""
    try:
        values = np.array([float(v) for v in text.replace(",", " ").split()], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{key}: {text!r}, expected {count} finite numbers") from None
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise ValueError(f"{key}: {text!r}, expected {count} finite numbers")
    return values


def parse_flag(text: str, key: str) -> bool:
    if text not in ("true", "false"):
        raise ValueError(f"{key}: {text!r}, expected true or false")
    return text == "true"


def parse_int(text: str, key: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise ValueError(f"{key}: {text!r}, expected an integer") from None


def parse_float(text: str, key: str) -> float:
    """A float (NaN allowed: a metric not yet measured travels as 'nan')."""
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"{key}: {text!r}, expected a number") from None


def require(values: Mapping[str, str], key: str, what: str) -> str:
    """``values[key]``; ValueError naming the topic ``what`` and the keys present if it is missing."""
    if key not in values:
        raise ValueError(f"{what}: missing value {key!r} (has {sorted(values)})")
    return values[key]
