"""A bag written from rclpy messages published in one thread: how the plain-Python loop records.

Each topic gets its contract type and QoS (as the recorder subscribes them), each message is
serialized by :func:`facet0_ros.bag.cdr.serialize` (the CDR a DDS subscriber would have received, byte
for byte) and logged at the publishing clock's time, so a plain-loop bag has the topics, types, QoS,
stamps and message bytes of a bag the recorder makes of the ROS graph.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.metadata import CONTRACT_VERSION_KEY, BagMetadata, TopicInfo
from facet0_ros.bag.writer import BagWriter, WriterConfig
from facet0_ros.plumbing.qos import profile, qos_to_dict
from msg_schemas.contract import load_contract


class MessageBag:
    """Records rclpy messages of contract topics into a new bag directory.

    Args:
        bag_dir: the bag directory to create (must not exist or be empty).
        topics: the contract topics it records; a message on any other topic is not written.
        custom_data: extra metadata.yaml custom_data pairs (task, seed, mode).
        config: MCAP chunking and compression.
    """

    def __init__(self, bag_dir: Path, topics: Iterable[str], custom_data: Mapping[str, str] | None = None,
                 config: WriterConfig = WriterConfig()) -> None:
        contract = load_contract()
        self.topics = frozenset(topics)
        self._types = {name: contract.topic(name).type for name in self.topics}  # KeyError for an unknown topic
        self._writer = BagWriter(bag_dir, config, {CONTRACT_VERSION_KEY: str(contract.version),
                                                   **(custom_data or {})})
        self.bag_dir = self._writer.bag_dir
        for name in sorted(self.topics):
            spec = contract.topic(name)
            self._writer.add_topic(TopicInfo(name=name, type=spec.type,
                                             offered_qos_profiles=(qos_to_dict(profile(spec.qos)),)))

    def write(self, topic: str, msg: Any, time_s: float) -> None:
        """One message published at ``time_s`` (s, the publishing clock: log and publish time)."""
        if topic in self.topics:
            self._writer.write(topic, serialize(msg, self._types[topic]), round(time_s * 1e9))

    def close(self) -> BagMetadata:
        """Finish the file: summary, index and metadata.yaml."""
        return self._writer.close()

    def abandon(self) -> None:
        """Close without a summary (the episode is being discarded)."""
        self._writer.abandon()
