"""Speed measurements (never timed assertions). Each module defines ``BENCHMARKS``:
a list of ``(name, callable)`` where the callable returns a dict of measured numbers.
``scripts/bench.py`` and ``hevgym bench`` discover and run them.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def best_wall_s(fn: Callable[[], object], repeats: int) -> float:
    """Fastest wall time [s] of ``repeats`` calls of ``fn``, after one untimed warm-up call.

    The warm-up pays for imports and caches; the fastest run is the one least inflated by
    other load on a shared machine.
    """
    fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best
