"""Call timing shared by the benchmarks: microseconds per call after a warm-up."""
from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np


def time_us(step: Callable[[int], object], steps: int, warmup: int, budget_s: float = math.inf) -> np.ndarray:
    """(n,) µs per call of ``step(i)``, after ``warmup`` untimed calls; n = ``steps``, or fewer (at least one)
    once the timed calls have taken ``budget_s`` seconds."""
    for i in range(warmup):
        step(i)
    times = np.empty(steps)
    spent = 0.0
    for i in range(steps):
        start = time.perf_counter()
        step(i)
        times[i] = (time.perf_counter() - start) * 1e6
        spent += times[i] * 1e-6
        if spent >= budget_s:
            return times[: i + 1]
    return times
