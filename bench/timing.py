"""Call timing shared by the benchmarks: microseconds per call after a warm-up."""
from __future__ import annotations

import time
from typing import Callable

import numpy as np


def time_us(step: Callable[[int], object], steps: int, warmup: int) -> np.ndarray:
    """(steps,) µs per call of ``step(i)``, after ``warmup`` untimed calls."""
    for i in range(warmup):
        step(i)
    times = np.empty(steps)
    for i in range(steps):
        start = time.perf_counter()
        step(i)
        times[i] = (time.perf_counter() - start) * 1e6
    return times
