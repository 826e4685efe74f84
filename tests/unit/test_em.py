import numpy as np
import pytest

from emcluster_dist.em import assign, make_sampler, make_strategy, task_weights, tasks_of
from emcluster_dist.em.clusters import is_exact, is_pure
from emcluster_dist.em.m_step import LeastTransitionsSampler, UniformSampler
from emcluster_dist.em.strategies import random_partition


NAN = np.nan


@pytest.mark.parametrize("returns, expected", [
    # rows = policies, columns = tasks
    ([[1, 5, 3], [2, 4, 3]], [1, 0, 0]),                 # tie on task 2 -> lowest index
    ([[0, 0], [0, 0], [0, 0]], [0, 0]),                  # all tied -> policy 0
    ([[-1, -7], [-2, -3], [-0.5, -9]], [2, 1]),          # negative returns
    ([[NAN, 1.0], [2.0, NAN]], [1, 0]),                  # unevaluated pairs never win
    ([[1, 2, 3, 4]], [0, 0, 0, 0]),                      # one policy
])
def test_assignment_by_hand(returns, expected):
    assert assign(np.array(returns, dtype=float)).tolist() == expected


def test_assignment_rejects_a_task_with_no_score():
    with pytest.raises(ValueError, match="task 1 has no evaluated policy"):
        assign(np.array([[1.0, NAN], [2.0, NAN]]))


def test_task_weights_uniform_over_assigned_and_all_tasks_for_idle_policies():
    w = task_weights(np.array([0, 0, 2, 0]), 3)
    np.testing.assert_allclose(w, [[1 / 3, 1 / 3, 0, 1 / 3], [0.25] * 4, [0, 0, 1, 0]])
    assert tasks_of(np.array([0, 0, 2, 0]), 1).tolist() == [0, 1, 2, 3]
    assert tasks_of(np.array([0, 0, 2, 0]), 0).tolist() == [0, 1, 3]


def test_uniform_sampler_draws_only_assigned_tasks_evenly_and_reproducibly():
    draws = [make_sampler("uniform", [2, 5, 7], np.random.default_rng(1)) for _ in range(2)]
    a = [draws[0].next_task() for _ in range(3000)]
    b = [draws[1].next_task() for _ in range(3000)]
    assert a == b and set(a) == {2, 5, 7}
    counts = np.bincount(a, minlength=8)[[2, 5, 7]]
    assert (abs(counts - 1000) < 100).all()


def test_least_transitions_sampler_by_hand():
    s = LeastTransitionsSampler([3, 4, 8], np.random.default_rng(0))
    first = s.next_task()
    assert first in (3, 4, 8)
    s.record(first, 10)
    order = []
    lengths = {3: 5, 4: 20, 8: 7}
    for _ in range(4):
        t = s.next_task()
        order.append(t)
        s.record(t, lengths[t])
    # Steps so far start at 10 for `first`; each pick is the current minimum, ties to the first listed.
    steps = {3: 0, 4: 0, 8: 0}
    steps[first] += 10
    expected = []
    for _ in range(4):
        t = min((3, 4, 8), key=lambda k: (steps[k], (3, 4, 8).index(k)))
        expected.append(t)
        steps[t] += lengths[t]
    assert order == expected


def test_samplers_refuse_empty_task_lists():
    for cls in (UniformSampler, LeastTransitionsSampler):
        with pytest.raises(ValueError):
            cls([], np.random.default_rng(0))


@pytest.mark.parametrize("n_policies, n_tasks", [(4, 12), (4, 10), (3, 2), (5, 5), (1, 7)])
def test_random_partition_is_nearly_equal_and_covers_every_task(n_policies, n_tasks):
    part = random_partition(n_policies, n_tasks, np.random.default_rng(0))
    assert part.shape == (n_tasks,) and set(part.tolist()) <= set(range(n_policies))
    sizes = np.bincount(part, minlength=n_policies)
    assert sizes.max() <= -(-n_tasks // n_policies)
    np.testing.assert_array_equal(part, random_partition(n_policies, n_tasks, np.random.default_rng(0)))


def test_strategies_pairs_and_assignments():
    rng = np.random.default_rng(0)
    returns = np.array([[1.0, 9.0, 1.0], [5.0, 0.0, 1.0]])
    em = make_strategy("em", 2, 3, rng)
    assert em.n_policies == 2 and len(em.pairs()) == 6 and em.assign(returns).tolist() == [1, 0, 0]
    sp = make_strategy("single", 4, 3, rng)
    assert sp.n_policies == 1 and sp.pairs() == [(0, 0), (0, 1), (0, 2)]
    assert sp.assign(returns[:1]).tolist() == [0, 0, 0]
    ppt = make_strategy("per_task", 4, 3, rng)
    assert ppt.n_policies == 3 and ppt.pairs() == [(0, 0), (1, 1), (2, 2)]
    assert ppt.assign(np.diag([1.0, 2.0, 3.0])).tolist() == [0, 1, 2]
    fixed = make_strategy("random_fixed", 2, 3, np.random.default_rng(5))
    first = fixed.assign(returns)
    assert (fixed.assign(returns[::-1]) == first).all()   # ignores the returns, never changes


def test_cluster_judgement():
    truth = [0, 0, 1, 1]
    assert is_exact([3, 3, 1, 1], truth) and is_pure([3, 3, 1, 1], truth)
    assert not is_exact([0, 1, 2, 2], truth) and is_pure([0, 1, 2, 2], truth)
    assert not is_pure([0, 0, 0, 1], truth) and not is_exact([0, 0, 0, 1], truth)


def test_em_package_imports_neither_torch_nor_ray():
    import subprocess
    import sys

    code = ("import sys, emcluster_dist.em, emcluster_dist.driver, emcluster_dist.learner, "
            "emcluster_dist.evaluator, emcluster_dist.runtime.inline; "
            "print(sorted(m for m in ('torch', 'ray') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
