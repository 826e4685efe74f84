"""The automatic number of policies (numpy only): tasks gather on fewer policies, idle ones retire.

Start with `max_policies`. At each E-step:

- **Assignment.** Each task's candidates are the live policies whose mean return is within
  `tolerance` x |best| of the task's best live return. Of those, the task goes to the policy
  that the plain argmax assignment (over live policies) gives the most tasks, ties to the
  lowest index. Near-ties thus join the bigger cluster instead of keeping a policy alive on
  noise.
- **Retirement.** A live policy that holds no task at `retire_after` consecutive E-steps
  retires: it gets no M-step and no evaluation from then on. The first `warmup` E-steps retire
  no one (untrained policies' scores are noise). One policy always stays live.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from emcluster_dist.em.e_step import assign


def assign_auto(returns: np.ndarray, live: np.ndarray, tolerance: float) -> np.ndarray:
    """The assignment over live policies: near-best tasks go to the policy with the most argmax wins."""
    returns = np.asarray(returns, dtype=float)
    live = np.asarray(live, dtype=bool)
    masked = np.where(live[:, None], returns, np.nan)
    hard = assign(masked)
    wins = np.bincount(hard, minlength=len(live))
    out = hard.copy()
    for t in range(returns.shape[1]):
        best = masked[hard[t], t]
        near = live & (masked[:, t] >= best - tolerance * abs(best))
        candidates = np.flatnonzero(near)
        out[t] = int(candidates[np.argmax(wins[candidates])])      # first maximum: the lowest index
    return out


@dataclass
class LivePolicies:
    """Which policies are live, and for how many consecutive E-steps each live one has held no task."""

    n: int
    retire_after: int
    warmup: int
    live: np.ndarray = field(default=None)
    idle: np.ndarray = field(default=None)
    e_steps: int = 0

    def __post_init__(self):
        if self.live is None:
            self.live = np.ones(self.n, dtype=bool)
        if self.idle is None:
            self.idle = np.zeros(self.n, dtype=np.int64)

    def update(self, assignment: np.ndarray) -> np.ndarray:
        """Count this E-step's idle policies and retire those idle `retire_after` times in a row;
        returns the policies retired now."""
        held = np.bincount(np.asarray(assignment), minlength=self.n) > 0
        self.e_steps += 1
        self.idle = np.where(self.live & ~held, self.idle + 1, 0)
        retire = self.live & (self.idle >= self.retire_after) if self.e_steps > self.warmup else np.zeros(self.n, bool)
        if retire.any() and not (self.live & ~retire).any():     # never the last one
            retire[np.flatnonzero(retire)[0]] = False
        self.live = self.live & ~retire
        return np.flatnonzero(retire)
