"""M-step task sampling: which task each training episode runs on (numpy only).

A sampler is told each finished episode's length and picks the next task. The
learner runs whole episodes until the step budget T_M is reached; the last
episode is always finished.
"""
from __future__ import annotations

from typing import Literal, Protocol, Sequence

import numpy as np

from emcluster_dist.em.e_step import tasks_of
from emcluster_dist.types import Plan


class TaskSampler(Protocol):
    """Used as:  task = s.next_task(); steps = run_episode(task); s.record(task, steps)."""

    def next_task(self) -> int: ...

    def record(self, task: int, steps: int) -> None: ...


class UniformSampler:
    """Each episode's task drawn i.i.d. uniformly from the assigned tasks (paper section 4)."""

    def __init__(self, tasks: Sequence[int], rng: np.random.Generator):
        self.tasks = np.asarray(tasks, dtype=np.int64)
        if self.tasks.size == 0:
            raise ValueError("a sampler needs at least one task")
        self.rng = rng

    def next_task(self) -> int:
        return int(self.tasks[self.rng.integers(self.tasks.size)])

    def record(self, task: int, steps: int) -> None:
        pass


class LeastTransitionsSampler:
    """The first task at random, then the assigned task with the fewest steps so far in this M-step.

    Balances transitions across tasks whose episodes differ in length (the
    reference code's Atari runner). Ties go to the task listed first.
    """

    def __init__(self, tasks: Sequence[int], rng: np.random.Generator):
        self.tasks = np.asarray(tasks, dtype=np.int64)
        if self.tasks.size == 0:
            raise ValueError("a sampler needs at least one task")
        self.steps = np.zeros(self.tasks.size, dtype=np.int64)
        self.rng = rng
        self._first = True

    def next_task(self) -> int:
        if self._first:
            self._first = False
            return int(self.tasks[self.rng.integers(self.tasks.size)])
        return int(self.tasks[np.argmin(self.steps)])

    def record(self, task: int, steps: int) -> None:
        self.steps[np.flatnonzero(self.tasks == task)[0]] += steps


class WeightedSampler:
    """Each episode's task drawn i.i.d. with the given probabilities (soft assignments, em/soft.py)."""

    def __init__(self, probs: Sequence[float], rng: np.random.Generator):
        probs = np.asarray(probs, dtype=float)
        self.tasks = np.flatnonzero(probs > 0)
        if self.tasks.size == 0:
            raise ValueError("a sampler needs at least one task")
        self.cdf = np.cumsum(probs[self.tasks] / probs[self.tasks].sum())
        self.rng = rng

    def next_task(self) -> int:
        i = int(np.searchsorted(self.cdf, self.rng.random(), side="right"))
        return int(self.tasks[min(i, self.tasks.size - 1)])

    def record(self, task: int, steps: int) -> None:
        pass


SAMPLERS = {"uniform": UniformSampler, "least_transitions": LeastTransitionsSampler}


def policy_sampler(kind: Literal["uniform", "least_transitions"], plan: "Plan | np.ndarray", policy: int,
                   rng: np.random.Generator) -> TaskSampler:
    """The M-step sampler of `policy` for the driver's `plan` (types.Plan; an assignment array is a hard
    plan): `kind` over `tasks_of` its assignment, or with soft probabilities their row `policy`."""
    plan = Plan.of(plan)
    if plan.probs is not None:
        return WeightedSampler(plan.probs[policy], rng)
    return make_sampler(kind, tasks_of(plan.assignment, policy), rng)


def make_sampler(kind: Literal["uniform", "least_transitions"], tasks: Sequence[int],
                 rng: np.random.Generator) -> TaskSampler:
    return SAMPLERS[kind](tasks, rng)
