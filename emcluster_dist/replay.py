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


def concat(batches: list[TransitionBatch]) -> TransitionBatch:
    return TransitionBatch(*(np.concatenate([getattr(b, f) for b in batches])
                             for f in ("obs", "action", "reward", "next_obs", "terminated", "task")))


def split(batch: TransitionBatch, n: int) -> list[TransitionBatch]:
    """`batch` cut into `n` equal consecutive batches."""
    parts = [np.split(getattr(batch, f), n) for f in ("obs", "action", "reward", "next_obs", "terminated", "task")]
    return [TransitionBatch(*(p[i] for p in parts)) for i in range(n)]


class ReplayServer:
    """One policy's replay, served to its learner: chunked adds, several batches per sample call.

    The runtime runs it as a Ray actor, whose calls execute one at a time in
    the order the learner sent them, so sampling while the learner writes is
    safe and a run's batches are fixed by the learner's seeds.
    """

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...]):
        self.storage = RingStorage(capacity, obs_shape, act_shape)

    def add(self, batch: TransitionBatch) -> int:
        self.storage.add(batch)
        return len(self.storage)

    def sample(self, n_batches: int, batch_size: int, seed: int) -> TransitionBatch:
        """`n_batches` x `batch_size` rows drawn uniformly, as one batch (cut it with `split`)."""
        rows = uniform_indices(len(self.storage), n_batches * batch_size, np.random.default_rng(seed))
        return self.storage.gather(rows)

    def size(self) -> int:
        return len(self.storage)


class LocalReplay:
    """The learner's replay in its own process: adds go straight in, each sample is one batch."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...]):
        self.storage = RingStorage(capacity, obs_shape, act_shape)

    def add(self, batch: TransitionBatch) -> None:
        self.storage.add(batch)

    def sample(self, batch_size: int, rng: np.random.Generator) -> TransitionBatch:
        return self.storage.gather(uniform_indices(len(self.storage), batch_size, rng))

    def flush(self) -> None:
        pass
