"""Hierarchical clustering by growth (em.n_policies grow; beyond the paper, its first future-work
item). Numpy only.

The run holds `max_policies` + 1 slots and starts with one live policy, which learns what all tasks
share. At each E-step the live policies are scored and each task goes to its best live policy (ties
to the lowest index), as in EM. After `warmup` E-steps, when no split is on trial and fewer than
`max_policies` policies are live (a split on trial holds its parent and two children, one slot
more than the live count it can leave), a split may start:

- **Which cluster.** For each live policy holding two tasks or more: the spread of its own returns
  over the tasks it holds, (max - min) / max(|max|, |min|). A policy that serves its cluster alike
  scores its tasks alike; one that has learned some of its tasks and not others shows a wide
  spread. The policy with the widest spread above `gain_needed` (a split cannot gain much more
  than that) is the parent (ties to the lowest
  index); one whose last split was undone waits `2 x trial` E-steps before it is proposed again.
- **Which tasks.** Its tasks sorted by its return, cut at the largest gap between neighbours: the
  first child takes the tasks above the cut (the ones the parent already does well), the second
  the rest.
- **The trial.** Each child takes a free slot as a copy of the parent (weights, optimiser state and
  counters: `Workers.copy_policy`), and for `trial` M-steps the three train side by side: the
  parent on the whole cluster as before, T_M steps, and each child on its part for its part's share
  of T_M (a child of 2 of the cluster's 6 tasks: T_M / 3). Per task, each child trains as much as
  the parent does, so what the children gain over the parent is what training the parts apart
  gains, not what more training per task gains: the parent is the control. The two children cost
  one more T_M per M-step of the trial. Meanwhile the
  cluster's tasks stay the parent's in the reported assignment, and the other policies share the
  other tasks as usual.
- **The judgement**, `trial` E-steps after the split began: on the cluster's tasks, the best of the
  two children against the parent, (sum of max(child returns) - sum of parent returns) / sum of
  |parent returns|, averaged over the trial's E-steps (one E-step at which the parent happens to
  score low does not decide it). The split is kept when that gain is above `gain_needed` and each
  child is the better of the two on one task at least: the parent stops (its slot is free again) and the children are
  two policies like the others. Otherwise it is undone: the children stop, and the parent, which
  never stopped training on its cluster, goes on.
- **Near-ties and idle policies.** Outside a trial each task goes to its best live policy, near-ties
  (within `tolerance` x |best|) to the policy the plain argmax gives the most tasks (em/auto_n.py's
  rule), and a live policy that holds no task at `trial` E-steps in a row stops (never the last
  one): a kept split can leave part of a cluster on a policy of its own beside the one that holds
  the rest, and that part goes back to the bigger cluster. A cluster whose tasks share one solution gains
 No split starts at the E-step that judged one, nor at the final E-step.

Every decision follows from the E-steps' returns, so a resumed run rebuilds the state from its
checkpoint (`Growth.update` over the E-steps done); the copies the run made are in the
checkpointed states. Each decision is an event (`Split`) of the run's tree (metrics/splits.parquet,
`emcluster plot`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from emcluster_dist.em.auto_n import assign_auto


@dataclass(frozen=True)
class Split:
    """One event of the tree at E-step `iteration`: `kind` "split" (the children are born), "kept" or
    "undone" (the trial judged). `tasks` is the cluster (task indices in order), `first_tasks` and
    `second_tasks` the children's (for a split, the partition; when judged, the tasks on which each
    child is the better of the two), and the evidence: each policy's return on `tasks` at that
    E-step (for a split the children's are the parent's: they are its copies), and `gain`, the
    children's gain over the parent (0 for a split)."""

    kind: str
    iteration: int
    parent: int
    first: int
    second: int
    tasks: tuple[int, ...]
    first_tasks: tuple[int, ...]
    second_tasks: tuple[int, ...]
    parent_returns: tuple[float, ...]
    first_returns: tuple[float, ...]
    second_returns: tuple[float, ...]
    gain: float = 0.0


def spread(returns: np.ndarray) -> float:
    """(max - min) / max(|max|, |min|) of a policy's returns over its tasks; 0 for equal returns."""
    hi, lo = float(np.max(returns)), float(np.min(returns))
    scale = max(abs(hi), abs(lo))
    return (hi - lo) / scale if scale > 0 else 0.0


