"""Recorder throughput with no drops (raw vs a naive deserialise-reserialise recorder), its CPU
share, replay timing error, and what serialising a message for a plain-loop bag costs."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
import timeit
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import serialize_message
from rclpy.signals import SignalHandlerOptions
from trajectory_msgs.msg import JointTrajectoryPoint

from facet0_ros.bag.cdr import serialize
from facet0_ros.bag.metadata import TopicInfo
from facet0_ros.bag.player import Player
from facet0_ros.bag.reader import BagReader
from facet0_ros.bag.recorder import RecordingCore
from facet0_ros.bag.writer import BagWriter
from facet0_ros.plumbing.qos import profile
from msg_schemas.contract import import_message_type, load_contract

BENCH_DOMAIN_ID = 97
IMAGE_SIDE = 96


def cell_mix() -> dict[str, tuple[str, float]]:
    """The cell's recorded streams: topic -> (type, rate Hz), from the contract (event topics omitted)."""
    return {t.name: (t.type, t.rate_hz) for t in load_contract().topics if t.rate_hz > 0}


def _message(type_name: str) -> object:
    """A message of realistic size (images 96x96 rgb8, 7-joint states, 50x13 chunks)."""
    msg = import_message_type(type_name)()
    if type_name == "sensor_msgs/msg/Image":
        msg.height = msg.width = IMAGE_SIDE
        msg.encoding, msg.step = "rgb8", 3 * IMAGE_SIDE
        msg.data = bytes(3 * IMAGE_SIDE * IMAGE_SIDE)
    elif type_name == "sensor_msgs/msg/JointState":
        msg.name = [f"joint{i}" for i in range(1, 8)]
        msg.position = msg.velocity = msg.effort = [0.1] * 7
    elif type_name == "trajectory_msgs/msg/JointTrajectory":
        msg.joint_names = list("xyz") + ["rx", "ry", "rz", "gripper", "fx", "fy", "fz", "tx", "ty", "tz"]
        msg.points = [JointTrajectoryPoint(positions=[0.1] * 13) for _ in range(50)]
    return msg


def _payload(type_name: str) -> bytes:
    """:func:`_message` as the CDR a subscriber would take off the wire."""
    return serialize(_message(type_name), type_name)


def serialise_cost_us(type_name: str) -> tuple[float, float]:
    """(rclpy.serialization, facet0_ros.bag.cdr) µs per message of :func:`_message`: best of 5 runs of 500."""
    msg = _message(type_name)
    serialize(msg, type_name)  # the converter is built once per type
    return tuple(min(timeit.repeat(f, number=500, repeat=5)) / 500 * 1e6
                 for f in (lambda: serialize_message(msg), lambda: serialize(msg, type_name)))


class PacedPublisher:
    """Publishes pre-serialized messages on several topics, each at its own rate, from one thread."""

    def __init__(self, node, streams: dict[str, tuple[str, float]]):
        contract = load_contract()
        self.streams = streams
        self.publishers = {}
        for name, (type_name, _) in streams.items():
            qos = profile(contract.topic(name).qos) if name in contract.topic_names() else 10
            self.publishers[name] = node.create_publisher(import_message_type(type_name), name, qos)
        self.payloads = {name: _payload(t) for name, (t, _) in streams.items()}
        self.sent = {name: 0 for name in streams}

    def run(self, seconds: float) -> float:
        """Publish for ``seconds``; returns the wall time it took."""
        start = time.monotonic()
        next_due = {name: start for name in self.streams}
        while (now := time.monotonic()) - start < seconds:
            for name, (_, rate) in self.streams.items():
                while next_due[name] <= now:
                    self.publishers[name].publish(self.payloads[name])
                    self.sent[name] += 1
                    next_due[name] += 1.0 / rate
            time.sleep(max(0.0, min(next_due.values()) - time.monotonic()))
        return time.monotonic() - start


