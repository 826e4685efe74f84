"""Replay for stacked-frame observations (Atari): each frame stored once, stacks rebuilt when sampled.

One `FrameRing` per (policy, game). An observation is `stack` frames, newest
last; the ring stores only each observation's newest frame, with the
action, reward and flags of the step taken from it, so a transition costs
one frame instead of two stacks (2 x 4 x 84 x 84 bytes). When an episode
ends, its final observation's frame is stored too, as a row that starts no
transition, so the last step's next state can be rebuilt.

Sampling draws rows uniformly among those that start a usable n-step
transition: the n-step reward sum stops at the episode's end; the next state
is the stack n steps on (or at the end of the episode); a stack never
reaches back before its episode's first frame (those frames are zeros, as in
the environment) and never into rows the ring has overwritten or not yet
written.

With `replay.persist` a FrameReplayServer logs every call that changes it
(steps added under their stream, episodes abandoned, streams reset) as
FrameLog rows, which observe.replay_segments puts on disk; replaying the log
in order into a fresh server rebuilds it exactly: rings, cursors and the
steps held back for unfinished episodes. Numpy only: no Ray, no files.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from emcluster_dist.replay import CopyableService, PendingSegments


@dataclass
class StackedBatch:
    """n-step transitions with rebuilt frame stacks: obs and next_obs uint8 [B, stack, H, W]."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray          # discounted sum of up to n rewards (float32)
    next_obs: np.ndarray
    discount: np.ndarray        # gamma^m, 0 where the episode terminated within the n steps
    task: np.ndarray


def frame_ring_bytes(capacity: int, frame_shape: tuple[int, ...]) -> int:
    """Memory of a full ring: one frame, an action, a reward and three small fields per row."""
    return capacity * (int(np.prod(frame_shape)) + 2 + 4 + 1 + 1 + 4)


def batch_bytes(batch_size: int, observation_space) -> int:
    """One update batch's stacks as the replay actor ships them: observation and next observation
    per row (StackedBatch; the per-row scalars are left out, under 0.1% of it)."""
    return batch_size * 2 * int(np.prod(observation_space.shape)) * observation_space.dtype.itemsize


