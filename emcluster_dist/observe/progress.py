"""The live console line: iteration, steps, steps/s (since the line before: what the run does now,
not a mean since the start that lags behind a change of load), the time left, current clusters."""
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


def duration(seconds: float) -> str:
    """'45s', '12m 05s', '3h 07m', '2d 04h'."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m {s % 60:02d}s"
    if s < 86400:
        return f"{s // 3600}h {s % 3600 // 60:02d}m"
    return f"{s // 86400}d {s % 86400 // 3600:02d}h"


class Progress:
    """Redraws one line on a terminal; elsewhere prints a line every `interval_s` seconds."""

    def __init__(self, total_iterations: int, n_policies: int, interval_s: float, stream=None):
        self.stream = stream or sys.stdout
        self.tty = self.stream.isatty()
        self.total, self.n_policies, self.interval = total_iterations, n_policies, interval_s
        self.last_print = float("-inf")
        self.before: tuple[int, float] | None = None       # (env steps, time) of the last update
        self.first: tuple[int, float] | None = None        # (iteration, time) of this session's first update

    def update(self, iteration: int, env_steps: int, mean_return: float, assignment: np.ndarray,
               force: bool = False) -> None:
        now = time.perf_counter()
        steps, then = self.before or (env_steps, now)
        rate = (env_steps - steps) / max(now - then, 1e-9)
        self.before = (env_steps, now)
        self.first = self.first or (iteration, now)
        line = (f"iter {iteration}/{self.total}  env steps {env_steps:,}  {rate:,.0f} steps/s  "
                f"{self.left(iteration, now)}  mean return {mean_return:.3f}  "
                f"clusters {format_clusters(assignment, self.n_policies)}")
        if self.tty:
            self.stream.write("\r\033[K" + line)
            self.stream.flush()
        elif force or now - self.last_print >= self.interval:
            self.stream.write(line + "\n")
            self.stream.flush()
            self.last_print = now

    def note(self, line: str) -> None:
        """A line of its own (an event of the run), always printed; on a terminal the progress line
        is redrawn below it at the next update."""
        self.stream.write(("\r\033[K" if self.tty else "") + line + "\n")
        self.stream.flush()

    def left(self, iteration: int, now: float) -> str:
        """'ETA 1h 05m': the iterations left at this session's mean time per iteration so far (a resumed
        run counts from its resume); 'ETA -' before a whole iteration has been timed."""
        done, start = self.first
        if iteration >= self.total:
            return "ETA 0s"
        if iteration <= done:
            return "ETA -"
        return "ETA " + duration((self.total - iteration) * (now - start) / (iteration - done))

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
