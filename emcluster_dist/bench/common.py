"""What several benchmarks share."""

from __future__ import annotations

import time


def timed(fn) -> float:
    """Seconds `fn()` takes (wall clock)."""
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start
