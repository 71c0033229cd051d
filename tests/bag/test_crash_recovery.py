"""A recorder killed mid-recording leaves a bag readable up to its last chunk; reindex repairs it."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import yaml
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import Reader as Rosbag2Reader

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.metadata import TopicInfo
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.reindex import reindex
from facet0_ros.bag.writer import BagWriter, WriterConfig


def wrench(index: int) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.frame_id = "ft_sensor"
    msg.wrench.force.z = float(index)
    return msg


def test_sigkill_keeps_everything_flushed_and_reindex_restores_the_summary(ros, tmp_path: Path) -> None:
    bag = tmp_path / "killed"
    recorder = subprocess.Popen(
        [sys.executable, "-m", "facet0_ros.bag.cli", "record", "-o", str(bag), "/ft/wrench", "--flush-interval", "0.1"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        assert ros.wait_for_subscribers("/ft/wrench", timeout_s=20.0), "the recorder never subscribed"
        ros.spin_for(1.5)  # the recorder's reader discovers our writer too (discovery is not symmetric in time)
        sent = [wrench(i) for i in range(200)]
        for msg in sent:
            ros.publish("/ft/wrench", msg)
            ros.spin_for(0.004)
        ros.spin_for(1.0)  # ten flush periods: every message has reached a finished chunk
    finally:
        os.kill(recorder.pid, signal.SIGKILL)
        recorder.wait()
        recorder.stderr.close()

    unfinished = BagReader(bag)
    assert not unfinished.indexed
    assert [deserialize_message(m.data, WrenchStamped) for m in unfinished.messages()] == sent
    assert unfinished.topics()["/ft/wrench"].message_count == len(sent)
    written_at_start = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert [t["topic_metadata"]["name"] for t in written_at_start["topics_with_message_count"]] == ["/ft/wrench"]

    metadata = reindex(bag)
    repaired = BagReader(bag)
    assert repaired.indexed and metadata.message_count == len(sent)
    assert [deserialize_message(m.data, WrenchStamped) for m in repaired.messages()] == sent
    with Rosbag2Reader(bag) as other:
        assert other.message_count == len(sent)


def test_torn_tail_reads_up_to_the_last_complete_chunk(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag", WriterConfig(chunk_size_bytes=1024, flush_interval_s=60.0))
    writer.add_topic(TopicInfo("/ft/wrench", "geometry_msgs/msg/WrenchStamped"))
    payloads = [serialize(wrench(i)) for i in range(300)]
    for i, data in enumerate(payloads):
        writer.write("/ft/wrench", data, 1_000 + i)
    writer.flush()
    mcap_file = tmp_path / "bag" / writer.file_name
    torn = mcap_file.read_bytes()
    mcap_file.write_bytes(torn[: len(torn) - 700])  # a crash mid-write: the last chunk is cut

    reader = BagReader(tmp_path / "bag")
    kept = [m.data for m in reader.messages()]
    assert reader.truncated and not reader.indexed
    assert 0 < len(kept) < len(payloads) and kept == payloads[: len(kept)]
    assert reindex(tmp_path / "bag").message_count == len(kept)
    assert BagReader(tmp_path / "bag").indexed
