"""The recorder: serialized messages from raw subscriptions, queued to a writer thread, into a bag.

``RecordingCore`` (no rclpy) owns the bag writer, the queue and the per-topic counters;
``Recorder`` subscribes with ``raw=True`` (no deserialise-reserialise) and feeds the core from the
subscription callbacks, which only stamp and enqueue.
"""
from __future__ import annotations

import queue
import re
import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from facet0_ros.bag.errors import BagError
from facet0_ros.bag.metadata import CONTRACT_VERSION_KEY, TopicInfo
from facet0_ros.bag.writer import BagWriter, WriterConfig
from facet0_ros.plumbing.qos import profile, qos_to_dict, subscription_qos_for_publishers
from msg_schemas.contract import import_message_type, load_contract

# What a recorder derives from one written message: (topic, CDR, log time ns) of each bag-only message it makes.
Derive = Callable[[str, bytes, int], Sequence[tuple[str, bytes, int]]]
# Graph topics never recorded by -a / -e: the recorder's own noise is not cell data.
_NEVER_RECORDED = ("/parameter_events", "/rosout")



@dataclass(frozen=True)
class RecorderConfig:
    """Recorder tuning.

    Args:
        writer: chunking, compression and flush period of the bag file.
        queue_capacity: messages that may wait for the writer thread; past it a message is
            dropped and counted (never blocks the executor).
        subscription_depth: keep-last depth of every recording subscription (at least the
            contract's), so a late executor turn does not overwrite samples in the DDS reader.
        discovery_period_s: how often the graph is scanned for topics matching -a / -e / names
            not yet published.
    """

    writer: WriterConfig = field(default_factory=WriterConfig)
    queue_capacity: int = 100_000
    subscription_depth: int = 1000
    discovery_period_s: float = 0.5

    def __post_init__(self) -> None:
        if not 100 <= self.queue_capacity <= 10_000_000:
            raise ValueError(f"queue_capacity = {self.queue_capacity}, allowed range [100, 10000000]")
        if not 1 <= self.subscription_depth <= 100_000:
            raise ValueError(f"subscription_depth = {self.subscription_depth}, allowed range [1, 100000]")
        if not 0.05 <= self.discovery_period_s <= 60.0:
            raise ValueError(f"discovery_period_s = {self.discovery_period_s}, allowed range [0.05, 60] s")


@dataclass
class TopicStats:
    """Per-topic counters: messages received, written to the bag, dropped (queue full or lost in
    DDS), and serialized bytes received."""

    received: int = 0
    written: int = 0
    dropped: int = 0
    bytes: int = 0


def format_stats(stats: Mapping[str, TopicStats]) -> str:
    """The table the recorder prints when it stops."""
    width = max([len("topic"), *map(len, stats)])
    lines = [f"{'topic':<{width}}  {'received':>9} {'written':>9} {'dropped':>8} {'bytes':>12}"]
    for name, s in sorted(stats.items()):
        lines.append(f"{name:<{width}}  {s.received:>9d} {s.written:>9d} {s.dropped:>8d} {s.bytes:>12d}")
    total = TopicStats(
        *(sum(getattr(s, f) for s in stats.values()) for f in ("received", "written", "dropped", "bytes"))
    )
    lines.append(f"{'total':<{width}}  {total.received:>9d} {total.written:>9d} {total.dropped:>8d} {total.bytes:>12d}")
    return "\n".join(lines)


