"""Frame replay: one stored frame per step, stacks rebuilt at sampling, correct across episode ends."""

import numpy as np
import pytest

from emcluster_dist.frame_replay import FrameRing, frame_ring_bytes


STACK = 3


def obs_of(frames):
    """The stack whose frames are the integers `frames` (0 = the zero frame), as 1x1 images."""
    return np.array(frames, np.uint8).reshape(STACK, 1, 1)


def play(ring, episodes):
    """Episodes of (length, how they end): frame values count up from 1 over the whole play."""
    value = 1
    for length, end in episodes:
        hist = [0] * (STACK - 1) + [value]
        for t in range(length):
            value += 1
            nxt = hist[1:] + [value]
            last = t == length - 1
            ring.add(obs_of(hist[-STACK:]), action=t, reward=float(hist[-1]), next_obs=obs_of(nxt[-STACK:]),
                     terminated=last and end == "term", truncated=last and end == "trunc")
            hist = nxt
        value += 1


def stacks(batch):
    return [tuple(int(x) for x in s.reshape(-1)) for s in batch.obs], [tuple(int(x) for x in s.reshape(-1))
                                                                        for s in batch.next_obs]


def test_each_step_stores_one_frame_and_an_episode_end_stores_the_last_frame():
    ring = FrameRing(100, (1, 1), STACK)
    play(ring, [(3, "term"), (2, "trunc")])
    assert len(ring) == 3 + 1 + 2 + 1
    assert ring.frames[:7, 0, 0].tolist() == [1, 2, 3, 4, 5, 6, 7]     # 4 and 7: the episodes' last frames
    assert ring.starts[:7].tolist() == [True, True, True, False, True, True, False]


def test_stacks_are_zero_padded_at_episode_starts_and_never_mix_episodes():
    ring = FrameRing(100, (1, 1), STACK)
    play(ring, [(3, "term"), (4, "trunc")])
    b = ring.sample(400, 1, 0.9, np.random.default_rng(0))
    obs, nxt = stacks(b)
    seen = set(zip(obs, nxt, [round(float(d), 3) for d in b.discount]))
    assert ((0, 0, 1), (0, 1, 2), 0.9) in seen          # the first step of episode 1
    assert ((1, 2, 3), (2, 3, 4), 0.0) in seen          # its terminal step: discount 0
    assert ((0, 0, 5), (0, 5, 6), 0.9) in seen          # episode 2 starts from zeros, not from episode 1
    assert ((6, 7, 8), (7, 8, 9), 0.9) in seen          # its last step is cut (truncated): it bootstraps
    assert len(seen) == 7


def test_n_step_returns_stop_at_the_episode_end():
    ring = FrameRing(100, (1, 1), STACK)
    play(ring, [(4, "term"), (3, "trunc")])
    b = ring.sample(500, 3, 0.5, np.random.default_rng(1))
    obs, nxt = stacks(b)
    got = {(o, n): (float(r), float(d)) for o, n, r, d in zip(obs, nxt, b.reward, b.discount)}
    # from frame 1: rewards 1, 2, 3 (each step's reward is its frame's value), next state three steps on
    assert got[((0, 0, 1), (2, 3, 4))] == (1 + 0.5 * 2 + 0.25 * 3, 0.125)
    # from frame 3: rewards 3 and 4, the second terminal: discount 0
    assert got[((1, 2, 3), (3, 4, 5))] == (3 + 0.5 * 4, 0.0)
    # episode 2 (frames 6, 7, 8, last frame 9) is truncated: from frame 7, two steps to its end, then bootstrap
    assert got[((0, 6, 7), (7, 8, 9))] == (7 + 0.5 * 8, 0.25)


def test_the_episode_in_progress_and_overwritten_history_are_never_sampled():
    ring = FrameRing(6, (1, 1), STACK)
    play(ring, [(4, "term"), (4, "trunc")])             # 10 rows into 6: rows of episode 1 are gone
    b = ring.sample(300, 1, 0.9, np.random.default_rng(2))
    obs, _ = stacks(b)
    assert all(6 <= o[-1] <= 9 for o in obs)             # only episode 2's steps (frames 6-9, last frame 10)
    assert (0, 0, 6) in obs                             # ... its first one padded with zeros
    ring2 = FrameRing(100, (1, 1), STACK)
    ring2.add(obs_of([0, 0, 1]), 0, 1.0, obs_of([0, 1, 2]), False, False)
    ring2.add(obs_of([0, 1, 2]), 0, 1.0, obs_of([1, 2, 3]), False, False)
    b = ring2.sample(50, 1, 0.9, np.random.default_rng(0))
    assert {tuple(s.reshape(-1)) for s in b.obs} == {(0, 0, 1)}   # the newest step's next frame is not stored yet
    with pytest.raises(ValueError, match="fewer than two"):
        FrameRing(10, (1, 1), STACK).sample(1, 1, 0.9, np.random.default_rng(0))


