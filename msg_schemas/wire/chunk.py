"""Action–wrench chunks (H, 13) and 7-D safety targets <-> trajectory_msgs/JointTrajectory fields, per the contract.

Chunk: ``joint_names`` = the contract's 13 columns, ``points[i].positions`` = row i,
``points[i].time_from_start`` = i * row_period_s. Safety target: ``joint_names`` = the 7 executable
columns, one point at time 0. Every decode checks names, shape, timing and finiteness and raises
:class:`ChunkError` naming the field.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from msg_schemas.contract import ChunkLayout, load_contract
from msg_schemas.wire.fields import TrajectoryFields

# Tolerance on time_from_start against i * row_period_s: Duration has 1 ns resolution.
COARSE_CHUNK = "/policy/coarse_chunk"  # coarse_policy -> refinement_expert
REFINED_CHUNK = "/policy/refined_chunk"  # refinement_expert -> safety_operator
_TIME_TOLERANCE_S = 1e-6


class ChunkError(ValueError):
    """A chunk or target that does not match the contract's layout."""


def _layout(layout: ChunkLayout | None) -> ChunkLayout:
    return layout or load_contract().chunk_layout


def _seconds(duration: Any) -> float:
    return duration.sec + duration.nanosec * 1e-9


def _check_array(name: str, values: np.ndarray, shape: tuple[int | None, ...]) -> np.ndarray:
    array = np.asarray(values, dtype=np.float64)
    if array.ndim != len(shape) or any(n is not None and n != m for n, m in zip(shape, array.shape)):
        wanted = tuple("H" if n is None else n for n in shape)
        raise ChunkError(f"{name}: shape {array.shape}, expected {wanted}")
    bad = np.argwhere(~np.isfinite(array))
    if bad.size:
        index = tuple(int(i) for i in bad[0])
        raise ChunkError(f"{name}: non-finite value {array[index]} at index {index}")
    return array


def _fields(names: tuple[str, ...], rows: np.ndarray, period_s: float, frame_id: str) -> TrajectoryFields:
    times = tuple(int(round(i * period_s * 1e9)) for i in range(rows.shape[0]))
    return TrajectoryFields(frame_id=frame_id, joint_names=names, positions=rows.copy(), time_from_start_ns=times)


def _rows(msg: Any, names: tuple[str, ...], period_s: float, what: str) -> np.ndarray:
    if tuple(msg.joint_names) != names:
        raise ChunkError(f"{what}.joint_names: {list(msg.joint_names)}, expected {list(names)}")
    if not msg.points:
        raise ChunkError(f"{what}.points: empty, expected at least one row")
    for i, point in enumerate(msg.points):
        if len(point.positions) != len(names):
            raise ChunkError(f"{what}.points[{i}].positions: length {len(point.positions)}, expected {len(names)}")
        got = _seconds(point.time_from_start)
        if abs(got - i * period_s) > _TIME_TOLERANCE_S:
            raise ChunkError(
                f"{what}.points[{i}].time_from_start: {got:.9f} s, expected {i * period_s:.9f} s"
            )
    rows = np.array([point.positions for point in msg.points], dtype=np.float64)
    return _check_array(f"{what}.points[].positions", rows, (None, len(names)))


def encode_chunk(chunk: np.ndarray, layout: ChunkLayout | None = None) -> TrajectoryFields:
    """Encode an action–wrench chunk.

    Args:
        chunk: (H, 13) rows [x y z m, rx ry rz rad, gripper [0,1] | fx fy fz N, tx ty tz N·m],
            H = the contract horizon.
        layout: the chunk layout (the contract's by default).
    """
    layout = _layout(layout)
    rows = _check_array("chunk", chunk, (layout.horizon, len(layout.columns)))
    return _fields(layout.columns, rows, layout.row_period_s, layout.frame)


def decode_chunk(msg: Any, layout: ChunkLayout | None = None) -> np.ndarray:
    """Decode a JointTrajectory-like chunk: (H, 13) float64, validated against the layout."""
    layout = _layout(layout)
    rows = _rows(msg, layout.columns, layout.row_period_s, "chunk")
    if rows.shape[0] != layout.horizon:
        raise ChunkError(f"chunk.points: {rows.shape[0]} rows, expected horizon {layout.horizon}")
    return rows


def encode_target(target: np.ndarray, layout: ChunkLayout | None = None) -> TrajectoryFields:
    """Encode the 7-D safety target [x y z m, rx ry rz rad, gripper [0,1]] as a one-point trajectory."""
    layout = _layout(layout)
    names = layout.columns[: layout.executable_columns]
    row = _check_array("target", target, (len(names),))
    return _fields(names, row[None, :], layout.row_period_s, layout.frame)


def decode_target(msg: Any, layout: ChunkLayout | None = None) -> np.ndarray:
    """Decode a JointTrajectory-like safety target: (7,) float64."""
    layout = _layout(layout)
    rows = _rows(msg, layout.columns[: layout.executable_columns], layout.row_period_s, "target")
    if rows.shape[0] != 1:
        raise ChunkError(f"target.points: {rows.shape[0]} points, expected exactly 1")
    return rows[0]
