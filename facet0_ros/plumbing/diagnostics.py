"""Loop-rate and input-staleness monitoring, published as diagnostic_msgs/DiagnosticArray on /diagnostics."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from facet0_ros.plumbing.message_guard import rejection_log
from facet0_ros.plumbing.topics import create_publisher

DIAGNOSTICS_TOPIC = "/diagnostics"
# The status value a node publishes while a device fault keeps it deactivated (facet0_ros.plumbing.lifecycle).
DEVICE_FAULT_KEY = "device_fault"
# Achieved rate below this fraction of the expected rate raises WARN.
RATE_WARN_FRACTION = 0.9


@dataclass(frozen=True)
class RateStats:
    """What a RateMonitor saw over its window.

    Args:
        rate_hz: achieved loop rate over the window (0 before two ticks).
        period_p50_s, period_p99_s: median and 99th percentile of the tick period, s.
        deadline_misses: ticks since start whose period exceeded the deadline.
        ticks: ticks since start.
        input_staleness_s: input name -> time since it last arrived, s (inf if never).
        stale_inputs: the inputs older than their allowed age.
    """

    rate_hz: float
    period_p50_s: float
    period_p99_s: float
    deadline_misses: int
    ticks: int
    input_staleness_s: Mapping[str, float] = field(default_factory=dict)
    stale_inputs: tuple[str, ...] = ()


class RateMonitor:
    """Measures a periodic loop: achieved rate, period percentiles, deadline misses, input staleness.

    Args:
        expected_rate_hz: the loop's nominal rate.
        input_max_age_s: input name -> the age beyond which it counts as stale, s.
        deadline_tolerance: a tick is late when its period exceeds (1 + tolerance) / expected_rate_hz.
        window: number of recent periods kept for the rate and percentiles.
    """

    def __init__(
        self,
        expected_rate_hz: float,
        input_max_age_s: Mapping[str, float] | None = None,
        deadline_tolerance: float = 0.5,
        window: int = 1000,
    ) -> None:
        if not expected_rate_hz > 0.0:
            raise ValueError(f"RateMonitor.expected_rate_hz = {expected_rate_hz}, expected > 0")
        if window < 2:
            raise ValueError(f"RateMonitor.window = {window}, expected >= 2")
        self.expected_rate_hz = float(expected_rate_hz)
        self.deadline_s = (1.0 + deadline_tolerance) / self.expected_rate_hz
        self._max_age = dict(input_max_age_s or {})
        self._last_input = {name: -math.inf for name in self._max_age}
        self._periods = np.zeros(window)
        self._count = 0
        self._last_tick: float | None = None
        self._misses = 0

    def tick(self, now_s: float) -> None:
        """Record one pass of the loop at time ``now_s`` (s, the node's clock)."""
        if self._last_tick is not None:
            period = now_s - self._last_tick
            self._periods[self._count % self._periods.size] = period
            self._count += 1
            if period > self.deadline_s:
                self._misses += 1
        self._last_tick = now_s

    def input_received(self, name: str, now_s: float) -> None:
        """Record that input ``name`` arrived at ``now_s``."""
        if name not in self._last_input:
            raise KeyError(f"RateMonitor: unknown input {name!r}; known: {sorted(self._last_input)}")
        self._last_input[name] = now_s

    def stats(self, now_s: float) -> RateStats:
        periods = self._periods[: min(self._count, self._periods.size)]
        staleness = {name: now_s - t for name, t in self._last_input.items()}
        stale = tuple(name for name, age in staleness.items() if age > self._max_age[name])
        if periods.size == 0:
            return RateStats(0.0, math.nan, math.nan, self._misses, self._count, staleness, stale)
        mean = float(periods.mean())
        return RateStats(
            rate_hz=1.0 / mean if mean > 0.0 else math.inf,
            period_p50_s=float(np.percentile(periods, 50)),
            period_p99_s=float(np.percentile(periods, 99)),
            deadline_misses=self._misses,
            ticks=self._count,
            input_staleness_s=staleness,
            stale_inputs=stale,
        )


def diagnostic_status(
    node_name: str, monitor: RateMonitor, stats: RateStats, fault: str = "",
    extra: Mapping[str, Any] | None = None,
) -> Any:
    """One ``diagnostic_msgs/DiagnosticStatus`` for a node: OK, WARN (slow or stale input), ERROR (fault)."""
    values = {
        "rate_hz": stats.rate_hz,
        "expected_rate_hz": monitor.expected_rate_hz,
        "period_p50_s": stats.period_p50_s,
        "period_p99_s": stats.period_p99_s,
        "deadline_misses": stats.deadline_misses,
        "input_staleness_s": max(stats.input_staleness_s.values(), default=0.0),
    }
    values.update({f"input_staleness_s.{k}": v for k, v in stats.input_staleness_s.items()})
    values.update(extra or {})
    if fault:
        level, message = DiagnosticStatus.ERROR, fault
    elif stats.rate_hz < RATE_WARN_FRACTION * monitor.expected_rate_hz:
        level, message = DiagnosticStatus.WARN, f"rate {stats.rate_hz:.1f} Hz below {monitor.expected_rate_hz:g} Hz"
    elif stats.stale_inputs:
        level, message = DiagnosticStatus.WARN, f"stale inputs: {', '.join(stats.stale_inputs)}"
    else:
        level, message = DiagnosticStatus.OK, "ok"
    return DiagnosticStatus(
        level=level, name=node_name, message=message, hardware_id=node_name,
        values=[KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in values.items()],
    )


def now_seconds(node: Any) -> float:
    """The node's clock (sim time under use_sim_time) in seconds."""
    return node.get_clock().now().nanoseconds * 1e-9


class DiagnosticsPublisher:
    """Publishes a node's RateMonitor as one DiagnosticStatus on /diagnostics, once per period.

    Args:
        node: the rclpy node.
        monitor: the node's loop monitor.
        fault: returns the node's current fault ("" when healthy).
        extra: returns node-specific key/values (counters) added to the status.
        period_s: publishing period, s (1 Hz by contract).
    """

    def __init__(
        self,
        node: Any,
        monitor: RateMonitor,
        fault: Callable[[], str] = lambda: "",
        extra: Callable[[], Mapping[str, Any]] = dict,
        period_s: float = 1.0,
    ) -> None:
        self._node = node
        self._monitor = monitor
        self._fault = fault
        self._extra = extra
        self._publisher = create_publisher(node, DIAGNOSTICS_TOPIC, managed=False)
        self._timer = node.create_timer(period_s, self.publish)

    def publish(self) -> None:
        stats = self._monitor.stats(now_seconds(self._node))
        msg = DiagnosticArray()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        extra = {**self._extra(), **rejection_log(self._node).diagnostic_values()}
        msg.status = [diagnostic_status(self._node.get_name(), self._monitor, stats, self._fault(), extra)]
        self._publisher.publish(msg)

    def subscription_count(self) -> int:
        """How many subscriptions /diagnostics of this node has matched."""
        return self._publisher.get_subscription_count()

    def destroy(self) -> None:
        self._node.destroy_timer(self._timer)
        self._node.destroy_publisher(self._publisher)
