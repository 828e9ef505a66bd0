"""Shared by the benchmarks: mean seconds per call after a warm-up (the scripts import it as a sibling)."""

from __future__ import annotations

import time
from collections.abc import Callable


def per_call(fn: Callable[[], object], n: int, warmup: int = 3) -> float:
    """Mean wall-clock seconds of fn() over n calls, after `warmup` untimed calls."""
    for _ in range(warmup):
        fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n
