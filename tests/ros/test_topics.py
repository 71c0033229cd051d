"""Contract-built endpoints: every topic's type imports and QoS builds; pub/sub round trips through the helpers."""
from __future__ import annotations

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.lifecycle import LifecycleNode, LifecyclePublisher
from rclpy.qos import DurabilityPolicy
from std_msgs.msg import String

from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import DiagnosticsPublisher, RateMonitor
from facet0_ros.plumbing.qos import profile
from msg_schemas.contract import load_contract

CONTRACT = load_contract()


@pytest.mark.parametrize("name", CONTRACT.topic_names())
def test_every_contract_topic_builds_a_publisher_and_subscription(ros, name: str) -> None:
    node = ros.add(rclpy.create_node("endpoint_check", context=ros.context))
    publisher = topics.create_publisher(node, name)
    subscription = topics.create_subscription(node, name, lambda msg: None)
    spec = CONTRACT.topic(name)
    assert publisher.msg_type is spec.msg_class() is subscription.msg_type
    assert publisher.qos_profile.depth == spec.qos.depth
    assert publisher.topic_name == name


def test_lifecycle_node_gets_managed_publishers(ros) -> None:
    node = ros.add(LifecycleNode("managed_check", context=ros.context))
    assert isinstance(topics.create_publisher(node, "/ft/wrench"), LifecyclePublisher)
    assert not isinstance(topics.create_publisher(node, "/diagnostics", managed=False), LifecyclePublisher)


class _QuietLifecycleNode(topics.WithoutQosEventHandlers, LifecycleNode):
    """A lifecycle node built as the cell's are."""


def test_the_cells_nodes_carry_no_qos_event_handlers_and_still_deliver(ros) -> None:
    plain = ros.add(LifecycleNode("default_events", context=ros.context))
    topics.create_publisher(plain, "/ft/wrench")
    assert list(plain.waitables)  # rclpy's default: handlers in every wait of the executor
    quiet = ros.add(_QuietLifecycleNode("quiet_events", context=ros.context))
    publisher = topics.create_publisher(quiet, "/ft/wrench")
    received: list = []
    topics.create_subscription(quiet, "/ft/wrench", received.append)
    topics.create_publisher(quiet, "/diagnostics", managed=False)
    assert isinstance(publisher, LifecyclePublisher)
    assert list(quiet.waitables) == []  # /parameter_events' publisher included
    quiet.trigger_configure()
    quiet.trigger_activate()
    assert ros.spin_until(lambda: publisher.get_subscription_count() > 0)
    msg = WrenchStamped()
    msg.header.frame_id, msg.wrench.force.z = "ft_sensor", -3.0
    publisher.publish(msg)
    assert ros.spin_until(lambda: received) and received[0].wrench.force.z == -3.0


def test_unknown_topic_names_the_contract() -> None:
    with pytest.raises(KeyError, match="/ft/wrenchh.*topics.yaml"):
        topics.topic_spec("/ft/wrenchh")


def test_wrench_round_trip(ros) -> None:
    received = ros.collect("/ft/wrench")
    assert ros.wait_for_subscribers("/ft/wrench")
    msg = WrenchStamped()
    msg.header.frame_id = "ft_sensor"
    msg.wrench.force.z = -12.5
    ros.publish("/ft/wrench", msg)
    assert ros.spin_until(lambda: received)
    assert received[0].wrench.force.z == -12.5 and received[0].header.frame_id == "ft_sensor"


def test_latched_instruction_reaches_a_late_subscriber(ros) -> None:
    assert profile(CONTRACT.topic("/task/instruction").qos).durability == DurabilityPolicy.TRANSIENT_LOCAL
    ros.publish("/task/instruction", String(data="pick up the RAM and install it"))
    late = ros.collect("/task/instruction")
    assert ros.spin_until(lambda: late)
    assert late[0].data == "pick up the RAM and install it"


def test_trigger_service_from_the_contract(ros) -> None:
    server = ros.add(rclpy.create_node("ft_driver", context=ros.context))

    def tare(request, response):
        response.success, response.message = True, "tared"
        return response

    topics.create_service(server, "/ft_driver/tare", tare)
    client = topics.create_client(ros.probe, "/ft_driver/tare")
    assert ros.spin_until(client.service_is_ready)
    future = client.call_async(client.srv_type.Request())
    assert ros.spin_until(future.done)
    assert future.result().success and future.result().message == "tared"


def test_diagnostics_publisher_reports_rate_and_staleness(ros) -> None:
    node = ros.add(rclpy.create_node("diag_check", context=ros.context))
    monitor = RateMonitor(100.0, input_max_age_s={"/arm/effort_command": 0.05})
    for i in range(101):
        monitor.tick(i * 0.01)
    diagnostics = DiagnosticsPublisher(node, monitor, extra=lambda: {"rejected_commands": 3})
    received: list[DiagnosticArray] = ros.collect("/diagnostics")
    assert ros.spin_until(lambda: diagnostics.subscription_count() >= 1)
    diagnostics.publish()
    assert ros.spin_until(lambda: received)
    status = received[0].status[0]
    values = {kv.key: kv.value for kv in status.values}
    assert status.name == "diag_check" and float(values["rate_hz"]) == pytest.approx(100.0)
    assert values["rejected_commands"] == "3" and values["input_staleness_s./arm/effort_command"] == "inf"
    assert status.level == status.WARN and "/arm/effort_command" in status.message
