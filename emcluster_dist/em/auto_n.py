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
- **Merge trials.** A cluster can split for good: two policies each hold part of it, and each
  scores low on the other's part because it never trains there, so no tolerance on returns
  joins them. So after the warmup, when no trial runs, the live policy holding the fewest tasks
  (ties to the lowest index) is suspended for `trial` E-steps, if it holds fewer than the
  policy holding the most and has not been tried before: it is neither scored nor trained, and
  its tasks go to the other live policies by the rule above. At the trial's last E-step, if on
  each of its tasks the best live policy scores within `tolerance` x |its score| of the
  suspended policy's score at the E-step that suspended it, the suspended policy retires;
  otherwise it comes back unchanged (it missed only M-steps) and wins its tasks back by its
  scores. Each policy is tried once, and no trial starts at the E-step that judged one (its
  assignment still has the suspended policy's tasks on the others).

Every decision follows from the E-steps' reported returns and assignments, so a resumed run
rebuilds the state from its checkpoint (`LivePolicies.update` over the E-steps done).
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
    """Which policies are live (not retired), which one is suspended for a merge trial, and for how
    many consecutive E-steps each live one has held no task."""

    n: int
    retire_after: int
    warmup: int
    trial: int = 0
    tolerance: float = 0.05
    live: np.ndarray = field(default=None)
    idle: np.ndarray = field(default=None)
    tried: np.ndarray = field(default=None)
    e_steps: int = 0
    suspended: int = -1                 # the policy on trial (neither scored nor trained), or -1
    trial_start: int = 0                # the E-step (count) that suspended it: it still trains after that
                                        # one; the trial is judged `trial` E-steps later
    resting: int = -1                   # a policy back from a failed trial: scored again, trained from its next E-step
    reference: dict = field(default_factory=dict)     # task -> the suspended policy's score there

    def __post_init__(self):
        if self.live is None:
            self.live = np.ones(self.n, dtype=bool)
        if self.idle is None:
            self.idle = np.zeros(self.n, dtype=np.int64)
        if self.tried is None:
            self.tried = np.zeros(self.n, dtype=bool)

    @property
    def scored(self) -> np.ndarray:
        """The policies the next E-step scores: live and not on trial."""
        scored = self.live.copy()
        if self.suspended >= 0:
            scored[self.suspended] = False
        return scored

    @property
    def trained(self) -> np.ndarray:
        """The policies the M-step after the last E-step trains: the scored ones and one that was
        suspended by that E-step; not one just back from a failed trial (it holds no task yet)."""
        trained = self.scored
        if self.suspended >= 0 and self.trial_start == self.e_steps:
            trained[self.suspended] = True
        if self.resting >= 0:
            trained[self.resting] = False
        return trained

    def update(self, assignment: np.ndarray, returns: np.ndarray | None = None) -> np.ndarray:
        """This E-step's bookkeeping (its assignment and reported returns): count idle policies and
        retire those idle `retire_after` times in a row, judge a trial that ends now, start the
        next one; returns the policies retired now."""
        assignment = np.asarray(assignment)
        held = np.bincount(assignment, minlength=self.n)
        scored = self.scored                      # the policies this E-step scored
        self.e_steps += 1
        self.resting = -1
        self.idle = np.where(scored & (held == 0), self.idle + 1, np.where(scored, 0, self.idle))
        after_warmup = self.e_steps > self.warmup
        retire = scored & (self.idle >= self.retire_after) if after_warmup else np.zeros(self.n, bool)
        if retire.any() and not (scored & ~retire).any():     # never the last one
            retire[np.flatnonzero(retire)[0]] = False
        judged = self.suspended >= 0 and self.e_steps >= self.trial_start + self.trial
        if judged:
            merged = returns is not None and all(
                np.nanmax(np.where(scored & ~retire, returns[:, t], np.nan)) >= ref - self.tolerance * abs(ref)
                for t, ref in self.reference.items())
            if merged:
                retire[self.suspended] = True
            else:
                self.resting = self.suspended
            self.suspended, self.reference = -1, {}
        self.live = self.live & ~retire
        # not at the E-step that judged a trial: its assignment still has the suspended policy's
        # tasks on the others, which would make the policy that took them look like the largest
        if after_warmup and not judged and self.suspended < 0 and self.trial > 0 and returns is not None:
            self._start_trial(assignment, held, returns)
        return np.flatnonzero(retire)

    def _start_trial(self, assignment: np.ndarray, held: np.ndarray, returns: np.ndarray) -> None:
        holders = self.live & (held > 0)
        if holders.sum() < 2:
            return
        options = np.flatnonzero(holders & ~self.tried & (held < held[holders].max()))
        if not len(options):
            return
        donor = int(options[np.argmin(held[options])])            # first minimum: the lowest index
        self.suspended, self.trial_start = donor, self.e_steps
        self.tried[donor] = True
        self.reference = {int(t): float(returns[donor, t]) for t in np.flatnonzero(assignment == donor)}


def schedule(em) -> tuple[int, int, int]:
    """em.n_policies auto's (retire_after, retire_warmup, merge_trial) from the `em` section: as set, or
    scaled to em.iterations (200 iterations: 5, 10, 10; 10 iterations: 1, 1, 1)."""
    n = em.iterations
    return (min(5, max(1, n // 20)) if em.retire_after is None else em.retire_after,
            min(10, n // 10) if em.retire_warmup is None else em.retire_warmup,
            min(10, max(1, n // 20)) if em.merge_trial is None else em.merge_trial)