def cut_at_largest_gap(tasks: np.ndarray, returns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the tasks above the largest gap between neighbouring returns, the tasks below it), each in
    task order; the lowest such gap where several are equal."""
    order = np.argsort(returns, kind="stable")
    cut = int(np.argmax(np.diff(returns[order]))) + 1
    return np.sort(tasks[order[cut:]]), np.sort(tasks[order[:cut]])


def gain(parent: np.ndarray, first: np.ndarray, second: np.ndarray) -> float:
    """The children's gain over the parent on a cluster: (sum of the better child's returns - sum of
    the parent's) / sum of |the parent's| (inf where the parent's are all 0 and the children gain)."""
    better = np.maximum(first, second).sum() - parent.sum()
    scale = np.abs(parent).sum()
    return float(better / scale) if scale > 0 else (np.inf if better > 0 else 0.0)


@dataclass
class Growth:
    """The live slots, the split on trial (parent, children, cluster, partition), and when each
    policy's last split was undone."""

    n: int
    warmup: int
    trial: int
    gain_needed: float = 0.25
    tolerance: float = 0.05
    last: int | None = None          # the final E-step's count (em.iterations + 1): no split starts there
    live: np.ndarray = field(default=None)
    undone_at: np.ndarray = field(default=None)
    e_steps: int = 0
    parent: int = -1                 # the split on trial, or -1
    children: tuple[int, int] = (-1, -1)
    cluster: np.ndarray = field(default=None)
    parts: tuple[np.ndarray, np.ndarray] = (None, None)
    began: int = 0                   # the E-step count that began it
    gains: list = field(default_factory=list)     # the children's gain at each E-step of the trial so far
    idle: np.ndarray = field(default=None)        # consecutive E-steps each live policy has held no task

    def __post_init__(self):
        if self.live is None:
            self.live = np.zeros(self.n, dtype=bool)
            self.live[0] = True
        if self.undone_at is None:
            self.undone_at = np.full(self.n, -(10**9), dtype=np.int64)
        if self.idle is None:
            self.idle = np.zeros(self.n, dtype=np.int64)

    @property
    def on_trial(self) -> bool:
        return self.parent >= 0

    def _judging(self) -> bool:
        return self.on_trial and self.e_steps + 1 >= self.began + self.trial

    def _base(self, returns: np.ndarray, live: np.ndarray) -> np.ndarray:
        """Each task to its best policy among `live`, near-ties (within `tolerance` x |best|) to the one the
        plain argmax gives the most tasks (em/auto_n.py's rule): a part of a cluster that a kept split
        left on a policy of its own goes back to the bigger one, and that policy falls idle."""
        return assign_auto(returns, live, self.tolerance)

    def _proposal(self, returns: np.ndarray) -> tuple[int, np.ndarray, np.ndarray] | None:
        """The split this E-step starts: (parent, the first child's tasks, the second's), or None."""
        if (self.on_trial or self.e_steps + 1 <= self.warmup or self.e_steps + 1 == self.last
                or (~self.live).sum() < 2):
            return None
        held = self._base(returns, self.live)
        best, chosen = self.gain_needed, None
        for p in np.flatnonzero(self.live):
            tasks = np.flatnonzero(held == p)
            if len(tasks) < 2 or self.e_steps + 1 < self.undone_at[p] + 2 * self.trial:
                continue
            s = spread(returns[p, tasks])
            if s > best:
                best, chosen = s, (int(p), tasks)
        if chosen is None:
            return None
        p, tasks = chosen
        return (p, *cut_at_largest_gap(tasks, returns[p, tasks]))

    def assignment(self, returns: np.ndarray) -> np.ndarray:
        """This E-step's assignment: each task's best live policy; while a split is on trial (and at
        the E-step that starts one), the cluster's tasks are the parent's and the other tasks go to
        the best of the other live policies."""
        returns = np.asarray(returns, dtype=float)
        live = self.live.copy()
        if self._judging():
            live[[self.parent, *self.children]] = False
            live[list(self._survivors(returns))] = True
            return self._base(returns, live)
        cluster = self.cluster if self.on_trial else None
        if cluster is None:
            split = self._proposal(returns)
            if split is None:
                return self._base(returns, live)
            cluster = np.sort(np.concatenate(split[1:]))
            parent = split[0]
        else:
            parent = self.parent
            live[list(self.children)] = False
        live[parent] = False
        out = np.full(returns.shape[1], parent, dtype=np.int64)
        rest = np.setdiff1d(np.arange(returns.shape[1]), cluster)
        if len(rest) and live.any():
            out[rest] = self._base(returns[:, rest], live)
        return out

    def training_sets(self) -> tuple[dict[int, np.ndarray], dict[int, float]] | None:
        """While a split is on trial, the tasks the next M-step trains the three on (the parent on the
        whole cluster, each child on its part) and each child's share of T_M (its part's share of the
        cluster's tasks); None otherwise."""
        if not self.on_trial:
            return None
        (a, b), (pa, pb) = self.children, self.parts
        n = len(self.cluster)
        return {self.parent: self.cluster, a: pa, b: pb}, {a: len(pa) / n, b: len(pb) / n}

    def _gain(self, returns: np.ndarray) -> float:
        p, (a, b), tasks = self.parent, self.children, self.cluster
        return gain(returns[p, tasks], returns[a, tasks], returns[b, tasks])

    def _verdict(self, returns: np.ndarray) -> tuple[bool, float, np.ndarray, np.ndarray]:
        """(kept, the gain, the tasks each child is the better of the two on): the gain is the mean of
        the trial's E-steps' gains, this one's included, so that one E-step at which the parent happens
        to score low (a greedy path broken by the last updates) does not make a split stand."""
        (a, b), tasks = self.children, self.cluster
        g = float(np.mean([*self.gains, self._gain(returns)]))
        first = tasks[returns[a, tasks] >= returns[b, tasks]]          # ties to the first child
        second = tasks[returns[a, tasks] < returns[b, tasks]]
        return g > self.gain_needed and len(first) > 0 and len(second) > 0, g, first, second

    def _survivors(self, returns: np.ndarray) -> tuple[int, ...]:
        return self.children if self._verdict(returns)[0] else (self.parent,)

    def update(self, returns: np.ndarray, iteration: int) -> list[Split]:
        """This E-step's bookkeeping: judge the split on trial when due, or start one; count idle
        policies and stop those idle `trial` E-steps in a row (never the last one); the events."""
        returns = np.asarray(returns, dtype=float)
        held = np.bincount(self.assignment(returns), minlength=self.n)
        events = []
        if self._judging():
            kept, g, first, second = self._verdict(returns)
            p, (a, b), tasks = self.parent, self.children, self.cluster
            if kept:
                self.live[p] = False
            else:
                self.live[[a, b]] = False
                self.undone_at[p] = self.e_steps + 1
            events.append(Split("kept" if kept else "undone", iteration, p, a, b, *self._ints(tasks, first, second),
                                *self._returns(returns, p, a, b, tasks), g))
            self.parent, self.children, self.cluster, self.parts, self.gains = -1, (-1, -1), None, (None, None), []
        elif self.on_trial:
            self.gains.append(self._gain(returns))
        else:
            split = self._proposal(returns)
            if split is not None:
                p, first, second = split
                a, b = (int(c) for c in np.flatnonzero(~self.live)[:2])
                tasks = np.sort(np.concatenate([first, second]))
                self.live[[a, b]] = True
                self.parent, self.children, self.cluster, self.parts = p, (a, b), tasks, (first, second)
                self.began = self.e_steps + 1
                events.append(Split("split", iteration, p, a, b, *self._ints(tasks, first, second),
                                    *self._returns(returns, p, p, p, tasks)))
        trial = np.zeros(self.n, bool)
        if self.on_trial:
            trial[[self.parent, *self.children]] = True
        self.idle = np.where(self.live & ~trial & (held == 0), self.idle + 1, 0)
        stop = self.idle >= self.trial
        if stop.any() and not (self.live & ~stop).any():
            stop[np.flatnonzero(stop)[0]] = False
        self.live &= ~stop
        self.idle[stop] = 0
        self.e_steps += 1
        return events

    @staticmethod
    def _ints(*arrays) -> tuple[tuple[int, ...], ...]:
        return tuple(tuple(int(t) for t in x) for x in arrays)

    @staticmethod
    def _returns(returns: np.ndarray, *policies_and_tasks) -> tuple[tuple[float, ...], ...]:
        *policies, tasks = policies_and_tasks
        return tuple(tuple(float(returns[p, t]) for t in tasks) for p in policies)


def schedule(em) -> tuple[int, int]:
    """em.n_policies grow's (warmup, trial) E-steps from the `em` section: as set, or scaled to
    em.iterations (200 iterations: 10 and 5; 20 iterations: 2 and 1)."""
    n = em.iterations
    return (min(10, n // 10) if em.grow_warmup is None else em.grow_warmup,
            min(5, max(1, n // 20)) if em.split_trial is None else em.split_trial)
