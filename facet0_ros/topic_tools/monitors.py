"""Rate and bandwidth statistics over a sliding window of receive times (the cores of hz / bw)."""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RateStats:
    """``ros2 topic hz`` figures: mean rate [Hz] and interval min / max / std dev [s] over a window."""

    rate_hz: float
    min_s: float
    max_s: float
    std_s: float
    window: int

    def format(self) -> str:
        return (
            f"average rate: {self.rate_hz:.3f}\n"
            f"\tmin: {self.min_s:.3f}s max: {self.max_s:.3f}s std dev: {self.std_s:.5f}s window: {self.window}"
        )


@dataclass(frozen=True)
class BandwidthStats:
    """``ros2 topic bw`` figures: bytes/s and message size mean / min / max [bytes] over a window."""

    bytes_per_s: float
    messages: int
    mean_bytes: float
    min_bytes: int
    max_bytes: int

    def format(self) -> str:
        return (
            f"{_size(self.bytes_per_s)}/s from {self.messages} messages\n"
            f"\tMessage size mean: {_size(self.mean_bytes)} min: {_size(self.min_bytes)} max: {_size(self.max_bytes)}"
        )


def _size(n_bytes: float) -> str:
    for unit, scale in (("MB", 1e6), ("KB", 1e3)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.2f} {unit}"
    return f"{n_bytes:.0f} B"


class TopicMonitor:
    """Receive times [s] and sizes [bytes] of the last ``window`` messages of one topic.

    Args:
        window: how many recent messages the statistics cover.
    """

    def __init__(self, window: int = 10_000):
        if not 2 <= window <= 1_000_000:
            raise ValueError(f"window = {window}, allowed range [2, 1000000]")
        self._times: deque[float] = deque(maxlen=window)
        self._sizes: deque[int] = deque(maxlen=window)
        self.total = 0

    def add(self, receive_time_s: float, size_bytes: int) -> None:
        self._times.append(receive_time_s)
        self._sizes.append(size_bytes)
        self.total += 1

    def rate(self) -> RateStats | None:
        """None until two messages arrived."""
        if len(self._times) < 2:
            return None
        intervals = np.diff(np.asarray(self._times))
        mean = float(intervals.mean())
        return RateStats(
            1.0 / mean if mean > 0 else float("inf"),
            float(intervals.min()),
            float(intervals.max()),
            float(intervals.std()),
            len(intervals) + 1,
        )

    def bandwidth(self) -> BandwidthStats | None:
        """None until two messages arrived."""
        if len(self._times) < 2:
            return None
        sizes = np.asarray(self._sizes)
        span = self._times[-1] - self._times[0]
        # Bytes after the first arrival over the span they arrived in.
        per_s = float(sizes[1:].sum()) / span if span > 0 else float("inf")
        return BandwidthStats(per_s, len(sizes), float(sizes.mean()), int(sizes.min()), int(sizes.max()))
