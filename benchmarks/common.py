"""Timing helpers shared by the benchmark scripts."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int = 3) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls, after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def interleaved_medians(fns: dict[str, Callable[[], object]], repeats: int, warmup: int = 3) -> dict[str, float]:
    """Median seconds per call of each function, timed in alternation.

    Alternating the candidates spreads the machine's noise (other tenants,
    frequency changes) evenly over them, so their ratio is meaningful. Every
    call starts with the other candidates' code and data in the caches.
    """
    return block_medians(fns, blocks=repeats, calls=1, warmup=warmup)


def block_medians(
    fns: dict[str, Callable[[], object]], blocks: int, calls: int, warmup: int = 20
) -> dict[str, float]:
    """Median seconds per call of each function called ``calls`` times in a row, blocks in alternation.

    The steady state of a control loop, which calls the same function back to
    back: within a block the function's code and data stay warm, while the
    alternation of blocks still spreads the machine's drift over the candidates.
    Every call is one sample; the first call of each block is the coldest.
    """
    for fn in fns.values():
        for _ in range(warmup):
            fn()
    samples: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(blocks):
        for name, fn in fns.items():
            for _ in range(calls):
                start = time.perf_counter()
                fn()
                samples[name].append(time.perf_counter() - start)
    return {name: statistics.median(values) for name, values in samples.items()}
