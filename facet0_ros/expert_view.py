"""The privileged teleoperator view ``/sim/expert_view`` <-> std_msgs/Float64MultiArray, per the contract.

The scripted expert stands in for a teleoperator who sees the cell; ``cell_sim`` publishes what
it sees (the fields of :class:`facet0_sim.expert.ExpertObservation` other than ``subgoal_index``
and ``tcp_pose``, which a policy node has from ``/task/subgoal`` and ``/arm/ee_pose``).

Layout (fixed order; ``layout.dim[i]`` names one field: ``label`` the field, ``size`` its item
count, ``stride`` the float64 values per item; ``data_offset`` 0; fields follow each other in
``data`` in this order):

=================  ==========  ======  =============================================================
label              size        stride  values
=================  ==========  ======  =============================================================
stamp              1           1       s, the sim time of the read-out
part_pose          1           12      pose: p (3,) m then R (3, 3) row-major, base frame
part_held          1           1       1.0 while the gripper holds the part, else 0.0
part_goal_pose     1           12      pose, the part's installed pose
slot_frame         1           12      pose, task frame at the slot entrance (z into the slot)
press_points       N_press     12      poses, TCP pose to press each latch stage, in click order
latches_clicked    N_latch     1       1.0 / 0.0 per latch stage, in click order
=================  ==========  ======  =============================================================

A rotation travels as its nine matrix entries, so a decode gives back the exact matrix.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from facet0_sim.expert import ExpertObservation, Pose

POSE_VALUES = 12  # p (3,) + R (3, 3) row-major
FIELDS: tuple[tuple[str, int], ...] = (  # (label, stride); order is the wire order
    ("stamp", 1),
    ("part_pose", POSE_VALUES),
    ("part_held", 1),
    ("part_goal_pose", POSE_VALUES),
    ("slot_frame", POSE_VALUES),
    ("press_points", POSE_VALUES),
    ("latches_clicked", 1),
)
_SINGLE = ("stamp", "part_pose", "part_held", "part_goal_pose", "slot_frame")
_ROTATION_TOLERANCE = 1e-6


class ExpertViewError(ValueError):
    """An expert-view message that does not match the contract's layout."""


def _pose_values(name: str, pose: Pose) -> np.ndarray:
    position = np.asarray(pose[0], dtype=np.float64)
    rotation = np.asarray(pose[1], dtype=np.float64)
    if position.shape != (3,) or rotation.shape != (3, 3):
        raise ExpertViewError(f"{name}: pose shapes {position.shape}, {rotation.shape}, expected (3,), (3, 3)")
    return np.concatenate([position, rotation.reshape(9)])


def encode(*, part_pose: Pose, part_held: bool, part_goal_pose: Pose, slot_frame: Pose,
           press_points: Sequence[Pose], latches_clicked: Sequence[bool], stamp_s: float) -> Any:
    """The view as a ``std_msgs/msg/Float64MultiArray``.

    Args:
        part_pose, part_goal_pose, slot_frame: (p (3,) m, R (3, 3)) in the base frame.
        part_held: whether the gripper holds the part.
        press_points: TCP poses to press each latch stage, in click order.
        latches_clicked: one flag per latch stage, in click order.
        stamp_s: s, sim time of the read-out.
    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    values = {
        "stamp": np.array([stamp_s], dtype=np.float64),
        "part_pose": _pose_values("part_pose", part_pose),
        "part_held": np.array([1.0 if part_held else 0.0]),
        "part_goal_pose": _pose_values("part_goal_pose", part_goal_pose),
        "slot_frame": _pose_values("slot_frame", slot_frame),
        "press_points": np.concatenate(
            [_pose_values(f"press_points[{i}]", p) for i, p in enumerate(press_points)] or [np.zeros(0)]),
        "latches_clicked": np.array([1.0 if c else 0.0 for c in latches_clicked], dtype=np.float64),
    }
    data = np.concatenate([values[label] for label, _ in FIELDS])
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        raise ExpertViewError(f"expert view: non-finite value at data[{int(bad[0][0])}]")
    msg = Float64MultiArray()
    msg.layout.data_offset = 0
    msg.layout.dim = [MultiArrayDimension(label=label, size=values[label].size // stride, stride=stride)
                      for label, stride in FIELDS]
    msg.data = data.tolist()
    return msg


def encode_fixture(fixture: Any, data: Any, stamp_s: float) -> Any:
    """The view from a fixture's privileged read-outs of ``data`` (a ``mujoco.MjData``)."""
    return encode(part_pose=fixture.part_pose(data), part_held=fixture.part_held(data),
                  part_goal_pose=fixture.part_goal_pose(data), slot_frame=fixture.slot_frame(data),
                  press_points=fixture.press_points(data), latches_clicked=fixture.latches_clicked(data),
                  stamp_s=stamp_s)


