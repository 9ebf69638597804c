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


def parse_args(ap, argv=None, *, quick: dict[str, Any]):
    """Parse with an added ``--quick`` flag that swaps in the tiny settings ``quick``.

    ``--quick`` only checks that a script runs end to end (the tests use it);
    its numbers are not a measurement. Without it nothing changes.
    """
    shown = ", ".join(f"--{k.replace('_', '-')} {v}" for k, v in quick.items())
    ap.add_argument("--quick", action="store_true", help=f"smoke run, not a measurement: {shown}")
    args = ap.parse_args(argv)
    if args.quick:
        for name, value in quick.items():
            if not hasattr(args, name):
                raise AttributeError(f"quick: the parser has no argument {name!r}")
            setattr(args, name, value)
        print(f"--quick (a smoke run, not a measurement): {shown}", flush=True)
    return args
