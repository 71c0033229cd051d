"""The action–wrench chunk layout (H x 13 on the 15 Hz data timeline) and pure helpers on chunks.

A row is ``[x y z rx ry rz gripper | fx fy fz tx ty tz]``: a 7-D Cartesian target (TCP position m
and rotation vector rad in the base frame, gripper opening fraction [0 closed, 1 open]) and the
wrench the F/T sensor is expected to measure one step after it (N, N·m, environment on tool, tool
frame). Only the first seven columns are ever executed. The topic contract
(``msg_schemas/topics.yaml`` ``chunk_layout``) is the source on the wire; :func:`check_layout`
holds these constants to it (the policy nodes call it at start-up, a test calls it on the file).
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

CHUNK_COLUMNS: tuple[str, ...] = ("x", "y", "z", "rx", "ry", "rz", "gripper", "fx", "fy", "fz", "tx", "ty", "tz")
CHUNK_WIDTH = len(CHUNK_COLUMNS)  # 13
EXECUTABLE_COLUMNS = 7  # [x y z rx ry rz gripper]
WRENCH_COLUMNS = slice(EXECUTABLE_COLUMNS, CHUNK_WIDTH)  # [fx fy fz tx ty tz]
HORIZON = 50  # H, rows per chunk
DATA_RATE_HZ = 15.0  # the data timeline
ROW_PERIOD_S = 1.0 / DATA_RATE_HZ  # s between chunk rows
_PERIOD_TOLERANCE_S = 1e-9  # the contract writes the period with 10 decimals


def check_layout(columns: Sequence[str], executable_columns: int, horizon: int, row_period_s: float) -> None:
    """ValueError naming the first field of a chunk layout (e.g. the contract's) that differs from these constants.

    Args:
        columns: the column names, in order.
        executable_columns: how many leading columns are executed.
        horizon: rows per chunk.
        row_period_s: s between rows.
    """
    expected = (
        ("columns", tuple(columns), CHUNK_COLUMNS),
        ("executable_columns", executable_columns, EXECUTABLE_COLUMNS),
        ("horizon", horizon, HORIZON),
    )
    for name, got, want in expected:
        if got != want:
            raise ValueError(f"chunk_layout.{name} = {got!r}, the policy interface fixes it to {want!r}")
    if not abs(row_period_s - ROW_PERIOD_S) <= _PERIOD_TOLERANCE_S:
        raise ValueError(f"chunk_layout.row_period_s = {row_period_s} s, the policy interface fixes it to "
                         f"{ROW_PERIOD_S} s (1 / {DATA_RATE_HZ} Hz)")


def check_chunk(chunk: np.ndarray, horizon: int = HORIZON) -> np.ndarray:
    """``chunk`` as (horizon, 13) float64 with finite values, else ValueError naming what is wrong.

    Args:
        chunk: the chunk a policy returned.
        horizon: H, the rows expected.
    """
    array = np.asarray(chunk, dtype=np.float64)
    if array.shape != (horizon, CHUNK_WIDTH):
        raise ValueError(f"chunk: shape {array.shape}, expected ({horizon}, {CHUNK_WIDTH})")
    if not np.all(np.isfinite(array)):
        row, column = (int(i) for i in np.argwhere(~np.isfinite(array))[0])
        raise ValueError(f"chunk: non-finite value at row {row}, column {column} ({CHUNK_COLUMNS[column]})")
    return array


def advance_chunk(chunk: np.ndarray, rows: int) -> np.ndarray:
    """A new chunk with its first ``rows`` rows (already elapsed) dropped and the last row repeated to keep H rows.

    Args:
        chunk: (H, 13).
        rows: elapsed rows, [0, H - 1].
    """
    horizon = chunk.shape[0]
    if not 0 <= rows < horizon:
        raise ValueError(f"advance_chunk: rows = {rows}, allowed [0, {horizon - 1}]")
    return np.concatenate([chunk[rows:], np.repeat(chunk[-1:], rows, axis=0)])


def elapsed_rows(chunk_stamp_s: float, now_s: float, row_period_s: float = ROW_PERIOD_S) -> int:
    """Rows of a chunk stamped ``chunk_stamp_s`` whose due time has passed at ``now_s`` (>= 0; a row due exactly now
    counts).

    Args:
        chunk_stamp_s: s, the due time of row 0.
        now_s: s, on the same clock.
        row_period_s: s between rows.
    """
    return max(0, math.floor((now_s - chunk_stamp_s) / row_period_s + 1e-6))
