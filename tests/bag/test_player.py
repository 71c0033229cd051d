"""Replay: bytes reproduced exactly, recorded timing kept (and scaled), /clock monotonic, filters."""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import WrenchStamped
from rosgraph_msgs.msg import Clock
from samples import sample_message
from std_msgs.msg import String

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.errors import BagError
from facet0_ros.bag.metadata import TopicInfo
from facet0_ros.bag.player import Player, PlayerConfig
from facet0_ros.bag.writer import BagWriter
from facet0_ros.plumbing.qos import profile, qos_to_dict
from msg_schemas.contract import load_contract

# Irregular gaps (s) between recorded messages: the replay must reproduce each of them.
GAPS_S = (0.05, 0.12, 0.03, 0.2, 0.08, 0.15, 0.05, 0.1, 0.25, 0.06)
START_NS = 1_700_000_000_000_000_000


def write_timed_bag(bag_dir: Path) -> tuple[list[bytes], list[int]]:
    """A bag with /ft/wrench samples at the log times START + cumsum(GAPS_S) and a /chatter string."""
    spec = load_contract().topic("/ft/wrench")
    stamps = [START_NS + int(t * 1e9) for t in np.concatenate([[0.0], np.cumsum(GAPS_S)])]
    payloads = [serialize(sample_message(spec.type, seed)) for seed in range(len(stamps))]
    with BagWriter(bag_dir) as writer:
        writer.add_topic(TopicInfo(spec.name, spec.type, offered_qos_profiles=(qos_to_dict(profile(spec.qos)),)))
        writer.add_topic(TopicInfo("/chatter", "std_msgs/msg/String"))
        for stamp, data in zip(stamps, payloads):
            writer.write(spec.name, data, stamp)
        writer.write("/chatter", serialize(String(data="hello")), stamps[3])
    return payloads, stamps


def replay(ros, bag_dir: Path, config: PlayerConfig, topic: str = "/ft/wrench", msg_type: type | None = None):
    """Play the bag into a raw subscription; (bytes, receive times s, /clock ns list, result)."""
    received, times, clock = [], [], []

    def on_message(data: bytes) -> None:
        received.append(data)
        times.append(time.monotonic())

    ros.probe.create_subscription(msg_type or WrenchStamped, topic, on_message, 100, raw=True)
    ros.probe.create_subscription(Clock, "/clock", lambda m: clock.append(m.clock.sec * 10**9 + m.clock.nanosec), 100)
    player = Player(ros.add(rclpy.create_node("player", context=ros.context)), bag_dir, config)
    results = []
    thread = threading.Thread(target=lambda: results.append(player.play()))
    try:
        assert ros.spin_until(lambda: player.wait_for_subscribers(1, timeout_s=0.0), 5.0)
        thread.start()
        assert ros.spin_until(lambda: not thread.is_alive(), 30.0)
        ros.spin_for(0.2)
    finally:
        player.stop()
        if thread.is_alive() or thread.ident:
            thread.join()
        player.close()
    return received, np.array(times), clock, results[0]


@pytest.mark.parametrize("rate", [1.0, 2.0])
def test_replay_reproduces_bytes_and_scaled_intervals(ros, tmp_path: Path, rate: float) -> None:
    payloads, _ = write_timed_bag(tmp_path / "bag")
    received, times, clock, result = replay(
        ros, tmp_path / "bag", PlayerConfig(rate=rate, clock_hz=100.0, topics=("/ft/wrench",))
    )
    assert received == payloads
    intervals = np.diff(times)
    expected = np.array(GAPS_S) / rate
    # Shared, noisy machine: the typical interval within 15 ms, the whole span within 10 %.
    assert np.median(np.abs(intervals - expected)) < 0.015
    assert abs((times[-1] - times[0]) - expected.sum()) < 0.1 * expected.sum()
    assert result.published["/ft/wrench"] == len(payloads)
    assert len(clock) > 10 and all(np.diff(clock) > 0)
    assert clock[0] >= START_NS and clock[-1] <= START_NS + int(sum(GAPS_S) * 1e9) + int(0.1e9)


def test_start_offset_filter_and_remap(ros, tmp_path: Path) -> None:
    payloads, _ = write_timed_bag(tmp_path / "bag")
    offset = sum(GAPS_S[:4])  # the first five samples lie before it (the fifth exactly at it)
    config = PlayerConfig(
        rate=4.0, topics=("/ft/wrench",), remap={"/ft/wrench": "/replayed/wrench"}, start_offset_s=offset - 1e-3
    )
    received, _, _, result = replay(ros, tmp_path / "bag", config, topic="/replayed/wrench")
    assert received == payloads[4:]
    assert result.published == {"/replayed/wrench": len(payloads) - 4}


def test_unknown_topic_and_foreign_contract_version_are_refused(ros, tmp_path: Path) -> None:
    write_timed_bag(tmp_path / "bag")
    with pytest.raises(BagError, match="/nope not in bag"):
        Player(ros.context, tmp_path / "bag", PlayerConfig(topics=("/nope",)))
    with BagWriter(tmp_path / "old", custom_data={"facet0_contract_version": "0"}) as writer:
        writer.add_topic(TopicInfo("/chatter", "std_msgs/msg/String"))
    with pytest.raises(BagError, match="contract version 0"):
        Player(ros.context, tmp_path / "old")