class FrameRing:
    def __init__(self, capacity: int, frame_shape: tuple[int, int], stack: int, task: int = 0):
        if capacity < 2:
            raise ValueError(f"a frame replay needs capacity >= 2, got {capacity}")
        self.capacity, self.stack, self.task = capacity, stack, task
        self.frames = np.zeros((capacity, *frame_shape), np.uint8)
        self.action = np.zeros(capacity, np.int16)
        self.reward = np.zeros(capacity, np.float32)
        self.terminated = np.zeros(capacity, np.bool_)
        self.starts = np.zeros(capacity, np.bool_)     # a transition leaves this row (false: an episode's last frame)
        self.pos = np.zeros(capacity, np.int32)        # index of the row's frame within its episode
        self.size = 0
        self.cursor = 0                                # the next row to write
        self._episode_pos = 0

    def __len__(self) -> int:
        return self.size

    def _write(self, frame, action, reward, terminated, starts) -> None:
        i = self.cursor
        self.frames[i] = frame
        self.action[i], self.reward[i], self.terminated[i], self.starts[i] = action, reward, terminated, starts
        self.pos[i] = self._episode_pos
        self.cursor = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def add(self, obs: np.ndarray, action: int, reward: float, next_obs: np.ndarray, terminated: bool,
            truncated: bool) -> None:
        """One environment step from `obs` (a stack; its newest frame is stored)."""
        self._write(obs[-1], action, reward, terminated, True)
        self._episode_pos += 1
        if terminated or truncated:
            self._write(next_obs[-1], 0, 0.0, False, False)
            self._episode_pos = 0

    def cut(self) -> None:
        """End the episode in progress without a final step (skipped non-finite data): its newest row
        becomes the episode's last frame, so no transition reaches past it."""
        if self._episode_pos > 0:
            self.starts[(self.cursor - 1) % self.capacity] = False
            self._episode_pos = 0

    def _age(self, rows: np.ndarray) -> np.ndarray:
        """0 for the oldest stored row ... size-1 for the newest."""
        oldest = (self.cursor - self.size) % self.capacity
        return (rows - oldest) % self.capacity

    def _stacks(self, rows: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The observation stacks whose newest frames are `rows` (into `out`, [rows, stack, H, W], when
        given): slot j of a stack holds the frame stack-1-j rows back, or zeros where that reaches
        before the episode's first frame. One gather of all the stacks' frames, then the slots before
        each episode's start zeroed."""
        back = np.arange(self.stack - 1, -1, -1)                      # frames back, per slot
        index = ((rows[:, None] - back) % self.capacity).ravel()
        if out is None:
            out = np.empty((len(rows), self.stack, *self.frames.shape[1:]), np.uint8)
        # mode "clip": the indices are in range already, and numpy buffers `out` in its default mode
        # ("raise"), a 0.9 MB temporary per stack that costs page faults where freed memory is unmapped
        np.take(self.frames, index, axis=0, out=out.reshape(len(index), *self.frames.shape[1:]), mode="clip")
        out[self.pos[rows][:, None] < back] = 0
        return out

    def sample(self, batch_size: int, n_step: int, gamma: float, rng: np.random.Generator,
               reward_clip: float | None = None, out: tuple[np.ndarray, np.ndarray] | None = None) -> StackedBatch:
        """`batch_size` n-step transitions, uniformly among the usable ones (rejection sampling); each
        step's reward clipped to +-`reward_clip` first, if given (training only: stored rewards are raw).
        `out`: arrays for the observation and next-observation stacks to be written into."""
        if self.size < 2:
            raise ValueError("cannot sample from a frame replay with fewer than two frames")
        chosen: list[np.ndarray] = []
        need = batch_size
        for _ in range(1000):
            rows = rng.integers(0, self.size, max(2 * need, 16))
            rows = (rows + (self.cursor - self.size)) % self.capacity
            rows = rows[self._usable(rows, n_step)]
            chosen.append(rows[:need])
            need -= len(chosen[-1])
            if need == 0:
                break
        else:
            raise ValueError("no usable transition in the frame replay yet")
        rows = np.concatenate(chosen)
        reward = np.zeros(batch_size, np.float32)
        discount = np.ones(batch_size, np.float32)
        alive = np.ones(batch_size, np.bool_)
        nxt = rows.copy()
        for k in range(n_step):
            r = (rows + k) % self.capacity
            step_reward = self.reward[r[alive]]
            if reward_clip is not None:
                step_reward = np.clip(step_reward, -reward_clip, reward_clip)
            reward[alive] += discount[alive] * step_reward
            discount[alive] *= gamma
            nxt[alive] = (r[alive] + 1) % self.capacity
            ended = alive & self.terminated[r]
            discount[ended] = 0.0
            alive &= ~self.terminated[r] & self.starts[(r + 1) % self.capacity]
        obs_out, next_out = out if out is not None else (None, None)
        return StackedBatch(self._stacks(rows, obs_out), self.action[rows].astype(np.int64), reward,
                            self._stacks(nxt, next_out), discount, np.full(batch_size, self.task, np.int16))

    def _usable(self, rows: np.ndarray, n_step: int) -> np.ndarray:
        """Rows that start a transition whose stack history and n-step look-ahead are all stored."""
        age = self._age(rows)
        ok = self.starts[rows] & (age >= np.minimum(self.pos[rows], self.stack - 1))
        alive = ok.copy()
        for k in range(n_step):
            next_stored = age + k + 1 < self.size         # the row after step k holds its next frame
            ok &= ~alive | next_stored
            alive &= next_stored
            r = (rows + k) % self.capacity
            alive &= ~self.terminated[r] & self.starts[(r + 1) % self.capacity]
        return ok


class FrameReplay:
    """A policy's frame replay: one FrameRing per game, allocated when the game is first played.

    Batches come from the ring of the game being played (its head learns); while
    that ring has no usable transition yet (the first steps of a newly assigned
    game), from the fullest ring instead.
    """

    def __init__(self, capacity: int, frame_shape: tuple[int, int], stack: int, n_tasks: int, n_step: int,
                 gamma: float, reward_clip: float | None):
        self.capacity, self.frame_shape, self.stack = capacity, frame_shape, stack
        self.n_step, self.gamma, self.reward_clip = n_step, gamma, reward_clip
        self.rings: list[FrameRing | None] = [None] * n_tasks
        self._held: dict[object, list[tuple]] = {}       # stream -> the rows of its episode in progress

    def __len__(self) -> int:
        return sum(len(r) for r in self.rings if r is not None)

    def _ring(self, task: int) -> FrameRing:
        ring = self.rings[task]
        if ring is None:
            ring = self.rings[task] = FrameRing(self.capacity, self.frame_shape, self.stack, task)
        return ring

    def add(self, obs, action, reward, next_obs, terminated, truncated, task: int, stream=None) -> None:
        """One step. A ring rebuilds stacks and n-step returns from neighbouring rows, so each episode
        must be one unbroken run of rows: a single writer (`stream` None) writes as it plays; steps of
        several writers (collectors, or the environments of one batched player) each come under their
        own `stream` and are held back until that stream's episode ends, then written at once."""
        if stream is None:
            self._ring(task).add(obs, action, reward, next_obs, terminated, truncated)
            return
        held = self._held.setdefault(stream, [])
        held.append((obs[-1][None], action, reward, next_obs[-1][None], terminated, truncated, task))
        if terminated or truncated:
            for row in held:
                self._ring(row[6]).add(*row[:6])
            del self._held[stream]

    def sample(self, batch_size: int, rng: np.random.Generator, task: int,
               out: tuple[np.ndarray, np.ndarray] | None = None) -> StackedBatch | None:
        """A batch for `task`'s head (its stacks written into `out` when given), or None if no ring has
        a usable transition yet."""
        order = [task] + sorted((t for t, r in enumerate(self.rings) if r is not None and t != task),
                                key=lambda t: -len(self.rings[t]))
        for t in order:
            ring = self.rings[t]
            if ring is None or len(ring) < 2:
                continue
            try:
                return ring.sample(batch_size, self.n_step, self.gamma, rng, self.reward_clip, out)
            except ValueError:
                continue
        return None

    def abandon_episode(self, task: int, stream=None) -> None:
        """The writer's episode in progress on `task` was cut: a single writer's rows end there
        (FrameRing.cut); a stream's held rows are dropped."""
        if stream is not None:
            self._held.pop(stream, None)
        elif self.rings[task] is not None:
            self.rings[task].cut()

    def reset_stream(self, stream) -> int:
        """Drop what `stream` holds of an unfinished episode, and what its environments' streams
        `(stream, slot)` hold (a writer that starts over); returns how many streams held something."""
        keys = [k for k in self._held if k == stream or (isinstance(k, tuple) and k[0] == stream)]
        for key in keys:
            del self._held[key]
        return len(keys)

    def held_steps(self) -> int:
        """Steps held back for unfinished episodes, over all streams."""
        return sum(len(rows) for rows in self._held.values())


@dataclass
class FrameSteps:
    """Environment steps as the learner ships them to a replay actor: only each observation's newest
    frame and each next observation's newest frame travel, not the stacks."""

    frame: np.ndarray          # uint8 [n, H, W]
    action: np.ndarray
    reward: np.ndarray
    next_frame: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    task: np.ndarray

    def __len__(self) -> int:
        return len(self.action)

    def take(self, rows: slice) -> "FrameSteps":
        return FrameSteps(*(getattr(self, f.name)[rows] for f in fields(self)))


ADD, ABANDON, RESET = 0, 1, 2          # FrameLog.op: a step added, an episode abandoned, a stream reset
_NO_SLOT = -2                            # FrameLog.stream[:, 1] of a stream that is not (writer, slot)


def _stream_code(stream) -> tuple[int, int]:
    """A stream key (None, a writer's index, or (writer or None, environment slot)) as two integers."""
    base, slot = stream if isinstance(stream, tuple) else (stream, None)
    if (base is not None and int(base) < 0) or (slot is not None and int(slot) < 0):
        raise ValueError(f"a frame replay stream must be None, an index >= 0 or (index, slot >= 0): {stream!r}")
    return (-1 if base is None else int(base), _NO_SLOT if slot is None else int(slot))


def _stream_key(base: int, slot: int):
    writer = None if base == -1 else int(base)
    return writer if slot == _NO_SLOT else (writer, int(slot))


@dataclass
class FrameLog:
    """Calls made on a FrameReplayServer, one row each, as `replay.persist` puts them on disk: a step
    added (op ADD, with its frames, action, reward, flags and game), an episode abandoned (ABANDON, its
    game) or a stream reset (RESET), each under its stream (`_stream_code`). A step's next frame is kept
    only where the step ends an episode (zeros elsewhere): the only place a ring stores it."""

    op: np.ndarray             # int8 [n]
    stream: np.ndarray         # int64 [n, 2]
    frame: np.ndarray          # uint8 [n, *frame_shape]
    next_frame: np.ndarray
    action: np.ndarray         # int64
    reward: np.ndarray         # float32
    terminated: np.ndarray     # bool
    truncated: np.ndarray
    task: np.ndarray           # int64

    def __len__(self) -> int:
        return len(self.op)

    @staticmethod
    def of_steps(steps: FrameSteps, stream) -> "FrameLog":
        """The rows of `steps`, copied: a replay actor's FrameSteps are views of Ray's object store, which
        a row kept until its segment is written would otherwise pin there."""
        n = len(steps)
        ends = np.asarray(steps.terminated, np.bool_) | np.asarray(steps.truncated, np.bool_)
        next_frame = np.zeros(np.shape(steps.next_frame), np.uint8)       # untouched pages stay unallocated
        next_frame[ends] = steps.next_frame[ends]
        return FrameLog(np.full(n, ADD, np.int8), np.tile(np.array(_stream_code(stream), np.int64), (n, 1)),
                        np.array(steps.frame, np.uint8), next_frame, np.array(steps.action, np.int64),
                        np.array(steps.reward, np.float32), np.array(steps.terminated, np.bool_),
                        np.array(steps.truncated, np.bool_), np.array(steps.task, np.int64))

    @staticmethod
    def of_call(op: int, task: int, stream, frame_shape: tuple[int, ...]) -> "FrameLog":
        empty = np.zeros((1, *frame_shape), np.uint8)
        return FrameLog(np.array([op], np.int8), np.array([_stream_code(stream)], np.int64), empty, empty.copy(),
                        np.zeros(1, np.int64), np.zeros(1, np.float32), np.zeros(1, np.bool_),
                        np.zeros(1, np.bool_), np.array([task], np.int64))

    @staticmethod
    def concat(logs: list["FrameLog"]) -> "FrameLog":
        return FrameLog(*(np.concatenate([getattr(g, f.name) for g in logs]) for f in fields(FrameLog)))

    def calls(self):
        """(op, stream, rows) for each run of consecutive rows with the same op and stream, in order."""
        key = np.concatenate([self.op[:, None].astype(np.int64), self.stream], axis=1)
        cuts = np.flatnonzero((key[1:] != key[:-1]).any(axis=1)) + 1
        for lo, hi in zip([0, *cuts.tolist()], [*cuts.tolist(), len(self)]):
            yield int(self.op[lo]), _stream_key(*self.stream[lo].tolist()), slice(lo, hi)


class FrameReplayServer(CopyableService):
    """A policy's FrameReplay as a replay service (replay.ReplayService): what its replay actor runs,
    or its learner's LocalReplay calls in-process.

    Calls run one at a time in the order sent, as for ReplayServer; `sample`
    returns `n_batches` batches for one game's head, or None while no ring
    has a usable transition.

    A ring rebuilds stacks and n-step returns from neighbouring rows, so each
    episode must be written as one unbroken run of rows. With one writer (the
    learner playing its own episodes on one environment) steps are written as
    they come. Several writers (collector actors, runtime.collectors; the
    environments of a batched player, runtime.train_envs_per_actor) each add
    under their own `stream`: a stream's steps are held back until its episode
    ends, and the whole episode is then written at once (FrameReplay.add).

    With `segments` (observe.replay_segments.SegmentFiles, `replay.persist`)
    every call that changes the replay is logged (FrameLog) and goes to disk
    `segment_rows` rows at a time in the background; `persist` writes what is
    pending and returns the number of rows logged, and `restore(rows)` replays
    the log up to that count into a fresh replay, as ReplayServer does with
    its rows.
    """

    keyed_by_task = True           # a batch is for one game's head
    episodic = True                # stored episodes are whole: a cut one is reported (abandon)
    _buffer = "replay"

    def __init__(self, capacity: int, frame_shape: tuple[int, int], stack: int, n_tasks: int, n_step: int,
                 gamma: float, reward_clip: float | None, segments=None, segment_rows: int = 50_000):
        self.args = (capacity, tuple(frame_shape), stack, n_tasks, n_step, gamma, reward_clip)
        self.replay = FrameReplay(*self.args)
        self.segments = segments
        self.pending = PendingSegments(segments, segment_rows, FrameLog.concat)

    @property
    def rows(self) -> int:
        """Rows logged (with segments): steps added, episodes abandoned, streams reset."""
        return self.pending.rows

    @property
    def rings(self) -> list[FrameRing | None]:
        return self.replay.rings

    @staticmethod
    def pack(steps: list, stream_of) -> list[tuple[object, FrameSteps]]:
        """The steps as FrameSteps, one per stream (each stream's steps in the order played): only each
        observation's newest frame and each next observation's newest frame travel, not the stacks."""
        by_stream: dict = {}
        for t in steps:
            by_stream.setdefault(stream_of(t.slot), []).append(t)
        return [(stream, FrameSteps(np.stack([np.asarray(t.obs)[-1] for t in rows]),
                                    np.array([t.action for t in rows], np.int64),
                                    np.array([t.reward for t in rows], np.float32),
                                    np.stack([np.asarray(t.next_obs)[-1] for t in rows]),
                                    np.array([t.terminated for t in rows], np.bool_),
                                    np.array([t.truncated for t in rows], np.bool_),
                                    np.array([t.task for t in rows], np.int64)))
                for stream, rows in by_stream.items()]

    def _add(self, steps: FrameSteps, stream) -> None:
        for i in range(len(steps)):
            self.replay.add(steps.frame[i][None], int(steps.action[i]), float(steps.reward[i]),
                            steps.next_frame[i][None], bool(steps.terminated[i]), bool(steps.truncated[i]),
                            int(steps.task[i]), stream)

    # Each call's log row (replay.persist; without segments none is built) is made before the replay
    # changes, so that a stream the log cannot hold is refused with the replay as it was.

    def add(self, steps: FrameSteps, stream=None) -> int:
        log = FrameLog.of_steps(steps, stream) if self.segments is not None else None
        self._add(steps, stream)
        if log is not None:
            self.pending.add(log)
        return len(self.replay)

    def abandon(self, task: int, stream=None) -> None:
        """The writer's episode in progress on `task` was cut (FrameReplay.abandon_episode)."""
        log = FrameLog.of_call(ABANDON, task, stream, self.replay.frame_shape) if self.segments is not None else None
        self.replay.abandon_episode(task, stream)
        if log is not None:
            self.pending.add(log)

    def reset_stream(self, stream) -> None:
        """Drop what `stream` (and its environments' streams) holds of an unfinished episode. Logged only
        where it dropped something: a writer that starts with nothing held (every new collector's client
        resets its stream) leaves the log as it was, so a resumed run's row counts are the uninterrupted
        run's."""
        log = FrameLog.of_call(RESET, 0, stream, self.replay.frame_shape) if self.segments is not None else None
        if self.replay.reset_stream(stream) and log is not None:
            self.pending.add(log)

    def held_steps(self) -> int:
        return self.replay.held_steps()

    def draw(self, n_batches: int, batch_size: int, task: int, rng: np.random.Generator,
             reuse: bool = False) -> list[StackedBatch] | None:
        """`n_batches` batches for `task`'s head, drawn with `rng`. With `reuse` their stacks are built
        in arrays this server keeps and the next such call overwrites (the caller must be done with
        them, or copy them, by then); otherwise in fresh ones. Fresh arrays cost a page fault per 4 KB
        where the allocator unmaps freed memory (58 MB for atari12's 32 batches), more than the
        stacks' gather (docs/scaling.md). Same batches either way."""
        if reuse:
            shape = (n_batches, 2, batch_size, self.replay.stack, *self.replay.frame_shape)
            if getattr(self, "_out", None) is None or self._out.shape != shape:
                self._out = np.empty(shape, np.uint8)
            batches = [self.replay.sample(batch_size, rng, task, out=(self._out[i, 0], self._out[i, 1]))
                       for i in range(n_batches)]
        else:
            batches = [self.replay.sample(batch_size, rng, task) for _ in range(n_batches)]
        return None if any(b is None for b in batches) else batches

    def sample(self, n_batches: int, batch_size: int, task: int, seed: int) -> list[StackedBatch] | None:
        """`n_batches` batches (draw) for a client in another process, in reused arrays: the call's result
        is copied out (to Ray's object store) before the next call runs."""
        return self.draw(n_batches, batch_size, task, np.random.default_rng(seed), reuse=True)

    def size(self) -> int:
        return len(self.replay)

    def sizes(self) -> list[int]:
        return [0 if r is None else len(r) for r in self.replay.rings]

    def persist(self) -> int:
        """Put every row logged so far on disk; returns how many there are."""
        return self.pending.persist()

    def restore(self, rows: int) -> int:
        """Rebuild the replay from disk as it was after `rows` logged rows (the calls replayed in order);
        later rows on disk are dropped."""
        self.replay = FrameReplay(*self.args)
        self.pending.restart(0)
        for log in self.segments.read_frames(rows, self.replay.frame_shape):
            for op, stream, rows_of in log.calls():
                if op == ADD:
                    self._add(FrameSteps(log.frame[rows_of], log.action[rows_of], log.reward[rows_of],
                                         log.next_frame[rows_of], log.terminated[rows_of], log.truncated[rows_of],
                                         log.task[rows_of]), stream)
                else:
                    for task in log.task[rows_of].tolist():
                        if op == ABANDON:
                            self.replay.abandon_episode(task, stream)
                        else:
                            self.replay.reset_stream(stream)
        self.segments.drop_from(rows)
        self.pending.restart(rows)
        return len(self.replay)
