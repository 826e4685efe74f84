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
    assert bytes_per_transition((3,), (1,)) == 4 * (3 + 3 + 1 + 1) + 1 + 2
