"""A racing E-step's elimination rule (numpy only): stop scoring a policy on a task once it is
confidently worse there than the task's leader.

Per task, the candidate policies play rounds of episodes; episode j starts from the same state for
every policy (common random numbers, evaluator.start_seed), so episode j's returns form a pair
between any two policies. After a round:

- the leader is the alive policy with the highest mean return over the episodes every alive
  policy has played (ties to the lowest index, as `assign`);
- an alive policy p leaves the race when the paired differences d_j = R_leader,j - R_p,j over
  those m episodes give a one-sided lower confidence bound above zero:
  mean(d) - z * sd(d) / sqrt(m) > 0, z the standard normal quantile of `confidence`, sd with
  ddof 1, once m >= `min_episodes` (with sd = 0, when mean(d) > 0);
- the race ends when one policy is left or the budget is spent; the task goes to the leader.
"""
from __future__ import annotations

from statistics import NormalDist

import numpy as np


def leader(returns: np.ndarray, alive: np.ndarray) -> int:
    """The alive policy with the highest mean over the episodes all alive policies have played."""
    m = played_by_all(returns, alive)
    means = np.where(alive, returns[:, :m].mean(axis=1) if m else 0.0, -np.inf)
    return int(np.argmax(means))


def played_by_all(returns: np.ndarray, alive: np.ndarray) -> int:
    """How many leading episodes every alive policy has a return for (NaN: not played)."""
    done = ~np.isnan(returns[alive])
    return int(done.all(axis=0).cumprod().sum()) if done.size else 0


def eliminate(returns: np.ndarray, alive: np.ndarray, confidence: float, min_episodes: int = 2) -> np.ndarray:
    """The policies still in the race after this round: `returns` (n_policies, episodes) of one task,
    episode j paired across policies, NaN where not played; `alive` the candidates before."""
    returns = np.asarray(returns, dtype=float)
    alive = np.asarray(alive, dtype=bool).copy()
    if alive.sum() <= 1:
        return alive
    m = played_by_all(returns, alive)
    if m < min_episodes:
        return alive
    best = leader(returns, alive)
    z = NormalDist().inv_cdf(confidence)
    for p in np.flatnonzero(alive):
        if p == best:
            continue
        d = returns[best, :m] - returns[p, :m]
        sd = float(d.std(ddof=1))
        mean = float(d.mean())
        if (sd == 0.0 and mean > 0.0) or (sd > 0.0 and mean - z * sd / np.sqrt(m) > 0.0):
            alive[p] = False
    return alive
