"""Replay a bag: serialized messages published raw with their recorded timing, scaled, looped,
filtered and remapped, optionally with a /clock that nodes on use_sim_time follow."""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from facet0_ros.bag.errors import BagError
from facet0_ros.bag.reader import BagMessage, BagReader, message_class
from facet0_ros.plumbing.qos import replay_qos
from msg_schemas.contract import load_contract

CLOCK_TOPIC = "/clock"


@dataclass(frozen=True)
class PlayerConfig:
    """How a bag is replayed (the options of ``ros2 bag play``).

    Args:
        rate: playback speed factor (2.0 plays twice as fast).
        loop: start again at the end, until stopped.
        topics: only these recorded topics (empty: all).
        remap: recorded name -> published name.
        start_offset_s: skip this much of the bag's start (bag time, s).
        clock_hz: publish rosgraph_msgs/Clock on /clock at this wall-clock rate (0: none); the
            bag's own /clock, if recorded, is then not replayed.
        delay_s: wall time to wait after creating publishers, for discovery.
    """

    rate: float = 1.0
    loop: bool = False
    topics: tuple[str, ...] = ()
    remap: Mapping[str, str] = field(default_factory=dict)
    start_offset_s: float = 0.0
    clock_hz: float = 0.0
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not 0.01 <= self.rate <= 1000.0:
            raise ValueError(f"rate = {self.rate}, allowed range [0.01, 1000]")
        if self.start_offset_s < 0.0:
            raise ValueError(f"start_offset_s = {self.start_offset_s}, allowed range [0, inf) s")
        if not 0.0 <= self.clock_hz <= 10_000.0:
            raise ValueError(f"clock_hz = {self.clock_hz}, allowed range [0, 10000] Hz (0: no /clock)")
        if not 0.0 <= self.delay_s <= 3600.0:
            raise ValueError(f"delay_s = {self.delay_s}, allowed range [0, 3600] s")


@dataclass
class PlaybackResult:
    """What a play() call did: messages published per (published) topic, clock ticks, and each
    message's lateness behind its scheduled wall time (s), for timing statistics."""

    published: dict[str, int] = field(default_factory=dict)
    clock_ticks: int = 0
    lateness_s: list[float] = field(default_factory=list)

    def lateness_percentiles(self, *percentiles: float) -> tuple[float, ...]:
        if not self.lateness_s:
            return tuple(0.0 for _ in percentiles)
        return tuple(float(v) for v in np.percentile(self.lateness_s, percentiles))


class Player:
    """Publishes one bag.

    Args:
        node_or_context: an rclpy Node to publish from, or a Context (the player makes a node).
        bag: path of the bag directory or .mcap file.
        config: PlayerConfig.
    """

    def __init__(self, node_or_context: Any, bag: Path, config: PlayerConfig = PlayerConfig()):
        import rclpy  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)
        from rclpy.context import Context  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        self.config = config
        self.reader = BagReader(Path(bag))
        topics = self.reader.topics()
        bag_only = {spec.name for spec in load_contract().bag_topics}  # no DDS type (tf2_msgs): never replayed
        selected = list(config.topics) or [t for t in topics if t not in bag_only]
        unknown = [t for t in selected if t not in topics]
        if unknown:
            raise BagError(
                f"topic(s) {', '.join(unknown)} not in bag {self.reader.bag_dir}; it has {', '.join(sorted(topics))}"
            )
        if config.clock_hz > 0:
            selected = [t for t in selected if t != CLOCK_TOPIC]
        self.reader.check_compatible(selected, load_contract().version)
        self.topics = tuple(selected)
        self._own_node = isinstance(node_or_context, Context)
        self.node = rclpy.create_node("player", context=node_or_context) if self._own_node else node_or_context
        self._publishers: dict[str, Any] = {}
        self._clock_publisher = None
        self._stop = threading.Event()
        self._open(topics)

    def _open(self, topics: Mapping[str, Any]) -> None:
        from rosgraph_msgs.msg import Clock  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        for name in self.topics:
            info = topics[name]
            self._publishers[name] = self.node.create_publisher(
                message_class(info.type), self.published_name(name), replay_qos(info.offered_qos_profiles)
            )
        if self.config.clock_hz > 0:
            self._clock_publisher = self.node.create_publisher(Clock, CLOCK_TOPIC, 10)

    def published_name(self, recorded: str) -> str:
        return self.config.remap.get(recorded, recorded)

    def wait_for_subscribers(self, count: int = 1, timeout_s: float = 5.0) -> bool:
        """Wait until every replay publisher has matched ``count`` subscriptions."""
        deadline = time.monotonic() + timeout_s
        while not all(p.get_subscription_count() >= count for p in self._publishers.values()):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def stop(self) -> None:
        """Ask a running play() to return (thread-safe)."""
        self._stop.set()

    def play(self) -> PlaybackResult:
        """Replay (once, or until stop() when looping) and return what was published."""
        result = PlaybackResult(published={self.published_name(t): 0 for t in self.topics})
        if self.config.delay_s:
            self._stop.wait(self.config.delay_s)
        metadata = self.reader.metadata()
        start_ns = metadata.starting_time_ns + int(self.config.start_offset_s * 1e9)
        while not self._stop.is_set():
            self._play_once(start_ns, result)
            if not self.config.loop:
                break
        return result

    def _play_once(self, start_ns: int, result: PlaybackResult) -> None:
        rate = self.config.rate
        clock_period_ns = int(1e9 / self.config.clock_hz) if self.config.clock_hz else 0
        wall_start = time.monotonic_ns()
        next_clock = wall_start
        for message in self.reader.messages(self.topics, start_ns=start_ns):
            target = wall_start + int((message.log_time_ns - start_ns) / rate)
            next_clock = self._sleep_until(target, next_clock, clock_period_ns, wall_start, start_ns, result)
            if self._stop.is_set():
                return
            self._publish(message, target, result)

    def _publish(self, message: BagMessage, target_wall_ns: int, result: PlaybackResult) -> None:
        self._publishers[message.topic].publish(message.data)
        result.lateness_s.append((time.monotonic_ns() - target_wall_ns) * 1e-9)
        name = self.published_name(message.topic)
        result.published[name] += 1

    def _sleep_until(
        self, target: int, next_clock: int, period: int, wall_start: int, start_ns: int, result: PlaybackResult
    ) -> int:
        """Sleep to wall time ``target`` (monotonic ns), publishing the /clock ticks due meanwhile."""
        while not self._stop.is_set():
            now = time.monotonic_ns()
            if period and next_clock <= now:
                self._publish_clock(start_ns + int((now - wall_start) * self.config.rate))
                result.clock_ticks += 1
                next_clock += period
                if next_clock <= now:  # fell behind by more than a tick: skip, do not burst
                    next_clock = now + period
                continue
            if now >= target:
                break
            wake = min(target, next_clock) if period else target
            time.sleep(max(0.0, (wake - now) * 1e-9))
        return next_clock

    def _publish_clock(self, bag_time_ns: int) -> None:
        from rosgraph_msgs.msg import Clock  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(bag_time_ns, 1_000_000_000)
        self._clock_publisher.publish(msg)

    def close(self) -> None:
        for publisher in self._publishers.values():
            self.node.destroy_publisher(publisher)
        if self._clock_publisher is not None:
            self.node.destroy_publisher(self._clock_publisher)
        if self._own_node:
            self.node.destroy_node()