def test_memory_of_a_ring():
    assert frame_ring_bytes(300_000, (84, 84)) == 300_000 * (84 * 84 + 12)


def test_a_cut_episode_ends_at_its_newest_row_and_no_transition_reaches_past_it():
    ring = FrameRing(100, (1, 1), STACK)
    for stack in ([0, 0, 1], [0, 1, 2], [1, 2, 3]):     # three steps, then a non-finite one (not stored)
        ring.add(obs_of(stack), 0, 1.0, obs_of([0, 0, 0]), False, False)
    ring.cut()
    assert ring.starts[:3].tolist() == [True, True, False]     # frame 3 is now the episode's last frame
    ring.add(obs_of([0, 0, 7]), 0, 1.0, obs_of([0, 7, 8]), True, False)   # the next episode starts at 0
    assert ring.pos[3] == 0
    obs, nxt = stacks(ring.sample(200, 3, 0.5, np.random.default_rng(0)))
    assert set(zip(obs, nxt)) == {((0, 0, 1), (1, 2, 3)), ((0, 1, 2), (1, 2, 3)), ((0, 0, 7), (0, 7, 8))}


def steps_of(values, task=0, end_at=()):
    """FrameSteps of 1x1 frames `values` (next frame value + 1), episodes ending after indices `end_at`."""
    from emcluster_dist.frame_replay import FrameSteps

    v = np.array(values, np.uint8).reshape(-1, 1, 1)
    n = len(values)
    trunc = np.zeros(n, np.bool_)
    trunc[list(end_at)] = True
    return FrameSteps(v, np.array(values), np.ones(n, np.float32), v + 1, np.zeros(n, np.bool_), trunc,
                      np.full(n, task))


def test_writers_on_their_own_streams_store_each_episode_as_one_unbroken_run():
    from emcluster_dist.frame_replay import FrameReplayServer

    def server():
        return FrameReplayServer(100, (1, 1), STACK, 1, 1, 0.9, None)

    mixed = server()
    # two collectors' chunks interleaved: stream 1 plays 10, 11 | 12 (ends); stream 2 plays 20 | 21, 22 (ends), 23
    mixed.add(steps_of([10, 11]), stream=1)
    mixed.add(steps_of([20]), stream=2)
    assert len(mixed.replay) == 0 and mixed.held_steps() == 3            # nothing written mid-episode
    mixed.add(steps_of([12], end_at=[0]), stream=1)
    mixed.add(steps_of([21, 22, 23], end_at=[1]), stream=2)
    assert mixed.held_steps() == 1                                       # 23 starts stream 2's next episode
    alone = server()
    alone.add(steps_of([10, 11, 12], end_at=[2]))
    alone.add(steps_of([20, 21, 22], end_at=[2]))
    a, b = mixed.replay.rings[0], alone.replay.rings[0]
    assert len(a) == len(b) == 8
    for field in ("frames", "action", "starts", "pos", "terminated"):
        np.testing.assert_array_equal(getattr(a, field)[:8], getattr(b, field)[:8])
    mixed.reset_stream(2)                                                # a collector starting over
    assert mixed.held_steps() == 0
    mixed.add(steps_of([30]), stream=(5, 0))                             # collector 5's environments 0 and 1
    mixed.add(steps_of([31, 32]), stream=(5, 1))
    mixed.add(steps_of([40]), stream=6)
    mixed.reset_stream(5)                                                # ... starting over: both go
    assert mixed.held_steps() == 1
    mixed.abandon(0, stream=1)                                           # nothing held: nothing changes
    assert len(mixed.replay) == 8


def _stacks_by_slot(ring, rows, out=None):
    """FrameRing._stacks as it was before the one-gather version: a masked copy per stack slot."""
    stacks = np.zeros((len(rows), ring.stack, *ring.frames.shape[1:]), np.uint8)
    for k in range(ring.stack):
        back = (rows - k) % ring.capacity
        ok = ring.pos[rows] >= k
        stacks[ok, ring.stack - 1 - k] = ring.frames[back[ok]]
    return stacks


