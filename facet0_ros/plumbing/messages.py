"""The ROS side of the wire codecs: the plain fields of :mod:`msg_schemas.wire` as rclpy messages.

``to_msg(encode_chunk(chunk), stamp)`` gives a ``trajectory_msgs/JointTrajectory``;
``to_msg(encode_subgoal(command, task))`` a ``diagnostic_msgs/DiagnosticStatus``, and so on. The
decoders need no counterpart here: they read the rclpy message's fields directly.
"""
from __future__ import annotations

from functools import singledispatch
from typing import Any

from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from msg_schemas.wire.fields import Float64ArrayFields, StatusFields, TrajectoryFields

_NS = 1_000_000_000


@singledispatch
def to_msg(fields: Any, stamp: Any = None) -> Any:
    """The rclpy message of a wire encoder's fields.

    Args:
        fields: StatusFields, TrajectoryFields or Float64ArrayFields.
        stamp: ``builtin_interfaces/Time`` for the header of a type that has one (left zero when None).
    """
    raise TypeError(f"to_msg: no message for {type(fields).__name__}")


def _no_header(fields: Any, stamp: Any) -> None:
    if stamp is not None:
        raise ValueError(f"to_msg: {type(fields).__name__} has no header to stamp")


@to_msg.register(StatusFields)
def _status(fields: StatusFields, stamp: Any = None) -> DiagnosticStatus:
    _no_header(fields, stamp)
    return DiagnosticStatus(level=bytes([fields.level]), name=fields.name, message=fields.message,
                            hardware_id=fields.hardware_id,
                            values=[KeyValue(key=k, value=v) for k, v in fields.values.items()])


@to_msg.register(TrajectoryFields)
def _trajectory(fields: TrajectoryFields, stamp: Any = None) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.frame_id = fields.frame_id
    if stamp is not None:
        msg.header.stamp = stamp
    msg.joint_names = list(fields.joint_names)
    msg.points = [
        JointTrajectoryPoint(positions=row, time_from_start=Duration(sec=ns // _NS, nanosec=ns % _NS))
        for row, ns in zip(fields.positions, fields.time_from_start_ns)
    ]
    return msg


@to_msg.register(Float64ArrayFields)
def _float64_array(fields: Float64ArrayFields, stamp: Any = None) -> Float64MultiArray:
    _no_header(fields, stamp)
    msg = Float64MultiArray()
    msg.layout.data_offset = fields.data_offset
    msg.layout.dim = [MultiArrayDimension(label=d.label, size=d.size, stride=d.stride) for d in fields.dims]
    msg.data = fields.data.tolist()
    return msg
