"""The learner's (and a collector's) side of a replay actor: chunked adds and prefetched batches, for
either replay family (replay.ReplayService: the ring replay and the frame replay).

Per-batch Ray calls cost as much as a small TD3 update (docs/results.md), so
the client never makes one per step: steps are sent in chunks of `chunk` (fire
and forget; the service's `pack` makes the calls: one batch of rows, or frames
per stream), and batches are fetched `prefetch` at a time, with the next
request already in flight while the learner trains on the current ones.
Calls from one client run on the actor in the order sent, so every sample
request sees all steps added before it; a prefetched batch is at most
`prefetch` updates older than the newest steps. Each request carries a seed
from the learner's stream, and `drain` at the end of every M-step drops what
was prefetched, so the batches are reproducible.

A frame replay's step travels as its two newest frames (frame_replay.FrameSteps),
14 KB at 84 x 84 instead of two 28 KB stacks, and its batches are for one
game's head: when the learner moves to another game the prefetched ones are
dropped and fetched anew (an M-step plays whole episodes of one game at a time).
"""
from __future__ import annotations

from collections import deque

import numpy as np
import ray

from emcluster_dist.replay import stream_of
from emcluster_dist.types import Transition


class Tape:
    """Stands in for a replay actor's handle in a collector under runtime.collector_order fixed: it
    records the calls the collector's client makes (`actor.add.remote(...)` and the like) instead of
    sending them; each round hands them to the learner (`take`), which makes them on the real actor
    (RemoteReplay.forward) in the order the rounds were handed out, so the replay's contents at every
    sample request do not depend on timing."""

    def __init__(self):
        self.calls: list[tuple[str, tuple, dict]] = []

    def __getattr__(self, name: str):
        if name.startswith("_") or name == "calls":
            raise AttributeError(name)
        return _Recorded(self.calls, name)

    def take(self) -> list[tuple[str, tuple, dict]]:
        calls, self.calls = self.calls, []
        return calls


class _Recorded:
    def __init__(self, calls: list, name: str):
        self.calls, self.name = calls, name

    def remote(self, *args, **kwargs) -> None:
        self.calls.append((self.name, args, kwargs))


class RemoteReplay:
    """A client of the replay actor `actor`, which runs the replay service class `service`; `stream`
    names this writer when several write to one replay (collectors), so that a frame replay keeps each
    writer's episodes whole."""

    def __init__(self, actor, service: type, chunk: int, prefetch: int, stream: int | None = None):
        self.actor, self.service, self.chunk, self.prefetch, self.stream = actor, service, chunk, prefetch, stream
        self._stream_of = stream_of(stream)
        self._pending: list[Transition] = []
        self._ready: deque = deque()
        self._in_flight: ray.ObjectRef | None = None
        self._key: tuple | None = None          # (task or None, batch_size) of what is prefetched
        if stream is not None:
            # A writer (one among several) starting, or starting over after a restart: whatever its stream
            # held of an unfinished episode goes. Calls from one process run in order.
            actor.reset_stream.remote(stream)

    def add(self, t: Transition) -> None:
        self._pending.append(t)
        if len(self._pending) >= self.chunk:
            self.flush()

    def flush(self) -> None:
        """Send the pending steps now (one call per stream, each stream's steps in the order played)."""
        for stream, batch in self.service.pack(self._pending, self._stream_of):
            self.actor.add.remote(batch, stream=stream)
        self._pending = []

    def forward(self, calls: list[tuple[str, tuple, dict]]) -> None:
        """Make a collector's recorded calls (Tape) on the replay actor, after this client's own."""
        self.flush()
        for name, args, kwargs in calls:
            getattr(self.actor, name).remote(*args, **kwargs)

    def recorded(self) -> list[tuple[str, tuple, dict]]:
        """The calls recorded since the last time, where this client writes to a Tape (else none)."""
        self.flush()
        return self.actor.take() if isinstance(self.actor, Tape) else []

    def abandon_episode(self, task: int, slot: int | None = None) -> None:
        """The episode in progress on `task` (in environment `slot`) was cut (a skipped non-finite step);
        a replay whose episodes must be whole is told (ReplayService.abandon)."""
        if self.service.episodic:
            self.flush()
            self.actor.abandon.remote(task, self._stream_of(slot))

    def size(self) -> int:
        """The rows the replay holds, this client's pending ones sent first."""
        self.flush()
        return int(ray.get(self.actor.size.remote()))

    def drain(self) -> None:
        """End of an M-step: send the pending steps and drop prefetched batches, so that the next
        M-step's batches depend only on its own stream (a resumed or redone M-step draws the same)."""
        self.flush()
        self._ready.clear()
        self._in_flight, self._key = None, None

    def _request(self, key: tuple, rng: np.random.Generator) -> None:
        self.flush()
        task, batch_size = key
        self._in_flight = self.actor.sample.remote(self.prefetch, batch_size, task, int(rng.integers(2**63)))
        self._key = key

    def sample(self, batch_size: int, rng: np.random.Generator, task: int | None = None):
        """A batch (for `task`'s head where batches are per task), or None while nothing is usable yet."""
        key = (task if self.service.keyed_by_task else None, batch_size)
        if self._key != key:
            self._ready.clear()
            self._in_flight = None
        if not self._ready:
            if self._in_flight is None:
                self._request(key, rng)
            batches = ray.get(self._in_flight)
            self._in_flight = None
            if batches is None:                 # nothing usable yet; ask again at the next update
                return None
            self._ready.extend(batches)
            self._request(key, rng)             # the next batches are fetched while these train
        return self._ready.popleft()

    def __getstate__(self):
        # Shipped to the learner or collector actor before any use: only the handle and the settings travel.
        return {"actor": self.actor, "service": self.service, "chunk": self.chunk, "prefetch": self.prefetch,
                "stream": self.stream}

    def __setstate__(self, state):
        self.__init__(state["actor"], state["service"], state["chunk"], state["prefetch"], state["stream"])
