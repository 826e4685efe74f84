"""Replay: a numpy ring buffer that stores each transition's task id (no Ray, no files).

Storage and sampling are separate parts: `RingStorage` holds the arrays and
overwrites the oldest rows once full; `uniform_indices` picks rows;
`ReplayStore` puts them together, with one ring per policy or one per task.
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


FIELDS = ("obs", "action", "reward", "next_obs", "terminated", "task")


def concat(batches: list[TransitionBatch]) -> TransitionBatch:
    return TransitionBatch(*(np.concatenate([getattr(b, f) for b in batches]) for f in FIELDS))


def split(batch: TransitionBatch, n: int) -> list[TransitionBatch]:
    """`batch` cut into `n` equal consecutive batches."""
    parts = [np.split(getattr(batch, f), n) for f in FIELDS]
    return [TransitionBatch(*(p[i] for p in parts)) for i in range(n)]


def take(batch: TransitionBatch, rows: np.ndarray) -> TransitionBatch:
    return TransitionBatch(*(getattr(batch, f)[rows] for f in FIELDS))


def _interleave(parts: list[TransitionBatch], n_batches: int, batch_size: int) -> TransitionBatch:
    """Per-task draws of n_batches x batch_size rows each, laid out batch by batch, and task by task in each."""
    def lay(f: str) -> np.ndarray:
        stacked = np.stack([getattr(p, f).reshape(n_batches, batch_size, *getattr(p, f).shape[1:])
                            for p in parts], axis=1)
        return stacked.reshape(-1, *stacked.shape[3:])
    return TransitionBatch(*(lay(f) for f in FIELDS))


class ReplayStore:
    """One policy's replay: one ring shared by all its tasks, or one ring of `capacity` per task.

    Per-task rings are for algorithms that learn from every task in each update
    (multi-head TD3, PCGrad; paper A.2: a buffer per task). Sampling draws
    uniformly: from the shared ring, `batch_size` rows per batch; from per-task
    rings, `batch_size` rows of every task that has data, grouped by task in
    task order (the algorithm recovers the groups from the task ids).
    """

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...],
                 n_tasks: int | None = None):
        self.per_task = n_tasks is not None
        self.rings = [RingStorage(capacity, obs_shape, act_shape) for _ in range(n_tasks or 1)]

    def __len__(self) -> int:
        return sum(len(r) for r in self.rings)

    def add(self, batch: TransitionBatch) -> None:
        if not self.per_task:
            self.rings[0].add(batch)
        elif len(batch) and (batch.task == batch.task[0]).all():
            self.rings[int(batch.task[0])].add(batch)
        else:
            for t in np.unique(batch.task):
                self.rings[int(t)].add(take(batch, batch.task == t))

    def sample(self, n_batches: int, batch_size: int, rng: np.random.Generator) -> TransitionBatch:
        """`n_batches` batches one after another, as one batch (cut it with `split`)."""
        if not self.per_task:
            ring = self.rings[0]
            return ring.gather(uniform_indices(len(ring), n_batches * batch_size, rng))
        filled = [r for r in self.rings if len(r)]
        if not filled:
            raise ValueError("cannot sample from an empty replay buffer")
        parts = [r.gather(uniform_indices(len(r), n_batches * batch_size, rng)) for r in filled]
        return _interleave(parts, n_batches, batch_size)


class ReplayServer:
    """One policy's replay, served to its learner: chunked adds, several batches per sample call.

    The runtime runs it as a Ray actor, whose calls execute one at a time in
    the order the learner sent them, so sampling while the learner writes is
    safe and a run's batches are fixed by the learner's seeds.

    With `segments` (observe.replay_segments.SegmentFiles, `replay.persist`)
    every added row also goes to disk, `segment_rows` at a time in the
    background; `persist` writes what is pending and returns the row count, and
    `restore(rows)` rebuilds the buffer as it was at that count.
    """

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...],
                 n_tasks: int | None = None, segments=None, segment_rows: int = 50_000):
        self.args = (capacity, obs_shape, act_shape, n_tasks)
        self.store = ReplayStore(*self.args)
        self.segments, self.segment_rows = segments, segment_rows
        self.rows = 0                  # rows ever added
        self._unwritten: list[TransitionBatch] = []
        self._unwritten_rows = 0

    def add(self, batch: TransitionBatch) -> int:
        self.store.add(batch)
        self.rows += len(batch)
        if self.segments is not None:
            self._unwritten.append(batch)
            self._unwritten_rows += len(batch)
            if self._unwritten_rows >= self.segment_rows:
                self._write_segment()
        return len(self.store)

    def _write_segment(self) -> None:
        if self._unwritten:
            self.segments.write(self.rows - self._unwritten_rows, concat(self._unwritten))
            self._unwritten, self._unwritten_rows = [], 0

    def persist(self) -> int:
        """Put every row added so far on disk; returns how many there are."""
        if self.segments is not None:
            self._write_segment()
            self.segments.flush()
        return self.rows

    def restore(self, rows: int) -> int:
        """Rebuild the buffer from disk as it was after `rows` rows; later rows on disk are dropped."""
        self.store = ReplayStore(*self.args)
        self._unwritten, self._unwritten_rows = [], 0
        _, obs_shape, act_shape, _ = self.args
        for batch in self.segments.read(rows, obs_shape, act_shape):
            self.store.add(batch)
        self.segments.drop_from(rows)
        self.rows = rows
        return len(self.store)

    def sample(self, n_batches: int, batch_size: int, seed: int) -> TransitionBatch:
        """`n_batches` batches drawn uniformly, as one batch (cut it with `split`)."""
        return self.store.sample(n_batches, batch_size, np.random.default_rng(seed))

    def size(self) -> int:
        return len(self.store)

    def sizes(self) -> list[int]:
        """Rows held per ring (one ring, or one per task)."""
        return [len(r) for r in self.store.rings]


class LocalReplay:
    """The learner's replay in its own process: adds go straight in, each sample is one batch."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...],
                 n_tasks: int | None = None):
        self.store = ReplayStore(capacity, obs_shape, act_shape, n_tasks)

    def __len__(self) -> int:
        return len(self.store)

    def add(self, batch: TransitionBatch) -> None:
        self.store.add(batch)

    def sample(self, batch_size: int, rng: np.random.Generator) -> TransitionBatch:
        return self.store.sample(1, batch_size, rng)

    def abandon_episode(self, task: int, slot: int | None = None) -> None:
        """Transitions stand alone here: a cut episode needs nothing."""

    def flush(self) -> None:
        pass

    def drain(self) -> None:
        pass
