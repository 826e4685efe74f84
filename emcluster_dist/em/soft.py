"""Soft assignments (numpy only): each task weighs on every policy by how well that policy does on it.

From the E-step's (n_policies, n_tasks) mean returns:

- per task, the returns are normalised to [0, 1] over the policies scored on it,
  (R - min) / (max - min) (all equal: all 1);
- a task's weight on each policy is the softmax of those over the policies, at `temperature`
  (small: nearly the hard argmax; large: nearly uniform); pairs not scored weigh 0;
- policy p's M-step samples task t with probability W[p, t] / sum_t W[p, t], so a task near the
  boundary of two clusters trains both policies, and a policy that is best nowhere still trains
  most where it is least bad.

The hard argmax (`assign`) stays the reported assignment.
"""
from __future__ import annotations

import numpy as np


def soft_weights(returns: np.ndarray, temperature: float) -> np.ndarray:
    """(n_policies, n_tasks) weights, each task's column summing to 1 over the policies."""
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    returns = np.asarray(returns, dtype=float)
    scored = ~np.isnan(returns)
    lo = np.nanmin(returns, axis=0)
    hi = np.nanmax(returns, axis=0)
    span = np.where(hi > lo, hi - lo, 1.0)
    norm = np.where(hi > lo, (returns - lo) / span, 1.0)
    logits = np.where(scored, norm / temperature, -np.inf)
    logits -= logits.max(axis=0)
    w = np.exp(logits)
    return w / w.sum(axis=0)


def policy_task_probs(weights: np.ndarray) -> np.ndarray:
    """Each policy's task distribution for its M-step: its row of `weights`, normalised."""
    weights = np.asarray(weights, dtype=float)
    return weights / weights.sum(axis=1, keepdims=True)
