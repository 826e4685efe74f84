"""Replay: a numpy ring buffer that stores each transition's task id (no Ray, no files).

Storage and sampling are separate parts: `RingStorage` holds the arrays and
overwrites the oldest rows once full; `uniform_indices` picks rows. A
multi-head learner can keep one storage per task.
"""
from __future__ import annotations

import numpy as np

from emcluster_dist.types import TransitionBatch


def bytes_per_transition(obs_shape: tuple[int, ...], act_shape: tuple[int, ...]) -> int:
    """Memory of one stored transition: obs and next obs, action, reward (float32), done flag, task id."""
    return 4 * (2 * int(np.prod(obs_shape)) + int(np.prod(act_shape)) + 1) + 1 + 2


class RingStorage:
    """Preallocated arrays of `capacity` rows; adds wrap around, oldest first."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...]):
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self.obs = np.zeros((capacity, *obs_shape), np.float32)
        self.next_obs = np.zeros((capacity, *obs_shape), np.float32)
        self.action = np.zeros((capacity, *act_shape), np.float32)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.bool_)
        self.task = np.zeros(capacity, np.int16)
        self.size = 0
        self.cursor = 0

    def __len__(self) -> int:
        return self.size

    def add(self, batch: TransitionBatch) -> None:
        """Append a chunk of transitions (any length; a chunk longer than the capacity keeps its tail)."""
        n = len(batch)
        if n == 0:
            return
        start = max(0, n - self.capacity)
        rows = (self.cursor + np.arange(n - start)) % self.capacity
        for name in ("obs", "next_obs", "action", "reward", "terminated", "task"):
            getattr(self, name)[rows] = getattr(batch, name)[start:]
        self.cursor = int((self.cursor + n - start) % self.capacity)
        self.size = min(self.capacity, self.size + n - start)

    def gather(self, rows: np.ndarray) -> TransitionBatch:
        return TransitionBatch(self.obs[rows], self.action[rows], self.reward[rows], self.next_obs[rows],
                               self.terminated[rows], self.task[rows])


def uniform_indices(size: int, batch_size: int, rng: np.random.Generator) -> np.ndarray:
    """`batch_size` rows drawn uniformly with replacement from the `size` stored ones."""
    if size == 0:
        raise ValueError("cannot sample from an empty replay buffer")
    return rng.integers(0, size, batch_size)
