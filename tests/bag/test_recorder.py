"""The recorder on a live graph: every contract type round-trips, its bytes are the plain loop's sink's, and
`rosbags` reads the bag."""
from __future__ import annotations

from pathlib import Path

import rclpy
import yaml
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.typesys import Stores, get_typestore
from samples import sample_message
from std_msgs.msg import String

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.definitions import DEFINITION_DELIMITER
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.recorder import Recorder, TopicSelection, TopicStats
from msg_schemas.contract import load_contract

MESSAGES_PER_TOPIC = 3


def record_contract_topics(ros, bag_dir: Path) -> dict[str, list]:
    """Record every contract topic while the probe publishes MESSAGES_PER_TOPIC samples on each."""
    contract = load_contract()
    recorder = Recorder(ros.add(rclpy.create_node("recorder", context=ros.context)), None, bag_dir)
    recorder.start()
    try:
        for spec in contract.topics:
            assert ros.wait_for_subscribers(spec.name), f"recorder never matched {spec.name}"
        sent = {
            spec.name: [sample_message(spec.type, seed) for seed in range(MESSAGES_PER_TOPIC)]
            for spec in contract.topics
        }
        for name, messages in sent.items():
            for msg in messages:
                ros.publish(name, msg)
        total = MESSAGES_PER_TOPIC * len(sent)
        assert ros.spin_until(lambda: sum(s.received for s in recorder.stats.values()) >= total, 10.0)
    finally:
        stats = recorder.stop()
    assert {name: (s.received, s.written, s.dropped) for name, s in stats.items()} == {
        name: (MESSAGES_PER_TOPIC, MESSAGES_PER_TOPIC, 0) for name in sent
    }
    return sent


def test_every_contract_type_round_trips_field_for_field(ros, tmp_path: Path) -> None:
    sent = record_contract_topics(ros, tmp_path / "bag")
    reader = BagReader(tmp_path / "bag")
    assert reader.indexed
    received: dict[str, list] = {}
    for message, decoded in reader.decoded():
        received.setdefault(message.topic, []).append(decoded)
    assert received == sent
    wire = {name: [m.data for m in reader.messages([name])] for name in sent}
    assert wire == {name: [serialize(msg) for msg in msgs] for name, msgs in sent.items()}  # what the sink writes
    topics = reader.topics()
    contract = load_contract()
    for spec in contract.topics:
        assert topics[spec.name].type == spec.type
        assert topics[spec.name].message_count == MESSAGES_PER_TOPIC
        assert topics[spec.name].type_description_hash.startswith("RIHS01_")
        (offered,) = topics[spec.name].offered_qos_profiles
        assert (offered["reliability"], offered["durability"], offered["depth"]) == (
            spec.qos.reliability, spec.qos.durability, spec.qos.depth
        )


def test_recorder_bag_is_read_by_rosbags_with_definitions_from_the_bag(ros, tmp_path: Path) -> None:
    sent = record_contract_topics(ros, tmp_path / "bag")
    raw = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert (raw["version"], raw["storage_identifier"], raw["ros_distro"]) == (9, "mcap", "jazzy")
    assert raw["message_count"] == MESSAGES_PER_TOPIC * len(sent)

    with Rosbag2Reader(tmp_path / "bag") as bag:
        assert bag.message_count == MESSAGES_PER_TOPIC * len(sent)
        assert {c.topic: c.msgcount for c in bag.connections} == {name: MESSAGES_PER_TOPIC for name in sent}
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in bag.connections}
        assert qos["/task/instruction"].durability.name == "TRANSIENT_LOCAL"
        assert qos["/camera/wrist/image_raw"].depth == 5

    # An empty default typestore: every type must come from the definitions stored in the bag.
    with AnyReader([tmp_path / "bag"], default_typestore=get_typestore(Stores.EMPTY)) as bag:
        image_def = next(c for c in bag.connections if c.msgtype == "sensor_msgs/msg/Image").msgdef.data
        assert f"{DEFINITION_DELIMITER}\nMSG: std_msgs/msg/Header\n" in image_def
        decoded: dict[str, list] = {}
        for connection, _, data in bag.messages():
            decoded.setdefault(connection.topic, []).append(bag.deserialize(data, connection.msgtype))
    wrench = decoded["/ft/wrench"][1]
    assert wrench.wrench.force.x == sent["/ft/wrench"][1].wrench.force.x
    assert bytes(decoded["/camera/wrist/image_raw"][2].data) == bytes(sent["/camera/wrist/image_raw"][2].data)
    assert [d.data for d in decoded["/task/instruction"]] == [m.data for m in sent["/task/instruction"]]
    assert {name: len(v) for name, v in decoded.items()} == {name: MESSAGES_PER_TOPIC for name in sent}


def test_regex_selection_discovers_graph_topics_with_their_publishers_qos(ros, tmp_path: Path) -> None:
    best_effort = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    matched = ros.probe.create_publisher(String, "/extra/status", best_effort)
    ignored = ros.probe.create_publisher(String, "/other/status", 10)
    recorder = Recorder(
        ros.add(rclpy.create_node("recorder", context=ros.context)), TopicSelection(regex="^/extra/"), tmp_path / "bag"
    )
    recorder.start()
    try:
        assert ros.spin_until(lambda: matched.get_subscription_count() == 1, 10.0)
        ros.spin_for(0.5)
        for i in range(5):
            matched.publish(String(data=f"m{i}"))
            ignored.publish(String(data="x"))
        assert ros.spin_until(lambda: recorder.stats.get("/extra/status", TopicStats()).received == 5, 5.0)
    finally:
        stats = recorder.stop()
    assert set(stats) == {"/extra/status"} and stats["/extra/status"].written == 5
    (offered,) = BagReader(tmp_path / "bag").topics()["/extra/status"].offered_qos_profiles
    assert offered["reliability"] == "best_effort"
