import numpy as np
import pytest

from emcluster_dist.replay import RingStorage, bytes_per_transition, uniform_indices
from emcluster_dist.types import TransitionBatch



def batch(start, n):
    i = np.arange(start, start + n, dtype=np.float32)
    return TransitionBatch(np.stack([i, -i], 1), i[:, None] * 0.5, i, np.stack([i + 1, -i - 1], 1),
                           (i % 3 == 0), (i % 4).astype(np.int16))


def test_ring_keeps_the_newest_rows_with_their_task_ids():
    ring = RingStorage(5, (2,), (1,))
    ring.add(batch(0, 3))
    assert len(ring) == 3 and ring.cursor == 3
    ring.add(batch(3, 4))                     # wraps: rows hold 5, 6, 2, 3, 4
    assert len(ring) == 5 and ring.cursor == 2
    assert sorted(ring.reward.tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    got = ring.gather(np.array([0, 1]))
    assert got.reward.tolist() == [5.0, 6.0] and got.task.tolist() == [1, 2]
    assert got.obs.tolist() == [[5.0, -5.0], [6.0, -6.0]] and got.terminated.tolist() == [False, True]


def test_a_chunk_longer_than_the_capacity_keeps_its_tail():
    ring = RingStorage(4, (2,), (1,))
    ring.add(batch(0, 10))
    assert len(ring) == 4 and sorted(ring.reward.tolist()) == [6.0, 7.0, 8.0, 9.0]


def test_uniform_sampling_covers_the_stored_rows_only():
    rows = uniform_indices(7, 5000, np.random.default_rng(0))
    assert rows.min() == 0 and rows.max() == 6
    assert (abs(np.bincount(rows) - 5000 / 7) < 120).all()
    with pytest.raises(ValueError, match="empty"):
        uniform_indices(0, 1, np.random.default_rng(0))


def test_bytes_per_transition():
    assert bytes_per_transition((3,), (1,)) == 4 * (3 + 3 + 1 + 1) + 1 + 2 == 35     # the pendulum (docs)


def test_segments_round_trip_rebuilds_the_rings_exactly(tmp_path):
    from emcluster_dist.observe.replay_segments import SegmentFiles
    from emcluster_dist.replay import ReplayServer

    server = ReplayServer(5, (2,), (1,), n_tasks=4, segments=SegmentFiles(tmp_path / "r"), segment_rows=3)
    for start in range(0, 11, 2):
        server.add(batch(start, 2))
    assert server.persist() == 12
    names = sorted(p.name for p in (tmp_path / "r").iterdir())
    assert names[0] == "seg_000000000000_000000000004.arrow" and names[-1].endswith("_000000000012.arrow")
    restored = ReplayServer(5, (2,), (1,), n_tasks=4, segments=SegmentFiles(tmp_path / "r"))
    restored.restore(12)
    for a, b in zip(server.store.rings, restored.store.rings):
        assert (a.size, a.cursor) == (b.size, b.cursor)
        np.testing.assert_array_equal(a.obs, b.obs)
        np.testing.assert_array_equal(a.task, b.task)


def test_restoring_to_an_earlier_count_drops_the_later_rows_from_disk(tmp_path):
    from emcluster_dist.observe.replay_segments import SegmentFiles
    from emcluster_dist.replay import ReplayServer

    server = ReplayServer(100, (2,), (1,), segments=SegmentFiles(tmp_path), segment_rows=4)
    server.add(batch(0, 10))
    server.persist()
    server.restore(7)                             # rows 7.. belonged to an attempt that is redone
    assert server.rows == 7 and sorted(server.store.rings[0].reward[:7].tolist()) == list(range(7))
    assert max(int(p.name.split("_")[2].split(".")[0]) for p in tmp_path.iterdir()) == 7
    server.add(batch(100, 3))
    assert server.persist() == 10
    again = ReplayServer(100, (2,), (1,), segments=SegmentFiles(tmp_path))
    again.restore(10)
    assert again.store.rings[0].reward[:10].tolist() == [*range(7), 100.0, 101.0, 102.0]


def test_missing_segments_are_an_error_not_a_silent_gap(tmp_path):
    from emcluster_dist.observe.replay_segments import SegmentFiles
    from emcluster_dist.replay import ReplayServer

    server = ReplayServer(100, (2,), (1,), segments=SegmentFiles(tmp_path), segment_rows=4)
    for start in (0, 4, 8):
        server.add(batch(start, 4))
    server.persist()
    sorted(tmp_path.iterdir())[0].unlink()
    with pytest.raises(OSError, match="replay rows 0..4 are missing"):
        ReplayServer(100, (2,), (1,), segments=SegmentFiles(tmp_path)).restore(12)
    with pytest.raises(OSError, match="holds 12 rows on disk, 20 were expected"):
        s2 = SegmentFiles(tmp_path / "b")
        full = ReplayServer(100, (2,), (1,), segments=s2, segment_rows=4)
        full.add(batch(0, 12))
        full.persist()
        ReplayServer(100, (2,), (1,), segments=SegmentFiles(tmp_path / "b")).restore(20)


def test_a_childs_replay_is_a_copy_of_its_parents_on_disk_or_in_memory_and_fills_apart(tmp_path):
    """em.n_policies grow: a child's replay becomes its parent's rows, by copying the parent's segments
    into the child's own directory (replay.persist; a straddling segment cut, what the directory held
    before gone) or by handing the buffer over; either way it then fills apart from the parent's, and
    the child's own directory restores it."""
    import copy

    from emcluster_dist.observe.replay_segments import SegmentFiles
    from emcluster_dist.replay import ReplayServer

    parent = ReplayServer(6, (2,), (1,), segments=SegmentFiles(tmp_path / "p"), segment_rows=4)
    for start in range(0, 10, 2):
        parent.add(batch(start, 2))
    rows = parent.persist()
    parent.add(batch(50, 3))                           # rows after the copy's count are not copied
    parent.persist()
    child = ReplayServer(6, (2,), (1,), segments=SegmentFiles(tmp_path / "c0"), segment_rows=4)
    child.add(batch(90, 5))                            # the slot's earlier life
    child.persist()
    stale = SegmentFiles(tmp_path / "c1")
    stale.write(0, batch(70, 3))                       # a copy made before a resume redid it
    stale.flush()
    assert child.adopt(SegmentFiles(tmp_path / "p"), rows, SegmentFiles(tmp_path / "c1")) == 6
    assert sorted(child.store.rings[0].reward.tolist()) == [4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
    assert [(s, e) for s, e, _ in SegmentFiles(tmp_path / "c1").segments()] == [(0, 4), (4, 8), (8, 10)]
    assert [(s, e) for s, e, _ in SegmentFiles(tmp_path / "c0").segments()] == [(0, 5)]   # the earlier life's stay
    child.add(batch(20, 1))
    assert child.persist() == rows + 1 and parent.size() == 6
    assert 20.0 not in parent.store.rings[0].reward and 52.0 not in child.store.rings[0].reward
    again = ReplayServer(6, (2,), (1,), segments=SegmentFiles(tmp_path / "c1"))
    again.restore(rows + 1)
    np.testing.assert_array_equal(again.store.rings[0].reward, child.store.rings[0].reward)
    assert again.store.rings[0].cursor == child.store.rings[0].cursor
    with pytest.raises(OSError, match="11 rows on disk, 20 were to be copied"):
        ReplayServer(6, (2,), (1,)).adopt(SegmentFiles(tmp_path / "c1"), 20, SegmentFiles(tmp_path / "c2"))
    # without segments: the buffer itself, copied (a deep copy in-process; Ray's object store between actors)
    plain = ReplayServer(6, (2,), (1,))
    assert plain.load(copy.deepcopy(parent.dump())) == 6
    plain.add(batch(30, 1))
    assert 30.0 in plain.store.rings[0].reward and 30.0 not in parent.store.rings[0].reward
