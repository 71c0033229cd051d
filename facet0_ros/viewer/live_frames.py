"""The live viewer's transform tree: Foxglove ``FrameTransforms`` (the SDK's protobuf schema) on one channel.

The bags carry the tree as ``/tf`` and ``/tf_static`` (``tf2_msgs/msg/TFMessage`` CDR); a viewer serves it instead
as :data:`FRAMES`, the SDK's ``foxglove.FrameTransforms`` encoded by the SDK, the moving and the fixed frames on the
one channel. Both come from the same :class:`facet0_ros.viewer.frames.FrameTransform` values
(:class:`facet0_ros.viewer.scene_topics.SceneTopics` with :data:`LIVE_FRAMES`, or a recorded ``/tf`` decoded).
"""
from __future__ import annotations

from typing import Iterable

from foxglove import messages

from facet0_ros.viewer.frames import FrameTransform
from facet0_ros.viewer.scene_topics import BAG_FRAMES, FrameTopics, decode_tf
from facet0_ros.viewer.server import ServedTopic
from msg_schemas.contract import Contract, load_contract

FRAMES = "/viewer/frames"
FRAMES_TYPE = "foxglove.FrameTransforms"  # the SDK's schema name, which the app's 3-D panel recognises


def _frame_transform(transform: FrameTransform, stamp_ns: int) -> messages.FrameTransform:
    x, y, z, w = (float(v) for v in transform.quaternion())
    tx, ty, tz = (float(v) for v in transform.translation)
    return messages.FrameTransform(timestamp=messages.Timestamp(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000),
                                   parent_frame_id=transform.parent, child_frame_id=transform.child,
                                   translation=messages.Vector3(x=tx, y=ty, z=tz),
                                   rotation=messages.Quaternion(x=x, y=y, z=z, w=w))


def encode_stamped(stamped: Iterable[tuple[FrameTransform, int]]) -> bytes:
    """``foxglove.FrameTransforms`` protobuf of (transform, stamp ns) pairs."""
    return messages.FrameTransforms(transforms=[_frame_transform(t, stamp) for t, stamp in stamped]).encode()


def encode_frame_transforms(transforms: Iterable[FrameTransform], stamp_ns: int) -> bytes:
    """``foxglove.FrameTransforms`` protobuf of ``transforms``, all stamped ``stamp_ns``."""
    return encode_stamped((t, stamp_ns) for t in transforms)


def from_tf(data: bytes) -> bytes:
    """A recorded ``/tf`` or ``/tf_static`` message (``tf2_msgs`` CDR) as ``foxglove.FrameTransforms``."""
    return encode_stamped(decode_tf(data))


LIVE_FRAMES = FrameTopics(FRAMES, FRAMES, encode_frame_transforms)
RECORDED_FRAMES = BAG_FRAMES.topics  # what a served bag's frames are read from


def live_bag_topics(contract: Contract | None = None) -> tuple[ServedTopic, ...]:
    """What a viewer serves of the contract's ``bag_topics``: the scene, the plan and the force as they are, the
    tree as :data:`FRAMES` instead of ``/tf`` and ``/tf_static`` (one representation, so the 3-D panel never gets a
    frame twice)."""
    specs = (contract or load_contract()).bag_topics
    return (*(ServedTopic(s.name, s.type) for s in specs if s.name not in RECORDED_FRAMES),
            ServedTopic(FRAMES, FRAMES_TYPE))
