"""The live console line: iteration, steps, steps/s (since the line before: what the run does now,
not a mean since the start that lags behind a change of load), current clusters."""
from __future__ import annotations

import sys
import time

import numpy as np


def format_clusters(assignment: np.ndarray, n_policies: int) -> str:
    """'p0: 0 1 2 | p1: 3 4 5 | p2: - ' : each policy's tasks, by index."""
    parts = []
    for p in range(n_policies):
        tasks = np.flatnonzero(np.asarray(assignment) == p)
        parts.append(f"p{p}: " + (" ".join(map(str, tasks)) if tasks.size else "-"))
    return " | ".join(parts)


class Progress:
    """Redraws one line on a terminal; elsewhere prints a line every `interval_s` seconds."""

    def __init__(self, total_iterations: int, n_policies: int, interval_s: float, stream=None):
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.total, self.n_policies, self.interval = total_iterations, n_policies, interval_s
        self.last_print = float("-inf")
        self.before: tuple[int, float] | None = None       # (env steps, time) of the last update

    def update(self, iteration: int, env_steps: int, mean_return: float, assignment: np.ndarray,
               force: bool = False) -> None:
        now = time.perf_counter()
        steps, then = self.before or (env_steps, now)
        rate = (env_steps - steps) / max(now - then, 1e-9)
        self.before = (env_steps, now)
        line = (f"iter {iteration}/{self.total}  env steps {env_steps:,}  {rate:,.0f} steps/s  "
                f"mean return {mean_return:.3f}  clusters {format_clusters(assignment, self.n_policies)}")
        if self.tty:
            self.stream.write("\r\033[K" + line)
            self.stream.flush()
        elif force or now - self.last_print >= self.interval:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.last_print = now

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