def _fields(msg: Any) -> dict[str, np.ndarray]:
    labels = [dim.label for dim in msg.layout.dim]
    if labels != [label for label, _ in FIELDS]:
        raise ExpertViewError(f"expert view layout.dim labels {labels}, expected {[f for f, _ in FIELDS]}")
    if msg.layout.data_offset != 0:
        raise ExpertViewError(f"expert view layout.data_offset = {msg.layout.data_offset}, expected 0")
    data = np.asarray(msg.data, dtype=np.float64)
    for dim, (label, stride) in zip(msg.layout.dim, FIELDS):
        if dim.stride != stride:
            raise ExpertViewError(f"expert view {label}: stride {dim.stride}, expected {stride}")
        if label in _SINGLE and dim.size != 1:
            raise ExpertViewError(f"expert view {label}: size {dim.size}, expected 1")
    described = sum(dim.size * dim.stride for dim in msg.layout.dim)
    if described != data.size:
        raise ExpertViewError(f"expert view data: {data.size} values, layout describes {described}")
    fields, offset = {}, 0
    for dim, (label, stride) in zip(msg.layout.dim, FIELDS):
        fields[label] = data[offset:offset + dim.size * stride].reshape(dim.size, stride)
        offset += dim.size * stride
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        raise ExpertViewError(f"expert view data: non-finite value at data[{int(bad[0][0])}]")
    return fields


def _pose(name: str, values: np.ndarray) -> Pose:
    rotation = values[3:].reshape(3, 3).copy()
    error = np.abs(rotation.T @ rotation - np.eye(3)).max()
    if error > _ROTATION_TOLERANCE or np.linalg.det(rotation) < 0.0:
        raise ExpertViewError(f"expert view {name}: not a rotation matrix (|RᵀR - I| = {error:.2e})")
    return values[:3].copy(), rotation


def _flags(name: str, values: np.ndarray) -> tuple[bool, ...]:
    if not np.all((values == 0.0) | (values == 1.0)):
        raise ExpertViewError(f"expert view {name}: values {values.tolist()}, expected 0.0 or 1.0")
    return tuple(bool(v) for v in values)


def stamp_of(msg: Any) -> float:
    """s, the sim time the view was read out at."""
    return float(_fields(msg)["stamp"][0, 0])


def decode(msg: Any, subgoal_index: int, tcp_pose: Pose, now: float,
           gripper_opening: float = math.nan) -> ExpertObservation:
    """The expert's observation from a view message plus what the policy node knows itself.

    Args:
        msg: ``std_msgs/msg/Float64MultiArray`` per the layout above.
        subgoal_index: the sub-goal in force (from ``/task/subgoal``).
        tcp_pose: the measured TCP pose (from ``/arm/ee_pose``).
        now: s, the observation time.
        gripper_opening: the measured opening [0 closed, 1 open] (from ``/gripper/state``); NaN
            marks it not yet filled in (a caller completing the view later with ``dataclasses.replace``).

    Raises:
        ExpertViewError: naming the field that does not match the layout.
    """
    fields = _fields(msg)
    return ExpertObservation(
        time=float(now), subgoal_index=int(subgoal_index), tcp_pose=tcp_pose, gripper_opening=float(gripper_opening),
        part_pose=_pose("part_pose", fields["part_pose"][0]),
        part_held=_flags("part_held", fields["part_held"][0])[0],
        part_goal_pose=_pose("part_goal_pose", fields["part_goal_pose"][0]),
        slot_frame=_pose("slot_frame", fields["slot_frame"][0]),
        press_points=tuple(_pose(f"press_points[{i}]", row) for i, row in enumerate(fields["press_points"])),
        latches_clicked=_flags("latches_clicked", fields["latches_clicked"][:, 0]),
    )
