"""Replay: one shape for both replay families, and the numpy ring buffer that stores each transition's
task id (no Ray, no files).

Two interfaces, each met by both families (this ring replay, and frame_replay.py's stacked frames):

- `ReplayService`, one policy's replay as a server: what a replay actor runs (runtime/), and what
  `LocalReplay` calls in-process;
- `Replay`, the replay as its learner and collectors use it: `LocalReplay` here, or
  `runtime.replay_client.RemoteReplay` in front of a replay actor (chunked adds, prefetched batches).

So the learner, the collector and the runtime hold a replay without knowing its family; the family
is chosen once, from the algorithm's `replay_kind` (`learner.replay_spec`).

Storage and sampling are separate parts: `RingStorage` holds the arrays and
overwrites the oldest rows once full; `uniform_indices` picks rows;
`ReplayStore` puts them together, with one ring per policy or one per task.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol

import numpy as np

from emcluster_dist.types import Transition, TransitionBatch

StreamOf = Callable[[int | None], Any]      # a step's environment slot -> the replay stream it is written under


class ReplayService(Protocol):
    """One policy's replay, served (in a replay actor or in the learner's process):

        n = s.add(batch, stream)                            # steps of one writer's stream (made by s.pack)
        batches = s.draw(n_batches, batch_size, task, rng)  # or s.sample(..., seed); None: nothing usable yet
        s.abandon(task, stream); s.reset_stream(stream)     # a writer's cut episode; a writer starting over
        s.size(); s.sizes()                                 # rows held; per ring
        rows = s.persist(); s.restore(rows)                 # the state a checkpoint names (replay.persist)

    `pack(steps, stream_of)` (static) turns Transitions into (stream, batch) calls to `add`;
    `keyed_by_task`: a batch is for one task's head (prefetched batches are per task); `episodic`: a
    stored episode must be whole (a cut one is reported with `abandon`).
    """

    keyed_by_task: bool
    episodic: bool

    @staticmethod
    def pack(steps: list[Transition], stream_of: StreamOf) -> list[tuple[Any, Any]]: ...

    def add(self, batch: Any, stream: Any = None) -> int: ...

    def draw(self, n_batches: int, batch_size: int, task: int | None, rng: np.random.Generator,
             reuse: bool = False) -> list | None: ...

    def sample(self, n_batches: int, batch_size: int, task: int | None, seed: int) -> list | None: ...

    def abandon(self, task: int, stream: Any = None) -> None: ...

    def reset_stream(self, stream: Any) -> None: ...

    def size(self) -> int: ...

    def sizes(self) -> list[int]: ...

    def persist(self) -> int: ...

    def restore(self, rows: int) -> int: ...


class Replay(Protocol):
    """A policy's replay as the learner and its collectors use it, local or remote:

        replay.add(transition)                         # one step, under its environment's stream
        batch = replay.sample(batch_size, rng, task)   # for `task`'s head (frames); None: nothing usable yet
        replay.abandon_episode(task, slot)             # the episode in progress was cut (non-finite data)
        replay.flush(); replay.drain()                 # send what is pending; end of an M-step
    """

    def add(self, t: Transition) -> None: ...

    def sample(self, batch_size: int, rng: np.random.Generator, task: int | None = None): ...

    def abandon_episode(self, task: int, slot: int | None = None) -> None: ...

    def flush(self) -> None: ...

    def drain(self) -> None: ...


@dataclass(frozen=True)
class ReplaySpec:
    """One policy's replay as its config implies it: the service class, its constructor's arguments, and
    the memory it takes once full (`learner.replay_spec` builds it)."""

    service: type
    args: tuple
    nbytes: int

    def make(self, segments=None, segment_rows: int = 50_000) -> ReplayService:
        return self.service(*self.args, segments=segments, segment_rows=segment_rows)


def stream_of(base: Any) -> StreamOf:
    """The stream of a step from environment `slot` of a writer whose own stream is `base`: the
    writer's, or per environment (a batched player's slots interleave their episodes)."""
    return lambda slot: base if slot is None else (base, slot)


class LocalReplay:
    """The learner's replay in its own process (replay.actor false): each step goes straight into the
    service, each batch is drawn with the learner's own generator."""

    def __init__(self, service: ReplayService):
        self.service = service
        self._stream_of = stream_of(None)

    def __len__(self) -> int:
        return self.service.size()

    def size(self) -> int:
        return self.service.size()

    def add(self, t: Transition) -> None:
        for stream, batch in self.service.pack([t], self._stream_of):
            self.service.add(batch, stream)

    def sample(self, batch_size: int, rng: np.random.Generator, task: int | None = None):
        """A batch drawn with the learner's generator. A frame replay builds it in arrays the next call
        reuses (no allocation per update): the learner is done with each batch before it draws the next."""
        got = self.service.draw(1, batch_size, task, rng, reuse=True)
        return None if got is None else got[0]

    def abandon_episode(self, task: int, slot: int | None = None) -> None:
        self.service.abandon(task, self._stream_of(slot))

    def flush(self) -> None:
        pass

    def drain(self) -> None:
        pass

    def recorded(self) -> list:
        """Nothing: its writes are made at once (runtime.replay_client.RemoteReplay.recorded)."""
        return []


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
    """The batches as one (a single batch is itself: a learner's local replay adds a step at a time)."""
    if len(batches) == 1:
        return batches[0]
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


