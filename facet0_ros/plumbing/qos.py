"""QoS profiles for rclpy: the contract's named profiles, rosbag2's offered-profile dicts, replay and graph QoS.

Shared by the bag tools, the topic tools and :mod:`facet0_ros.plumbing.topics`. rclpy is imported by the
functions that build a profile, so the light bag reader can use the dict helpers without it.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping, Sequence

from msg_schemas.contract import QosSpec

# rmw's "infinite" duration as rosbag2 writes it: RMW_DURATION_INFINITE = INT64_MAX ns.
INFINITE_DURATION = {"sec": 9223372036, "nsec": 854775807}


def profile(spec: QosSpec) -> Any:
    """The ``rclpy.qos.QoSProfile`` of a contract profile."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415 (the light bag reader uses the dict helpers without rclpy)

    return QoSProfile(
        reliability=ReliabilityPolicy[spec.reliability.upper()],
        durability=DurabilityPolicy[spec.durability.upper()],
        history=HistoryPolicy[spec.history.upper()],
        depth=spec.depth,
    )


def _duration_dict(duration: Any) -> dict[str, int]:
    nanoseconds = int(duration.nanoseconds)
    if nanoseconds <= 0 or nanoseconds >= 9223372036854775807:
        return dict(INFINITE_DURATION)
    return {"sec": nanoseconds // 1_000_000_000, "nsec": nanoseconds % 1_000_000_000}


def qos_to_dict(qos: Any) -> dict[str, Any]:
    """One ``rclpy.qos.QoSProfile`` as a rosbag2 v9 ``offered_qos_profiles`` entry."""
    return {
        "history": qos.history.name.lower(),
        "depth": int(qos.depth),
        "reliability": qos.reliability.name.lower(),
        "durability": qos.durability.name.lower(),
        "deadline": _duration_dict(qos.deadline),
        "lifespan": _duration_dict(qos.lifespan),
        "liveliness": qos.liveliness.name.lower(),
        "liveliness_lease_duration": _duration_dict(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(qos.avoid_ros_namespace_conventions),
    }


def _policy(enum: Any, value: Any, fallback: str) -> Any:
    """A policy from its v9 name ('reliable') or v8 integer; unknown/system_default -> fallback."""
    try:
        member = enum(value) if isinstance(value, int) else enum[str(value).upper()]
    except (KeyError, ValueError):
        return enum[fallback]
    return enum[fallback] if member.name in ("UNKNOWN", "SYSTEM_DEFAULT") else member


def replay_qos(profiles: Iterable[Mapping[str, Any]], default_depth: int = 10) -> Any:
    """The QoS a replay publisher offers, adapted from the recorded publishers' profiles.

    Reliable only if every recorded publisher was reliable (a reliable offer would not reach a
    best-effort-only audience otherwise, and vice versa); transient-local only if all were; keep-last
    with the recorded depth, or ``default_depth`` where the graph reported none.
    """
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: PLC0415 (the light bag reader uses the dict helpers without rclpy)

    profiles = list(profiles)
    if not profiles:
        return QoSProfile(depth=default_depth)
    reliabilities = {_policy(ReliabilityPolicy, p.get("reliability"), "RELIABLE") for p in profiles}
    durabilities = {_policy(DurabilityPolicy, p.get("durability"), "VOLATILE") for p in profiles}
    depth = max(int(p.get("depth") or 0) for p in profiles) or default_depth
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE
        if reliabilities == {ReliabilityPolicy.RELIABLE}
        else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if durabilities == {DurabilityPolicy.TRANSIENT_LOCAL}
        else DurabilityPolicy.VOLATILE,
    )


def subscription_qos_for_publishers(endpoints: Sequence[Any], depth: int) -> Any:
    """A subscription QoS compatible with every publisher endpoint seen on the graph.

    Args:
        endpoints: ``rclpy`` TopicEndpointInfo of the topic's publishers.
        depth: the subscription's keep-last depth (the graph does not report publishers' depths).
    """
    qos = replay_qos([qos_to_dict(e.qos_profile) for e in endpoints], default_depth=depth)
    qos.depth = depth
    return qos
