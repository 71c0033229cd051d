"""Disk full while recording: the recorder says so and stops, the bag opens as it stands, the graph is not harmed."""
from __future__ import annotations

import errno
import os
from pathlib import Path

import rclpy
from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message

from facet0_ros.bag.errors import BagError
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.recorder import Recorder, RecorderConfig
from facet0_ros.bag.reindex import reindex
from facet0_ros.bag.writer import WriterConfig

TOPIC = "/ft/wrench"


def wrench(index: int) -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.frame_id = "ft_sensor"
    msg.wrench.force.z = float(index)
    return msg


def fill_the_disk(recorder: Recorder) -> None:
    """From now on every write of the bag's file fails with ENOSPC, as on a full disk: the kernel's
    /dev/full takes the place of the file under the same descriptor."""
    stream = recorder._core._writer._stream  # the one file the bag writes
    full = os.open("/dev/full", os.O_WRONLY)
    try:
        os.dup2(full, stream.fileno())
    finally:
        os.close(full)


def test_a_full_disk_stops_the_recording_says_so_and_leaves_a_bag_that_opens(ros, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    logged: list[str] = []
    config = RecorderConfig(writer=WriterConfig(chunk_size_bytes=4096, flush_interval_s=0.05))
    recorder = Recorder(ros.add(rclpy.create_node("recorder", context=ros.context)), [TOPIC], bag, config)
    recorder.start()
    recorder._core._on_storage_error = logged.append
    assert ros.wait_for_subscribers(TOPIC)
    for i in range(200):
        ros.publish(TOPIC, wrench(i))
    assert ros.spin_until(lambda: recorder.stats[TOPIC].written == 200, 10.0)
    ros.spin_for(0.3)  # past a flush interval: the first 200 are on disk
    fill_the_disk(recorder)
    for i in range(200, 400):
        ros.publish(TOPIC, wrench(i))
    assert ros.spin_until(lambda: recorder.stats[TOPIC].received == 400, 10.0)
    assert ros.spin_until(lambda: bool(logged), 5.0), "the recorder never said the disk was full"
    assert "No space left on device" in logged[0] and "facet0 bag reindex" in logged[0]
    assert recorder._core.storage_error.errno == errno.ENOSPC

    try:
        recorder.stop()
    except BagError as error:
        stopped = str(error)
    else:
        raise AssertionError("stop() hid the storage failure")
    assert "recording stopped: No space left on device" in stopped
    stats = recorder._core.stats[TOPIC]
    assert stats.received == 400 and stats.written + stats.dropped == 400 and stats.dropped >= 200

    # the graph goes on: the publisher's node is unharmed and more messages flow
    ros.publish(TOPIC, wrench(400))
    ros.spin_for(0.1)

    # the bag opens as it stands (no summary: read by scanning) with everything flushed before the disk filled
    reader = BagReader(bag)
    assert not reader.indexed
    forces = [deserialize_message(m.data, WrenchStamped).wrench.force.z for m in reader.messages()]
    assert forces[:200] == [float(i) for i in range(200)]
    reindex(bag)  # once there is room again the index comes back
    assert BagReader(bag).indexed