class PendingSegments:
    """The rows a replay service has added and not yet put on disk (replay.persist): handed to its
    segment files (observe.replay_segments.SegmentFiles) `segment_rows` at a time, to be written in
    the background, and all of them at `persist`, which waits for the disk. `rows` counts every row
    added; `concat` joins the service's batches (transitions, or a frame replay's log)."""

    def __init__(self, segments, segment_rows: int, concat: Callable[[list], Any]):
        self.segments, self.segment_rows, self.concat = segments, segment_rows, concat
        self.rows = 0
        self._unwritten: list = []
        self._unwritten_rows = 0

    def add(self, batch) -> None:
        self.rows += len(batch)
        if self.segments is not None:
            self._unwritten.append(batch)
            self._unwritten_rows += len(batch)
            if self._unwritten_rows >= self.segment_rows:
                self._write()

    def _write(self) -> None:
        if self._unwritten:
            self.segments.write(self.rows - self._unwritten_rows, self.concat(self._unwritten))
            self._unwritten, self._unwritten_rows = [], 0

    def persist(self) -> int:
        """Every row added so far on disk; returns how many there are."""
        if self.segments is not None:
            self._write()
            self.segments.flush()
        return self.rows

    def restart(self, rows: int) -> None:
        """After a restore to `rows` rows: nothing pending, the count at `rows`."""
        self._unwritten, self._unwritten_rows, self.rows = [], 0, rows


class CopyableService:
    """A replay service made a copy of another policy's (em.n_policies grow: a child's replay from its
    parent's, so that the child keeps what the parent has seen; a copy, not a shared buffer, since the
    children are trained apart to judge the split). `dump` and `load` hand the buffer over as it is
    (in the learner's process, or a replay actor's with replay.persist off); `adopt` copies the
    parent's rows on disk into the child's own segment directory and rebuilds the buffer from there
    (replay.persist: the child's replay is on disk like any other, and a resume restores it). A
    class names the attribute that holds its buffer (`_buffer`)."""

    _buffer: str
    pending: PendingSegments
    segments: Any

    def dump(self):
        return getattr(self, self._buffer)

    def load(self, buffer) -> int:
        setattr(self, self._buffer, buffer)
        self.pending.restart(0)
        return self.size()

    def use_segments(self, segments) -> None:
        """Write to and restore from `segments` from now on (a slot's replay in another life)."""
        self.segments = segments
        self.pending = PendingSegments(segments, self.pending.segment_rows, self.pending.concat)

    def adopt(self, source, rows: int, segments) -> int:
        """Become `source`'s rows [0, rows) (segment files of another replay, all on disk), kept in
        `segments` from now on."""
        segments.copy_from(source, rows)
        self.use_segments(segments)
        return self.restore(rows)        # the class's own


class ReplayServer(CopyableService):
    """One policy's replay, served to its learner: chunked adds, several batches per sample call.

    The runtime runs it as a Ray actor, whose calls execute one at a time in
    the order the learner sent them, so sampling while the learner writes is
    safe and a run's batches are fixed by the learner's seeds.

    With `segments` (observe.replay_segments.SegmentFiles, `replay.persist`)
    every added row also goes to disk, `segment_rows` at a time in the
    background; `persist` writes what is pending and returns the row count, and
    `restore(rows)` rebuilds the buffer as it was at that count.
    """

    keyed_by_task = False          # a batch mixes the policy's tasks (or holds every task's rows)
    episodic = False               # a transition stands alone: a cut episode needs nothing
    _buffer = "store"

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], act_shape: tuple[int, ...],
                 n_tasks: int | None = None, segments=None, segment_rows: int = 50_000):
        self.args = (capacity, obs_shape, act_shape, n_tasks)
        self.store = ReplayStore(*self.args)
        self.segments = segments
        self.pending = PendingSegments(segments, segment_rows, concat)

    @property
    def rows(self) -> int:
        """Rows ever added."""
        return self.pending.rows

    @staticmethod
    def pack(steps: list[Transition], stream_of: StreamOf) -> list[tuple[Any, TransitionBatch]]:
        """The steps as one batch of rows (a transition needs no stream)."""
        return [(None, concat([t.as_batch() for t in steps]))] if steps else []

    def add(self, batch: TransitionBatch, stream: Any = None) -> int:
        self.store.add(batch)
        self.pending.add(batch)
        return len(self.store)

    def persist(self) -> int:
        """Put every row added so far on disk; returns how many there are."""
        return self.pending.persist()

    def restore(self, rows: int) -> int:
        """Rebuild the buffer from disk as it was after `rows` rows; later rows on disk are dropped."""
        self.store = ReplayStore(*self.args)
        self.pending.restart(0)
        _, obs_shape, act_shape, _ = self.args
        for batch in self.segments.read(rows, obs_shape, act_shape):
            self.store.add(batch)
        self.segments.drop_from(rows)
        self.pending.restart(rows)
        return len(self.store)

    def draw(self, n_batches: int, batch_size: int, task: int | None,
             rng: np.random.Generator, reuse: bool = False) -> list[TransitionBatch]:
        """`n_batches` batches drawn uniformly (in one draw of n_batches x batch_size rows; `reuse` is the
        frame replay's, these are gathered afresh either way)."""
        batch = self.store.sample(n_batches, batch_size, rng)
        return [batch] if n_batches == 1 else split(batch, n_batches)

    def sample(self, n_batches: int, batch_size: int, task: int | None, seed: int) -> list[TransitionBatch]:
        return self.draw(n_batches, batch_size, task, np.random.default_rng(seed))

    def abandon(self, task: int, stream: Any = None) -> None:
        """Transitions stand alone: a cut episode needs nothing."""

    def reset_stream(self, stream: Any) -> None:
        """No stream holds anything back here."""

    def held_steps(self) -> int:
        return 0

    def size(self) -> int:
        return len(self.store)

    def sizes(self) -> list[int]:
        """Rows held per ring (one ring, or one per task)."""
        return [len(r) for r in self.store.rings]
