"""Chunk codec: (H, 13) chunks and 7-D targets round-trip exactly through JointTrajectory; bad data is named."""
from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory

from facet0_ros.plumbing.messages import to_msg
from msg_schemas.contract import load_contract
from msg_schemas.wire import (
    ChunkError,
    decode_chunk,
    decode_target,
    encode_chunk,
    encode_target,
)

LAYOUT = load_contract().chunk_layout


def random_chunk(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=(LAYOUT.horizon, len(LAYOUT.columns)))


def test_chunk_round_trip_is_exact_through_serialization() -> None:
    chunk = random_chunk()
    wire = serialize_message(to_msg(encode_chunk(chunk)))
    decoded = decode_chunk(deserialize_message(wire, JointTrajectory))
    assert decoded.dtype == np.float64 and np.array_equal(decoded, chunk)


def test_chunk_message_follows_the_layout() -> None:
    msg = to_msg(encode_chunk(random_chunk()))
    assert msg.joint_names == list(LAYOUT.columns) and msg.header.frame_id == "base_link"
    last = msg.points[-1].time_from_start
    assert last.sec + last.nanosec * 1e-9 == pytest.approx((LAYOUT.horizon - 1) * LAYOUT.row_period_s, abs=1e-9)


@pytest.mark.parametrize("shape", [(LAYOUT.horizon, 12), (LAYOUT.horizon - 1, 13), (13,), (2, 50, 13)])
def test_bad_chunk_shape_rejected(shape: tuple[int, ...]) -> None:
    with pytest.raises(ChunkError, match=r"chunk: shape"):
        to_msg(encode_chunk(np.zeros(shape)))


def test_non_finite_chunk_rejected_with_its_index() -> None:
    chunk = random_chunk()
    chunk[3, 8] = np.nan
    with pytest.raises(ChunkError, match=r"chunk: non-finite value nan at index \(3, 8\)"):
        to_msg(encode_chunk(chunk))


def test_decode_rejects_wrong_names_lengths_and_timing() -> None:
    msg = to_msg(encode_chunk(random_chunk()))
    msg.joint_names = msg.joint_names[:12]
    with pytest.raises(ChunkError, match="chunk.joint_names"):
        decode_chunk(msg)
    msg = to_msg(encode_chunk(random_chunk()))
    msg.points[4].positions = msg.points[4].positions[:7]
    with pytest.raises(ChunkError, match=r"chunk.points\[4\].positions: length 7, expected 13"):
        decode_chunk(msg)
    msg = to_msg(encode_chunk(random_chunk()))
    msg.points[2].time_from_start.nanosec += 1_000_000
    with pytest.raises(ChunkError, match=r"chunk.points\[2\].time_from_start"):
        decode_chunk(msg)
    msg = to_msg(encode_chunk(random_chunk()))
    msg.points = msg.points[:10]
    with pytest.raises(ChunkError, match="10 rows, expected horizon 50"):
        decode_chunk(msg)


def test_target_round_trip_and_validation() -> None:
    target = np.array([0.5, -0.1, 0.2, np.pi, 0.0, 0.1, 1.0])
    msg = to_msg(encode_target(target))
    assert msg.joint_names == list(LAYOUT.columns[:7]) and len(msg.points) == 1
    assert np.array_equal(decode_target(deserialize_message(serialize_message(msg), JointTrajectory)), target)
    with pytest.raises(ChunkError, match=r"target: shape \(13,\), expected \(7,\)"):
        to_msg(encode_target(np.zeros(13)))
    with pytest.raises(ChunkError, match="target.joint_names"):
        decode_target(to_msg(encode_chunk(random_chunk())))
    msg.points[0].positions[2] = float("inf")
    with pytest.raises(ChunkError, match="target.points"):
        decode_target(msg)
