"""Every subscription's first line of defence: check a message against the contract, reject a bad one.

:func:`guard` wraps a subscription callback (``topics.create_subscription`` does it for every node).
A message whose length, finiteness, frame or encoding breaks the topic's contract entry is rejected
before the callback sees it; an exception the callback raises on a message is caught too. Either way
the node logs one line per topic per second at most, counts it (``/diagnostics`` reports the counts)
and keeps running: one malformed message never takes a node down.

Chunks (``trajectory_msgs/JointTrajectory``) are checked by their node's decoder, which turns a bad
chunk into a safety event; here only the callback guard applies to them.
"""
from __future__ import annotations

import math
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from msg_schemas.contract import TopicSpec

LOG_PERIOD_S = 1.0  # at most one log line per topic in this time
_QUATERNION_NORM_TOLERANCE = 1e-3


class MessageRejected(ValueError):
    """A message that breaks its topic's contract; the text names the field."""


def _finite(field_name: str, values: Any) -> None:
    array = np.asarray(values, dtype=np.float64)
    if not np.isfinite(array).all():
        index = int(np.argmax(~np.isfinite(array.ravel())))
        raise MessageRejected(f"{field_name}[{index}] = {array.ravel()[index]} is not finite")


def _length(field_name: str, values: Any, expected: int) -> None:
    if len(values) != expected:
        raise MessageRejected(f"{field_name} has {len(values)} values, expected {expected}")


def _check_joint_state(spec: TopicSpec, msg: Any) -> None:
    names = list((spec.layout or {}).get("name", ())) or list(msg.name)
    if list(msg.name) != names:
        raise MessageRejected(f"name = {list(msg.name)}, expected {names}")
    _length("position", msg.position, len(names))
    for field_name in ("velocity", "effort"):
        values = getattr(msg, field_name)
        if len(values):
            _length(field_name, values, len(names))
    for field_name in ("position", "velocity", "effort"):
        _finite(field_name, getattr(msg, field_name))


def _check_wrench(spec: TopicSpec, msg: Any) -> None:
    f, t = msg.wrench.force, msg.wrench.torque
    _finite("wrench", (f.x, f.y, f.z, t.x, t.y, t.z))


def _check_pose(spec: TopicSpec, msg: Any) -> None:
    p, q = msg.pose.position, msg.pose.orientation
    _finite("pose", (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    norm = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if abs(norm - 1.0) > _QUATERNION_NORM_TOLERANCE:
        raise MessageRejected(f"pose.orientation has norm {norm:.6g}, expected a unit quaternion")


def _check_float_array(spec: TopicSpec, msg: Any) -> None:
    length = (spec.layout or {}).get("length")
    if length is not None:
        _length("data", msg.data, int(length))
    _finite("data", msg.data)


def _check_float(spec: TopicSpec, msg: Any) -> None:
    _finite("data", (msg.data,))


def _check_image(spec: TopicSpec, msg: Any) -> None:
    encoding = (spec.layout or {}).get("encoding")
    if encoding is not None and msg.encoding != encoding:
        raise MessageRejected(f"encoding = {msg.encoding!r}, expected {encoding!r}")
    if msg.width == 0 or msg.height == 0 or msg.step < msg.width:
        raise MessageRejected(f"an image of {msg.width} x {msg.height} with step {msg.step}")
    _length("data", msg.data, msg.height * msg.step)


_CHECKS: Mapping[str, Callable[[TopicSpec, Any], None]] = {
    "sensor_msgs/msg/JointState": _check_joint_state,
    "geometry_msgs/msg/WrenchStamped": _check_wrench,
    "geometry_msgs/msg/PoseStamped": _check_pose,
    "std_msgs/msg/Float64MultiArray": _check_float_array,
    "std_msgs/msg/Float64": _check_float,
    "sensor_msgs/msg/Image": _check_image,
}


def check_message(spec: TopicSpec, msg: Any) -> None:
    """Raise :class:`MessageRejected` naming the field if ``msg`` breaks ``spec``'s contract."""
    if spec.frame and hasattr(msg, "header") and msg.header.frame_id != spec.frame:
        raise MessageRejected(f"header.frame_id = {msg.header.frame_id!r}, expected {spec.frame!r}")
    check = _CHECKS.get(spec.type)
    if check is not None:
        check(spec, msg)


@dataclass
class RejectionLog:
    """One node's rejected messages and callback errors, per topic, for its log and ``/diagnostics``."""

    rejected: Counter = field(default_factory=Counter)
    callback_errors: Counter = field(default_factory=Counter)
    last_reason: dict[str, str] = field(default_factory=dict)
    _last_log_s: dict[str, float] = field(default_factory=dict)

    def should_log(self, topic_name: str, now_s: float) -> bool:
        if now_s - self._last_log_s.get(topic_name, -math.inf) < LOG_PERIOD_S:
            return False
        self._last_log_s[topic_name] = now_s
        return True

    def diagnostic_values(self) -> dict[str, Any]:
        """``rejected_messages``, ``callback_errors`` and one count per topic that had any."""
        values: dict[str, Any] = {"rejected_messages": sum(self.rejected.values()),
                                  "callback_errors": sum(self.callback_errors.values())}
        values.update({f"rejected_messages.{topic}": n for topic, n in sorted(self.rejected.items())})
        values.update({f"callback_errors.{topic}": n for topic, n in sorted(self.callback_errors.items())})
        return values


def rejection_log(node: Any) -> RejectionLog:
    """The node's RejectionLog (created on first use, kept on the node)."""
    log = getattr(node, "_facet0_rejection_log", None)
    if log is None:
        log = RejectionLog()
        node._facet0_rejection_log = log
    return log


def guard(node: Any, spec: TopicSpec, callback: Callable[[Any], None]) -> Callable[[Any], None]:
    """``callback`` behind the contract check and an exception guard (see the module docstring)."""
    log = rejection_log(node)
    topic_name = spec.name

    def guarded(msg: Any) -> None:
        try:
            check_message(spec, msg)
        except MessageRejected as error:
            log.rejected[topic_name] += 1
            log.last_reason[topic_name] = str(error)
            if log.should_log(topic_name, time.monotonic()):
                node.get_logger().warning(f"rejected a message on {topic_name} ({log.rejected[topic_name]} so far): "
                                          f"{error}")
            return
        try:
            callback(msg)
        except Exception as error:  # a message the node cannot handle must not take the node down
            log.callback_errors[topic_name] += 1
            log.last_reason[topic_name] = f"{type(error).__name__}: {error}"
            if log.should_log(topic_name, time.monotonic()):
                node.get_logger().error(f"callback on {topic_name} failed ({log.callback_errors[topic_name]} so far): "
                                        f"{''.join(traceback.format_exception_only(error)).strip()}")

    return guarded
