"""The learner's side of a replay actor: chunked adds and prefetched batches.

Per-batch Ray calls cost as much as a small TD3 update (docs/results.md), so
the client never makes one per step: transitions are sent in chunks of
`chunk` (fire and forget), and batches are fetched `prefetch` at a time, with
the next request already in flight while the learner trains on the current
ones. Calls from one client run on the actor in the order sent, so every
sample request sees all transitions added before it; a prefetched batch is
at most `prefetch` updates older than the newest transitions. Each request
carries a seed from the learner's stream, and `drain` at the end of every
M-step drops what was prefetched, so the batches are reproducible.
"""
from __future__ import annotations

from collections import deque

import numpy as np
import ray

from emcluster_dist.frame_replay import FrameSteps
from emcluster_dist.replay import concat, split
from emcluster_dist.types import TransitionBatch


class RemoteReplay:
    def __init__(self, actor, chunk: int, prefetch: int):
        self.actor, self.chunk, self.prefetch = actor, chunk, prefetch
        self._pending: list[TransitionBatch] = []
        self._ready: deque[TransitionBatch] = deque()
        self._in_flight: ray.ObjectRef | None = None
        self._in_flight_size = 0

    def add(self, batch: TransitionBatch) -> None:
        self._pending.append(batch)
        if len(self._pending) >= self.chunk:
            self.flush()

    def flush(self) -> None:
        """Send the pending transitions now."""
        if self._pending:
            self.actor.add.remote(concat(self._pending))
            self._pending = []

    def abandon_episode(self, task: int, slot: int | None = None) -> None:
        """Transitions stand alone in this replay: a cut episode needs nothing."""

    def drain(self) -> None:
        """End of an M-step: send the pending transitions and drop prefetched batches, so that the
        next M-step's batches depend only on its own stream (a resumed or redone M-step draws the same)."""
        self.flush()
        self._ready.clear()
        self._in_flight, self._in_flight_size = None, 0

    def _request(self, batch_size: int, rng: np.random.Generator) -> None:
        self.flush()
        self._in_flight = self.actor.sample.remote(self.prefetch, batch_size, int(rng.integers(2**63)))
        self._in_flight_size = batch_size

    def sample(self, batch_size: int, rng: np.random.Generator) -> TransitionBatch:
        if not self._ready:
            if self._in_flight is None or self._in_flight_size != batch_size:
                self._request(batch_size, rng)
            self._ready.extend(split(ray.get(self._in_flight), self.prefetch))
            self._request(batch_size, rng)       # the next batches are fetched while these train
        return self._ready.popleft()

    def __getstate__(self):
        # Shipped to the learner actor before any use: only the handle and the settings travel.
        return {"actor": self.actor, "chunk": self.chunk, "prefetch": self.prefetch}

    def __setstate__(self, state):
        self.__init__(state["actor"], state["chunk"], state["prefetch"])


class RemoteFrameReplay:
    """The learner's side of a frame replay actor (IQN): the same chunking and prefetching, per game.

    A step travels as its two newest frames (FrameSteps), 14 KB at 84 x 84
    instead of two 28 KB stacks. Prefetched batches are for one game's head;
    when the learner moves to another game they are dropped and fetched anew
    (an M-step plays whole episodes of one game at a time).
    """

    def __init__(self, actor, chunk: int, prefetch: int, stream: int | None = None):
        self.actor, self.chunk, self.prefetch, self.stream = actor, chunk, prefetch, stream
        self._pending: list[tuple] = []
        self._ready: deque = deque()
        self._in_flight: ray.ObjectRef | None = None
        self._key: tuple[int, int] | None = None          # (task, batch_size) of what is prefetched
        if stream is not None:
            # A collector (one writer among several) starting, or starting over after a restart: whatever
            # its stream held of an unfinished episode goes. Calls from one process run in order.
            actor.reset_stream.remote(stream)

    def _stream_of(self, slot: int | None):
        """The replay's stream for a step: this writer's, or per environment (slot) of a batched player."""
        return self.stream if slot is None else (self.stream, slot)

    def add(self, obs, action, reward, next_obs, terminated, truncated, task: int, slot: int | None = None) -> None:
        self._pending.append((obs[-1], action, reward, next_obs[-1], terminated, truncated, task, self._stream_of(slot)))
        if len(self._pending) >= self.chunk:
            self.flush()

    def flush(self) -> None:
        """Send the pending steps: one call per stream, each stream's steps in the order played."""
        by_key: dict = {}
        for row in self._pending:
            by_key.setdefault(row[7], []).append(row)
        for key, rows in by_key.items():
            cols = list(zip(*rows))
            self.actor.add.remote(FrameSteps(np.stack(cols[0]), np.array(cols[1], np.int64),
                                             np.array(cols[2], np.float32), np.stack(cols[3]),
                                             np.array(cols[4], np.bool_), np.array(cols[5], np.bool_),
                                             np.array(cols[6], np.int64)), stream=key)
        self._pending = []

    def abandon_episode(self, task: int, slot: int | None = None) -> None:
        """The episode in progress on `task` (in environment `slot`) was cut (a skipped non-finite step);
        see FrameReplayServer.abandon."""
        self.flush()
        self.actor.abandon.remote(task, self._stream_of(slot))

    def drain(self) -> None:
        """End of an M-step: send what is pending, drop what was prefetched (see RemoteReplay.drain)."""
        self.flush()
        self._ready.clear()
        self._in_flight, self._key = None, None

    def _request(self, batch_size: int, task: int, rng: np.random.Generator) -> None:
        self.flush()
        self._in_flight = self.actor.sample.remote(self.prefetch, batch_size, task, int(rng.integers(2**63)))
        self._key = (task, batch_size)

    def sample(self, batch_size: int, rng: np.random.Generator, task: int):
        if self._key != (task, batch_size):
            self._ready.clear()
            self._in_flight = None
        if not self._ready:
            if self._in_flight is None:
                self._request(batch_size, task, rng)
            batches = ray.get(self._in_flight)
            self._in_flight = None
            if batches is None:                 # nothing usable yet; ask again at the next update
                return None
            self._ready.extend(batches)
            self._request(batch_size, task, rng)
        return self._ready.popleft()

    def __getstate__(self):
        return {"actor": self.actor, "chunk": self.chunk, "prefetch": self.prefetch, "stream": self.stream}

    def __setstate__(self, state):
        self.__init__(state["actor"], state["chunk"], state["prefetch"], state["stream"])