def test_the_servers_batches_built_in_reused_arrays_are_the_batches_of_before(monkeypatch):
    from emcluster_dist.frame_replay import FrameReplayServer, FrameSteps

    rng = np.random.default_rng(0)

    def filled():
        server = FrameReplayServer(700, (6, 5), 4, 2, 3, 0.9, 1.0)
        for task in (0, 1):                 # episodes of 1..40 steps, more than a ring holds
            for _ in range(40):
                n = int(rng.integers(1, 40))
                frames = rng.integers(0, 255, (n, 6, 5), dtype=np.uint8)
                end = np.zeros(n, np.bool_)
                end[-1] = True
                terminated = end & (rng.random() < 0.5)
                server.add(FrameSteps(frames, rng.integers(0, 4, n), rng.normal(size=n).astype(np.float32),
                                      frames[::-1].copy(), terminated, end & ~terminated, np.full(n, task)))
        return server

    state = rng.bit_generator.state
    server = filled()
    calls = ((0, 3), (1, 4), (0, 5))
    # each call's batches copied before the next call, which reuses the arrays (as Ray copies them out)
    got = [[{k: np.copy(v) for k, v in vars(b).items()} for b in server.sample(8, 16, task, seed)]
           for task, seed in calls]
    rng.bit_generator.state = state
    monkeypatch.setattr(FrameRing, "_stacks", _stacks_by_slot)
    before = filled()
    for batches, (task, seed) in zip(got, calls):
        want = before.draw(8, 16, task, np.random.default_rng(seed))
        assert len(batches) == len(want) == 8
        for b, w in zip(batches, want):
            for k, v in vars(w).items():
                np.testing.assert_array_equal(b[k], v, err_msg=k)
    assert any((w.obs == 0).any() and (w.obs != 0).any() for w in want)     # zero-padded starts were drawn


def test_a_learner_holding_its_frame_replay_draws_the_same_batches_into_reused_arrays():
    from emcluster_dist.frame_replay import FrameReplayServer, FrameSteps
    from emcluster_dist.replay import LocalReplay

    rng = np.random.default_rng(3)
    server = FrameReplayServer(500, (6, 5), 4, 2, 3, 0.9, None)
    for task in (0, 1):
        for _ in range(20):
            n = int(rng.integers(2, 30))
            frames = rng.integers(0, 255, (n, 6, 5), dtype=np.uint8)
            end = np.zeros(n, np.bool_)
            end[-1] = True
            server.add(FrameSteps(frames, rng.integers(0, 4, n), rng.normal(size=n).astype(np.float32), frames,
                                  end, np.zeros(n, np.bool_), np.full(n, task)))
    local = LocalReplay(server)                     # replay.actor false: the learner's own process
    mine, theirs = np.random.default_rng(11), np.random.default_rng(11)
    first = None
    for task in (0, 1, 0, 1):
        got = local.sample(16, mine, task)
        want = server.draw(1, 16, task, theirs)[0]        # fresh arrays
        for k, v in vars(want).items():
            np.testing.assert_array_equal(getattr(got, k), v, err_msg=k)
        first = first if first is not None else got.obs
        assert got.obs is first or np.shares_memory(got.obs, first)       # no allocation per update


def _ring_state(server) -> list:
    return [None if r is None else (r.size, r.cursor, r._episode_pos, r.frames.copy(), r.action.copy(),
                                    r.reward.copy(), r.terminated.copy(), r.starts.copy(), r.pos.copy())
            for r in server.rings]


def _assert_same(a, b) -> None:
    for x, y in zip(_ring_state(a), _ring_state(b), strict=True):
        assert (x is None) == (y is None)
        if x is not None:
            assert x[:3] == y[:3]
            for u, v in zip(x[3:], y[3:]):
                np.testing.assert_array_equal(u, v)
    assert {k: len(v) for k, v in a.replay._held.items()} == {k: len(v) for k, v in b.replay._held.items()}
    for k, rows in a.replay._held.items():
        for r, s in zip(rows, b.replay._held[k], strict=True):
            ends = r[4] or r[5]                   # a held step's next frame is stored only at its episode's end
            for i, (u, v) in enumerate(zip(r, s, strict=True)):
                if i != 3 or ends:
                    np.testing.assert_array_equal(u, v)


