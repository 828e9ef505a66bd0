"""Shared by the benchmarks: seconds per call after a warm-up (the scripts import it as a sibling)."""

from __future__ import annotations

import statistics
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


def interleaved(fns: dict[str, Callable[[], object]], rounds: int, n: int) -> dict[str, float]:
    """Median over `rounds` of each variant's mean seconds per call (n calls), the variants taking turns
    within every round, so that a slow spell of a noisy machine hits them all alike."""
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            samples[name].append(per_call(fn, n, warmup=1))
    return {name: statistics.median(s) for name, s in samples.items()}
