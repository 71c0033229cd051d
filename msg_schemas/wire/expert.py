"""The privileged teleoperator view ``/sim/expert_view`` <-> std_msgs/Float64MultiArray fields, per the contract.

The scripted expert stands in for a teleoperator who sees the cell; ``cell_sim`` publishes what it
sees (the fields of ``facet0_sim.expert.ExpertObservation`` other than ``subgoal_index``,
``tcp_pose`` and ``gripper_opening``, which a policy node has from its own inputs;
:mod:`facet0_ros.expert_view` joins them).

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

from dataclasses import dataclass
from typing import Any

import numpy as np

from msg_schemas.wire.fields import ArrayDim, Float64ArrayFields

Pose = tuple[np.ndarray, np.ndarray]  # (p (3,) m, R (3, 3)) in the base frame
POSE_VALUES = 12  # p (3,) + R (3, 3) row-major
EXPERT_VIEW = "/sim/expert_view"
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


@dataclass(frozen=True, eq=False)
class ExpertView:
    """One read-out of the cell as the teleoperator sees it (poses (p (3,) m, R (3, 3)) in the base frame).

    Args:
        stamp_s: s, sim time of the read-out.
        part_pose: the part's pose; part_held: whether the gripper holds it.
        part_goal_pose: the part's installed pose.
        slot_frame: the task frame at the slot entrance (z into the slot).
        press_points: TCP poses to press each latch stage, in click order.
        latches_clicked: one flag per latch stage, in click order.
    """

    stamp_s: float
    part_pose: Pose
    part_held: bool
    part_goal_pose: Pose
    slot_frame: Pose
    press_points: tuple[Pose, ...]
    latches_clicked: tuple[bool, ...]


def _pose_values(name: str, pose: Pose) -> np.ndarray:
    position = np.asarray(pose[0], dtype=np.float64)
    rotation = np.asarray(pose[1], dtype=np.float64)
    if position.shape != (3,) or rotation.shape != (3, 3):
        raise ExpertViewError(f"{name}: pose shapes {position.shape}, {rotation.shape}, expected (3,), (3, 3)")
    return np.concatenate([position, rotation.reshape(9)])


def encode_expert_view(view: ExpertView) -> Float64ArrayFields:
    """The view as ``std_msgs/msg/Float64MultiArray`` fields; ExpertViewError on a bad shape or a non-finite value."""
    values = {
        "stamp": np.array([view.stamp_s], dtype=np.float64),
        "part_pose": _pose_values("part_pose", view.part_pose),
        "part_held": np.array([1.0 if view.part_held else 0.0]),
        "part_goal_pose": _pose_values("part_goal_pose", view.part_goal_pose),
        "slot_frame": _pose_values("slot_frame", view.slot_frame),
        "press_points": np.concatenate(
            [_pose_values(f"press_points[{i}]", p) for i, p in enumerate(view.press_points)] or [np.zeros(0)]),
        "latches_clicked": np.array([1.0 if c else 0.0 for c in view.latches_clicked], dtype=np.float64),
    }
    data = np.concatenate([values[label] for label, _ in FIELDS])
    bad = np.argwhere(~np.isfinite(data))
    if bad.size:
        raise ExpertViewError(f"expert view: non-finite value at data[{int(bad[0][0])}]")
    dims = tuple(ArrayDim(label, values[label].size // stride, stride) for label, stride in FIELDS)
    return Float64ArrayFields(dims=dims, data=data, data_offset=0)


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


def decode_expert_view(msg: Any) -> ExpertView:
    """Decode a Float64MultiArray-like view (``layout.dim[i].label/size/stride``, ``layout.data_offset``, ``data``).

    Raises:
        ExpertViewError: naming the field that does not match the layout.
    """
    fields = _fields(msg)
    return ExpertView(
        stamp_s=float(fields["stamp"][0, 0]),
        part_pose=_pose("part_pose", fields["part_pose"][0]),
        part_held=_flags("part_held", fields["part_held"][0])[0],
        part_goal_pose=_pose("part_goal_pose", fields["part_goal_pose"][0]),
        slot_frame=_pose("slot_frame", fields["slot_frame"][0]),
        press_points=tuple(_pose(f"press_points[{i}]", row) for i, row in enumerate(fields["press_points"])),
        latches_clicked=_flags("latches_clicked", fields["latches_clicked"][:, 0]),
    )