def test_a_persisted_frame_replay_is_restored_exactly_held_episodes_and_later_calls_included(tmp_path):
    """replay.persist for a frame replay: every call that changes it (steps under their streams, an
    abandoned episode, a reset stream) is logged to disk; restore(rows) replays the log to that count into
    a fresh server (rings, cursors and held-back steps as they were), drops the rows past it, and the
    restored server then goes on exactly as the one that never stopped."""
    from emcluster_dist.frame_replay import FrameReplayServer, FrameSteps
    from emcluster_dist.observe.replay_segments import SegmentFiles

    def calls(rng, n_calls):
        for _ in range(n_calls):
            kind = rng.random()
            stream = [None, 0, 1, (0, 1), (None, 2)][int(rng.integers(5))]
            if kind < 0.05:
                yield "abandon", (int(rng.integers(3)), stream)
            elif kind < 0.08:
                yield "reset_stream", (stream,)
            else:
                n = int(rng.integers(1, 12))
                frames = rng.integers(0, 255, (n, 3, 4), dtype=np.uint8)
                end = rng.random(n) < 0.15
                terminated = end & (rng.random(n) < 0.5)
                yield "add", (FrameSteps(frames, rng.integers(0, 4, n), rng.normal(size=n).astype(np.float32),
                                         rng.integers(0, 255, (n, 3, 4), dtype=np.uint8), terminated,
                                         end & ~terminated, rng.integers(0, 3, n)), stream)

    def server(root):
        return FrameReplayServer(150, (3, 4), 2, 3, 2, 0.9, None, segments=SegmentFiles(root), segment_rows=37)

    plain = FrameReplayServer(150, (3, 4), 2, 3, 2, 0.9, None)        # without segments: the same replay
    whole, cut = server(tmp_path / "whole"), server(tmp_path / "cut")
    first, later = list(calls(np.random.default_rng(0), 120)), list(calls(np.random.default_rng(1), 60))
    for name, args in first:
        for s in (plain, whole, cut):
            getattr(s, name)(*args)
    assert plain.rows == 0 and cut.held_steps() > 0              # episodes in progress at the checkpoint
    rows = cut.persist()
    assert rows == whole.persist() > 150
    from emcluster_dist.frame_replay import ABANDON, RESET
    ops = np.concatenate([log.op for log in SegmentFiles(tmp_path / "cut").read_frames(rows, (3, 4))])
    assert (ops == ABANDON).any() and (ops == RESET).any()       # each kind of call is in the log
    for name, args in later[:30]:                                # an attempt that is redone: its rows are dropped
        getattr(cut, name)(*args)
    cut.persist()
    restored = server(tmp_path / "cut")
    assert restored.restore(rows) == whole.size()
    _assert_same(restored, whole)
    _assert_same(plain, whole)
    assert sum(e - s for s, e, _ in SegmentFiles(tmp_path / "cut").segments()) == rows
    for name, args in later:
        for s in (restored, whole):
            getattr(s, name)(*args)
    _assert_same(restored, whole)
    assert restored.persist() == whole.persist()
    for task in range(3):
        a, b = restored.sample(2, 8, task, seed=task), whole.sample(2, 8, task, seed=task)
        assert (a is None) == (b is None)
        for x, y in zip(a or [], b or []):
            for k, v in vars(x).items():
                np.testing.assert_array_equal(v, getattr(y, k))
    again = server(tmp_path / "cut")
    again.restore(restored.rows)
    _assert_same(again, whole)
    size = whole.size()
    with pytest.raises(ValueError, match="stream must be None, an index >= 0"):   # -1 would read back as None
        whole.add(steps_of([1], end_at=[0]), stream=-1)
    assert whole.size() == size and whole.persist() == restored.rows             # refused before any change


def test_a_childs_frame_replay_copied_from_its_parents_segments_is_the_parents_replay(tmp_path):
    """em.n_policies grow with a frame replay (IQN): the child's replay rebuilt from a copy of its
    parent's log on disk has the parent's rings, cursors and held steps; then the two go apart."""
    from emcluster_dist.frame_replay import FrameReplayServer
    from emcluster_dist.observe.replay_segments import SegmentFiles

    def server(root):
        return FrameReplayServer(40, (1, 1), 2, 2, 2, 0.9, None, segments=SegmentFiles(root), segment_rows=7)

    parent = server(tmp_path / "p")
    for i in range(6):
        parent.add(steps_of([i, i + 1, i + 2, i + 3, i + 4], task=i % 2, end_at=[4]), stream=i % 2)
    parent.add(steps_of([9, 9], task=1), stream=1)         # an episode in progress, held back
    rows = parent.persist()
    child = server(tmp_path / "c")
    assert child.adopt(SegmentFiles(tmp_path / "p"), rows, SegmentFiles(tmp_path / "c" / "life_000001")) == parent.size()
    _assert_same(child, parent)
    assert child.held_steps() == parent.held_steps() == 2
    child.add(steps_of([0] * 3, end_at=[2]), stream=0)
    assert child.size() == parent.size() + 4 and child.persist() == rows + 3     # 3 steps and the last frame
