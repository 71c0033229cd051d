"""Publishers, subscriptions and services built from the topic contract, so nodes never spell a type or QoS."""
from __future__ import annotations

from typing import Any, Callable

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNode

from facet0_ros.plumbing.message_guard import guard
from facet0_ros.plumbing.qos import profile
from msg_schemas.contract import Contract, TopicSpec, import_message_type, load_contract


class WithoutQosEventHandlers:
    """A mixin for the cell's nodes (before Node or LifecycleNode in the bases): their publishers and subscriptions,
    /parameter_events' included, get no QoS event handlers unless a caller passes ``event_callbacks``.

    rclpy gives every publisher and subscription default handlers that warn of a peer with incompatible QoS; each is
    a waitable in every wait of the executor (170 in the lockstep cell: about 40 % of its wall time, 18-20 ms per
    control period with them against 11-12 ms without, bench_cell). The cell's endpoints all take their QoS from the
    contract, so an incompatibility can only involve an outside tool, and the tool's own default handlers report it
    (ros2 topic, facet0 topic).
    """

    def create_publisher(self, *args: Any, event_callbacks: Any = None, **kwargs: Any) -> Any:
        return super().create_publisher(
            *args, event_callbacks=event_callbacks or PublisherEventCallbacks(use_default_callbacks=False), **kwargs)

    def create_lifecycle_publisher(self, *args: Any, event_callbacks: Any = None, **kwargs: Any) -> Any:
        """(On a LifecycleNode only: rclpy's calls Node.create_publisher, past the override above.)"""
        return super().create_lifecycle_publisher(
            *args, event_callbacks=event_callbacks or PublisherEventCallbacks(use_default_callbacks=False), **kwargs)

    def create_subscription(self, *args: Any, event_callbacks: Any = None, **kwargs: Any) -> Any:
        return super().create_subscription(
            *args, event_callbacks=event_callbacks or SubscriptionEventCallbacks(use_default_callbacks=False),
            **kwargs)


def topic_spec(topic_name: str, contract: Contract | None = None) -> TopicSpec:
    """The contract's record of ``topic_name`` (KeyError naming the contract file if absent)."""
    return (contract or load_contract()).topic(topic_name)


def create_publisher(
    node: Any, topic_name: str, *, managed: bool | None = None, contract: Contract | None = None
) -> Any:
    """A publisher on ``topic_name`` with the contract's type and QoS.

    Args:
        node: an rclpy Node or LifecycleNode.
        topic_name: absolute name as in the contract.
        managed: a lifecycle publisher (publishes only while the node is active); by default
            True on a LifecycleNode, False on a plain Node.
    """
    spec = topic_spec(topic_name, contract)
    if managed is None:
        managed = isinstance(node, LifecycleNode)
    factory = node.create_lifecycle_publisher if managed else node.create_publisher
    return factory(spec.msg_class(), spec.name, profile(spec.qos))


def create_subscription(
    node: Any, topic_name: str, callback: Callable[[Any], None], *, contract: Contract | None = None,
    latest_only: bool = False,
) -> Any:
    """A subscription to ``topic_name`` with the contract's type and QoS; a message that breaks the contract,
    or that ``callback`` raises on, is logged, counted and dropped (:mod:`facet0_ros.plumbing.message_guard`).

    Args:
        latest_only: keep only the newest sample in this subscription's queue (depth 1; the rest of the
            QoS is the contract's): a loop paced by the topic that was stalled steps once on the freshest
            sample when it resumes, not once per sample of the backlog.
    """
    spec = topic_spec(topic_name, contract)
    qos = profile(spec.qos)
    if latest_only:
        qos.depth = 1
    return node.create_subscription(spec.msg_class(), spec.name, guard(node, spec, callback), qos)


def _service_type(service_name: str, contract: Contract | None) -> type:
    for entry in (contract or load_contract()).services:
        if entry["name"] == service_name:
            return import_message_type(entry["type"])
    raise KeyError(f"service {service_name!r} is not in the contract")


def create_service(
    node: Any, service_name: str, callback: Callable[[Any, Any], Any], *, contract: Contract | None = None
) -> Any:
    """A service server for ``service_name`` with the contract's type."""
    return node.create_service(_service_type(service_name, contract), service_name, callback)


def create_client(node: Any, service_name: str, *, contract: Contract | None = None) -> Any:
    """A service client for ``service_name`` with the contract's type."""
    return node.create_client(_service_type(service_name, contract), service_name)