def naive_record_main(bag_dir: str, topics: list[str]) -> None:
    """A naive recorder for comparison: typed subscriptions, then serialize_message in each callback."""
    contract = load_contract()
    rclpy.init(domain_id=BENCH_DOMAIN_ID, signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("naive_recorder")
    core = RecordingCore(Path(bag_dir))
    core.start()
    for name in topics:
        spec = contract.topic(name)
        core.add_topic(TopicInfo(name, spec.type))
        qos = profile(spec.qos)
        qos.depth = 1000
        node.create_subscription(
            spec.msg_class(),
            name,
            lambda msg, n=name: core.on_message(n, serialize_message(msg), time.time_ns(), 0),
            qos,
        )
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while True:  # short waits, so SIGINT is seen even when no message arrives
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    core.stop()


def _recorder_command(kind: str, bag_dir: Path, topics: list[str]) -> list[str]:
    if kind == "raw":
        return [sys.executable, "-m", "facet0_ros.bag.cli", "record", "-o", str(bag_dir), *topics]
    return [
        sys.executable,
        "-c",
        f"from bench.bench_bag import naive_record_main; naive_record_main({str(bag_dir)!r}, {topics!r})",
    ]


def measure_recorder(kind: str, streams: dict[str, tuple[str, float]], seconds: float) -> dict[str, float]:
    """Run a recorder subprocess against a paced publisher; messages/s, MB/s, drops, CPU share."""
    with tempfile.TemporaryDirectory(prefix="bench_bag_") as scratch:
        return _measure_recorder(kind, streams, seconds, Path(scratch) / kind)


def _measure_recorder(
    kind: str, streams: dict[str, tuple[str, float]], seconds: float, bag_dir: Path
) -> dict[str, float]:
    child = subprocess.Popen(
        _recorder_command(kind, bag_dir, list(streams)),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ, "ROS_DOMAIN_ID": str(BENCH_DOMAIN_ID)},
    )
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=BENCH_DOMAIN_ID)
    node = rclpy.create_node("bench_publisher", context=context)
    try:
        publisher = PacedPublisher(node, streams)
        deadline = time.monotonic() + 30.0
        while (
            any(p.get_subscription_count() == 0 for p in publisher.publishers.values()) and time.monotonic() < deadline
        ):
            time.sleep(0.05)
        time.sleep(1.0)  # the recorder's readers match our writers too
        cpu_before = _child_cpu_s(child.pid)
        wall = publisher.run(seconds)
        time.sleep(0.5)
        cpu_s = _child_cpu_s(child.pid) - cpu_before
    finally:
        child.send_signal(signal.SIGINT)
        child.wait(timeout=60)
        node.destroy_node()
        context.try_shutdown()
    counts = {t.name: t.message_count for t in BagReader(bag_dir).topics().values()}
    sent = sum(publisher.sent.values())
    written = sum(counts.values())
    sent_bytes = sum(publisher.sent[n] * len(publisher.payloads[n]) for n in streams)
    return {"msgs_per_s": written / wall, "mb_per_s": sent_bytes / wall / 1e6, "dropped": max(0, sent - written),
            "sent": sent, "cpu_share": cpu_s / wall}


def _child_cpu_s(pid: int) -> float:
    """User + system CPU seconds of a running process, from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def replay_timing_error(seconds: float = 4.0) -> tuple[float, float]:
    """p50 / p99 of publish-time error [s] replaying a cell-mix bag at rate 1."""
    with tempfile.TemporaryDirectory(prefix="bench_replay_") as scratch:
        return _replay_timing_error(Path(scratch) / "bag", seconds)


def _replay_timing_error(bag_dir: Path, seconds: float) -> tuple[float, float]:
    start = time.time_ns()
    with BagWriter(bag_dir) as writer:
        rows = []
        for name, (type_name, rate) in cell_mix().items():
            writer.add_topic(TopicInfo(name, type_name))
            payload = _payload(type_name)
            rows += [(start + int(i * 1e9 / rate), name, payload) for i in range(int(seconds * rate))]
        for stamp, name, payload in sorted(rows, key=lambda r: r[0]):
            writer.write(name, payload, stamp)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=BENCH_DOMAIN_ID)
    try:
        player = Player(context, bag_dir)
        result = player.play()
        player.close()
    finally:
        context.try_shutdown()
    p50, p99 = result.lateness_percentiles(50, 99)
    return p50, p99


def max_no_drop_rate(seconds: float) -> tuple[float, float]:
    """The highest /ft/wrench rate (of a ladder) the raw recorder keeps with no drop, and its msgs/s."""
    best = (0.0, 0.0)
    for rate in (2000.0, 5000.0, 10000.0):
        figures = measure_recorder("raw", {"/ft/wrench": ("geometry_msgs/msg/WrenchStamped", rate)}, seconds)
        if figures["dropped"]:
            break
        best = (rate, figures["msgs_per_s"])
    return best


def serialise_figures() -> list[tuple[str, float, str]]:
    out = []
    for label, type_name in (("Image 96x96 rgb8", "sensor_msgs/msg/Image"),
                             ("JointTrajectory 50x13 chunk", "trajectory_msgs/msg/JointTrajectory"),
                             ("JointState 7 joints", "sensor_msgs/msg/JointState")):
        old, new = serialise_cost_us(type_name)
        out += [(f"serialise {label}: rclpy.serialization", old, "us (not exact CDR: not for bags)"),
                (f"serialise {label}: facet0_ros.bag.cdr", new, "us (the plain loop's bags)")]
    return out


def run() -> list[tuple[str, float, str]]:
    seconds = 5.0
    raw = measure_recorder("raw", cell_mix(), seconds)
    naive = measure_recorder("naive", cell_mix(), seconds)
    rate, msgs = max_no_drop_rate(3.0)
    p50, p99 = replay_timing_error()
    return [
        ("recorder, cell mix: messages written / s", raw["msgs_per_s"], "msg/s"),
        ("recorder, cell mix: payload", raw["mb_per_s"], "MB/s"),
        ("recorder, cell mix: dropped", raw["dropped"], f"of {raw['sent']} sent (target 0)"),
        ("recorder, cell mix: CPU share", raw["cpu_share"] * 100, "% of one core"),
        ("naive deserialise-reserialise recorder: CPU share", naive["cpu_share"] * 100, "% of one core"),
        ("naive recorder: dropped", naive["dropped"], f"of {naive['sent']} sent"),
        ("naive / raw recorder CPU ratio", naive["cpu_share"] / max(raw["cpu_share"], 1e-9), "x (ratio to beat: > 1)"),
        ("recorder, /ft/wrench flood: highest rate with no drop", rate, "Hz (ladder 2k / 5k / 10k)"),
        ("recorder, /ft/wrench flood: messages written / s", msgs, "msg/s"),
        ("replay publish-time error p50", p50 * 1e3, "ms"),
        ("replay publish-time error p99", p99 * 1e3, "ms"),
        *serialise_figures(),
    ]
