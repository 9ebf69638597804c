"""Timing helpers shared by the benchmark scripts (wall clock, ``time.perf_counter``)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any


def best_of(fn: Callable[[], Any], repeat: int = 7) -> tuple[float, Any]:
    """Fastest of ``repeat`` calls, in seconds, and the last call's result."""
    best, out = float("inf"), None
    for _ in range(max(1, int(repeat))):
        t = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t)
    return best, out


def median_time(fn: Callable[[], Any], repeat: int = 5) -> float:
    """Median of ``repeat`` calls in seconds, after one untimed warm-up call."""
    fn()
    times = []
    for _ in range(max(1, int(repeat))):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)
