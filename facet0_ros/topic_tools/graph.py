"""Looking up topics on the live graph: types, QoS to subscribe with, endpoints, contract check."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

from facet0_ros.commands.tooling import ToolError
from facet0_ros.plumbing.qos import profile, subscription_qos_for_publishers
from msg_schemas.contract import Contract, load_contract


def wait_for_type(node: Any, topic: str, timeout_s: float) -> str | None:
    """The type of ``topic`` as the graph reports it, waiting up to ``timeout_s`` for discovery."""
    deadline = time.monotonic() + timeout_s
    while True:
        types = dict(node.get_topic_names_and_types()).get(topic)
        if types:
            return types[0]
        if time.monotonic() >= deadline:
            return None
        time.sleep(0.05)


def resolve_type(node: Any, topic: str, given: str | None, timeout_s: float) -> str:
    """The type to use for ``topic``: given, else the contract's, else the graph's."""
    if given:
        return given
    contract = load_contract()
    if topic in contract.topic_names():
        return contract.topic(topic).type
    found = wait_for_type(node, topic, timeout_s)
    if found is None:
        raise ToolError(
            f"topic {topic} is not in the contract and has no publisher after {timeout_s:g} s; pass its TYPE"
        )
    return found


def subscription_qos(node: Any, topic: str, depth: int = 100) -> Any:
    """The contract's QoS for a contract topic, else one compatible with the graph's publishers."""
    contract = load_contract()
    if topic in contract.topic_names():
        qos = profile(contract.topic(topic).qos)
        qos.depth = max(qos.depth, depth)
        return qos
    return subscription_qos_for_publishers(node.get_publishers_info_by_topic(topic), depth)


@dataclass(frozen=True)
class Mismatch:
    """One way the live graph departs from the contract."""

    topic: str
    kind: str  # "missing", "type", "rate"
    detail: str


def check_against_contract(
    publisher_types: Mapping[str, Iterable[str]],
    measured_hz: Mapping[str, float],
    tolerance: float,
    topics: Iterable[str] | None = None,
    contract: Contract | None = None,
) -> list[Mismatch]:
    """Compare a graph snapshot and measured rates with the contract.

    Args:
        publisher_types: topic -> the type of each of its publishers on the graph.
        measured_hz: topic -> measured receive rate [Hz] (contract topics with rate_hz > 0).
        tolerance: allowed relative rate deviation, e.g. 0.2 for ±20 %.
        topics: the contract topics to check (None: all).
    """
    if not 0.0 < tolerance < 10.0:
        raise ValueError(f"tolerance = {tolerance}, allowed range (0, 10) (relative)")
    contract = contract or load_contract()
    mismatches = []
    for name in contract.topic_names() if topics is None else topics:
        spec = contract.topic(name)
        types = sorted(set(publisher_types.get(name, ())))
        if not types:
            mismatches.append(Mismatch(name, "missing", f"no publisher (expected {spec.publisher})"))
            continue
        if types != [spec.type]:
            mismatches.append(Mismatch(name, "type", f"graph has {', '.join(types)}, contract says {spec.type}"))
            continue
        if spec.rate_hz > 0:
            rate = measured_hz.get(name, 0.0)
            if abs(rate - spec.rate_hz) > tolerance * spec.rate_hz:
                mismatches.append(
                    Mismatch(name, "rate", f"{rate:.1f} Hz measured, contract {spec.rate_hz:g} Hz ±{tolerance:.0%}")
                )
    return mismatches