class RecordingCore:
    """Queue + writer thread + counters. ``on_message`` is safe to call from any thread.

    Args:
        bag_dir: the bag directory to create.
        config: recorder configuration.
        custom_data: extra metadata.yaml custom_data pairs.
    """

    _STOP = object()

    def __init__(
        self, bag_dir: Path, config: RecorderConfig = RecorderConfig(), custom_data: Mapping[str, str] | None = None,
        on_storage_error: Callable[[str], None] = lambda message: None,
        derive: Derive | None = None,
    ):
        self.config = config
        self._derive = derive
        self._on_storage_error = on_storage_error
        self.storage_error: OSError | None = None
        self._writer = BagWriter(bag_dir, config.writer, custom_data)
        self.bag_dir = self._writer.bag_dir
        self._queue: queue.Queue = queue.Queue(maxsize=config.queue_capacity)
        self._stats: dict[str, TopicStats] = {}
        self._thread = threading.Thread(target=self._drain, name="bag-writer", daemon=True)
        self._error: BaseException | None = None
        self._stopped = False

    def start(self) -> None:
        self._thread.start()

    def add_topic(self, info: TopicInfo) -> None:
        """Register a topic; its messages may be passed to ``on_message`` right after."""
        self._stats.setdefault(info.name, TopicStats())
        self._queue.put(info)

    def on_message(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> bool:
        """Queue one serialized message; False (and counted as dropped) when the queue is full or storage failed."""
        stats = self._stats[topic]
        stats.received += 1
        stats.bytes += len(data)
        if self.storage_error is not None:
            stats.dropped += 1
            return False
        try:
            self._queue.put_nowait((topic, data, log_time_ns, publish_time_ns))
        except queue.Full:
            stats.dropped += 1
            return False
        return True

    def on_lost(self, topic: str, count: int) -> None:
        """Count samples the middleware reports lost before they reached the recorder."""
        self._stats[topic].dropped += count

    def _drain(self) -> None:
        writer, get = self._writer, self._queue.get
        idle_wait_s = self.config.writer.flush_interval_s / 2
        try:
            while True:
                try:
                    item = get(timeout=idle_wait_s)
                except queue.Empty:  # a quiet spell: the last messages must still reach the disk
                    self._store(writer.maybe_flush)
                    continue
                if item is self._STOP:
                    return
                if isinstance(item, TopicInfo):
                    self._store(writer.add_topic, item)
                elif self._store(writer.write, *item):
                    self._stats[item[0]].written += 1
                    if self._derive is not None:
                        self._write_derived(writer, *item[:3])
                else:
                    self._stats[item[0]].dropped += 1
        except BaseException as exc:  # surfaced by stop(); the thread must not die silently
            self._error = exc

    def _write_derived(self, writer: BagWriter, topic: str, data: bytes, log_time_ns: int) -> None:
        """Write what ``derive`` makes of one written message (the bag-only topics), on this writer thread."""
        for derived_topic, derived, derived_time_ns in self._derive(topic, data, log_time_ns):
            stats = self._stats[derived_topic]
            stats.received += 1
            stats.bytes += len(derived)
            if self._store(writer.write, derived_topic, derived, derived_time_ns, derived_time_ns):
                stats.written += 1
            else:
                stats.dropped += 1

    def _store(self, write: Callable[..., Any], *args: Any) -> bool:
        """``write(*args)`` unless storage already failed; False if nothing was stored.

        A storage error (disk full, I/O error) ends the recording, not the process: the file is
        closed as it stands (readable up to its last complete chunk; ``facet0 bag reindex`` adds the
        summary once there is room), what follows is counted as dropped, and ``on_storage_error``
        says so at once.
        """
        if self.storage_error is not None:
            return False
        try:
            write(*args)
        except OSError as exc:
            self.storage_error = exc
            self._writer.abandon()
            self._on_storage_error(self.storage_failure())
            return False
        return True

    def storage_failure(self) -> str:
        """What happened to storage, in words ('' while it is fine)."""
        exc = self.storage_error
        if exc is None:
            return ""
        written = sum(s.written for s in self._stats.values())
        return (f"recording stopped: {exc.strerror or exc} writing {self.bag_dir}; {written} messages are in "
                f"the bag (it opens as it stands; free space and run `facet0 bag reindex {self.bag_dir}` to "
                "restore its index); later messages are counted as dropped")

    def stop(self) -> dict[str, TopicStats]:
        """Write everything queued, close the bag, return the per-topic counters.

        Raises:
            BagError: the writer failed, or storage failed during the recording (disk full): the
                message says what is in the bag.
        """
        if not self._stopped:
            self._stopped = True
            self._queue.put(self._STOP)
            self._thread.join()
            if self.storage_error is None:
                self._store(self._writer.close)
        if self._error is not None:
            raise BagError(f"bag writer failed: {self._error!r}")
        if self.storage_error is not None:
            raise BagError(self.storage_failure())
        return {name: TopicStats(**vars(s)) for name, s in self._stats.items()}

    @property
    def stats(self) -> dict[str, TopicStats]:
        """A snapshot of the counters while recording."""
        return {name: TopicStats(**vars(s)) for name, s in self._stats.items()}


@dataclass(frozen=True)
class TopicSelection:
    """Which topics to record, as ``ros2 bag record`` takes them.

    Args:
        names: explicit topic names (contract topics are subscribed at once with the contract's
            QoS; other names once they appear on the graph).
        regex: also record every graph topic whose name matches (``-e``).
        all_topics: record every topic on the graph (``-a``).
    """

    names: tuple[str, ...] = ()
    regex: str | None = None
    all_topics: bool = False

    def __post_init__(self) -> None:
        if self.regex is not None:
            try:
                re.compile(self.regex)
            except re.error as exc:
                raise ValueError(f"regex = {self.regex!r} is not a valid regular expression ({exc})") from None

    @property
    def discovers(self) -> bool:
        return self.all_topics or self.regex is not None

    def matches(self, name: str) -> bool:
        if name in self.names:
            return True
        if name in _NEVER_RECORDED:
            return False
        return self.all_topics or (self.regex is not None and re.search(self.regex, name) is not None)


class Recorder:
    """Records topics of a running ROS graph into a bag.

    Give it a node (spun by the caller's executor) or a context (the recorder then makes its own
    node and spins it on a background thread).

    Args:
        node_or_context: an ``rclpy`` Node or Context.
        topics: topic names, or a TopicSelection; None records every contract topic.
        output_dir: the bag directory to create.
        config: RecorderConfig.
        custom_data: extra metadata.yaml custom_data pairs (the contract version is always there).
        derive: makes the contract's bag-only topics (``bag_topics``: /tf, /tf_static, the scene) from the
            recorded messages, on the writer thread (``facet0_ros.viewer.scene_topics.SceneTopics.on_message``);
            None records none of them.
    """

    def __init__(
        self,
        node_or_context: Any,
        topics: Sequence[str] | TopicSelection | None,
        output_dir: Path,
        config: RecorderConfig = RecorderConfig(),
        custom_data: Mapping[str, str] | None = None,
        derive: Derive | None = None,
    ):
        from rclpy.context import Context  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        self._contract = load_contract()
        if topics is None:
            topics = TopicSelection(names=self._contract.topic_names())
        self.selection = topics if isinstance(topics, TopicSelection) else TopicSelection(names=tuple(topics))
        self.config = config
        self.output_dir = Path(output_dir)
        self._custom_data = dict(custom_data or {})
        self._derive = derive
        self._own_node = isinstance(node_or_context, Context)
        self._context = node_or_context if self._own_node else None
        self._node = None if self._own_node else node_or_context
        self._core: RecordingCore | None = None
        self._subscriptions: dict[str, Any] = {}
        self._timer = None
        self._executor = None
        self._spin_thread: threading.Thread | None = None
        self._stop_spinning = threading.Event()
        self._lock = threading.Lock()

    @property
    def node(self) -> Any:
        return self._node

    @property
    def recorded_topics(self) -> tuple[str, ...]:
        return tuple(self._subscriptions)

    def matched(self) -> bool:
        """Whether every subscription has matched each publisher the graph shows on its topic (so a latched
        topic's last sample has reached it or is on its way: the bag's start no longer depends on discovery)."""
        return all(subscription.get_publisher_count() >= self._node.count_publishers(name)
                   for name, subscription in self._subscriptions.items())

    def start(self) -> None:
        """Create the bag and subscribe."""
        import rclpy  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        from facet0_ros.plumbing.executors import make_executor  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        if self._core is not None:
            raise RuntimeError("recorder already started")
        if self._own_node:
            self._node = rclpy.create_node("recorder", context=self._context, start_parameter_services=False)
        self._core = RecordingCore(
            self.output_dir, self.config, {CONTRACT_VERSION_KEY: str(self._contract.version), **self._custom_data},
            on_storage_error=self._node.get_logger().error, derive=self._derive,
        )
        if self._derive is not None:
            for spec in self._contract.bag_topics:
                self._core.add_topic(TopicInfo(name=spec.name, type=spec.type,
                                               offered_qos_profiles=(qos_to_dict(profile(spec.qos)),)))
        self._core.start()
        for name in self.selection.names:
            if name in self._contract.topic_names():
                self._subscribe_contract_topic(name)
        if self.selection.discovers or set(self.selection.names) - set(self._subscriptions):
            self.discover()
            self._timer = self._node.create_timer(self.config.discovery_period_s, self.discover)
        if self._own_node:
            # single: the EventsExecutor cannot hand a raw subscription its MessageInfo (source stamps)
            self._executor = make_executor(self._context, "single")
            self._executor.add_node(self._node)
            self._spin_thread = threading.Thread(target=self._spin, name="recorder-spin", daemon=True)
            self._spin_thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        from facet0_ros.plumbing.executors import spin  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        try:
            spin(self._executor, self._context, self._stop_spinning)
        except ExternalShutdownException:
            pass

    def _subscribe_contract_topic(self, name: str) -> None:
        spec = self._contract.topic(name)
        offered = profile(spec.qos)
        qos = profile(spec.qos)
        qos.depth = max(qos.depth, self.config.subscription_depth)
        self._subscribe(name, spec.type, qos, [qos_to_dict(offered)])

    def discover(self) -> None:
        """Subscribe to graph topics the selection asks for that are not recorded yet."""
        for name, types in self._node.get_topic_names_and_types():
            if name in self._subscriptions or not self.selection.matches(name):
                continue
            if name in self._contract.topic_names():
                self._subscribe_contract_topic(name)
                continue
            publishers = self._node.get_publishers_info_by_topic(name)
            if not publishers:
                continue
            qos = subscription_qos_for_publishers(publishers, self.config.subscription_depth)
            self._subscribe(name, types[0], qos, [qos_to_dict(p.qos_profile) for p in publishers])

    def _subscribe(self, name: str, type_name: str, qos: Any, offered: list[dict[str, Any]]) -> None:
        from rclpy.event_handler import SubscriptionEventCallbacks  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        try:
            msg_type = import_message_type(type_name)
        except (ImportError, ValueError) as exc:
            self._node.get_logger().warning(f"not recording {name}: type {type_name} unavailable ({exc})")
            return
        with self._lock:
            if name in self._subscriptions:
                return
            self._core.add_topic(TopicInfo(name=name, type=type_name, offered_qos_profiles=tuple(offered)))
            events = SubscriptionEventCallbacks(message_lost=partial(self._on_lost, name))
            self._subscriptions[name] = self._node.create_subscription(
                msg_type,
                name,
                partial(self._on_message, name, self._receive_clock()),
                qos,
                raw=True,
                event_callbacks=events,
            )

    def _on_message(self, topic: str, now_ns: Callable[[], int], data: bytes, info: Mapping[str, Any]) -> None:
        self._core.on_message(topic, data, now_ns(), info.get("source_timestamp") or 0)

    def _receive_clock(self) -> Callable[[], int]:
        """Receive-time stamps in ns: the node's clock (sim time under use_sim_time, as rosbag2
        stamps), or the cheaper ``time.time_ns`` when that clock is the system clock anyway."""
        from rclpy.clock_type import ClockType  # noqa: PLC0415 (the bag package loads without rclpy: the light reader, facet0 --help)

        clock = self._node.get_clock()
        if clock.clock_type == ClockType.ROS_TIME and clock.ros_time_is_active:
            return lambda: clock.now().nanoseconds
        return time.time_ns

    def _on_lost(self, topic: str, event: Any) -> None:
        self._core.on_lost(topic, int(event.total_count_change))

    @property
    def stats(self) -> dict[str, TopicStats]:
        return self._core.stats if self._core else {}

    def stop(self) -> dict[str, TopicStats]:
        """Unsubscribe, write what is queued, close the bag; per-topic counters."""
        if self._core is None:
            raise RuntimeError("recorder was not started")
        if self._timer is not None:
            self._node.destroy_timer(self._timer)
            self._timer = None
        if self._executor is not None:
            self._stop_spinning.set()
            self._spin_thread.join()
            self._executor.shutdown()
            self._executor = None
        with self._lock:
            for subscription in self._subscriptions.values():
                self._node.destroy_subscription(subscription)
        stats = self._core.stop()
        if self._own_node:
            self._node.destroy_node()
        return stats
