import numpy as np
import pytest
from gymnasium import spaces

from emcluster_dist.algorithms import IncompatibleTasks, TabularQ
from emcluster_dist.algorithms.tabular_q import greedy_action
from emcluster_dist.algorithms.tabular_q import TabularQConfig
from emcluster_dist.types import Transition



def q(**kw):
    return TabularQ(TabularQConfig(**kw), spaces.Discrete(3), spaces.Discrete(2), n_tasks=1)


def test_update_by_hand():
    algo = q()
    algo.q[1] = [2.0, 4.0]
    m = algo.update(Transition(0, 1, 1.0, 1, False, False, 0))
    # 0.8 * 0 + 0.2 * (1 + 0.9 * 4)
    assert algo.q[0][1] == pytest.approx(0.92) and m["abs_td_error"] == pytest.approx(4.6)
    algo.update(Transition(0, 0, 10.0, 1, True, False, 0))          # terminal: no bootstrap
    assert algo.q[0][0] == pytest.approx(2.0)
    algo.update(Transition(2, 0, 1.0, 1, False, True, 0))           # truncated: bootstraps
    assert algo.q[2][0] == pytest.approx(0.2 * (1 + 0.9 * 4))
    assert algo.steps == 3


def test_truncation_as_terminal_when_configured():
    algo = q(bootstrap_truncated=False)
    algo.q[1] = [2.0, 4.0]
    algo.update(Transition(2, 0, 1.0, 1, False, True, 0))
    assert algo.q[2][0] == pytest.approx(0.2)


def test_epsilon_schedule():
    algo = q()
    assert algo.epsilon() == pytest.approx(0.2)
    algo.steps = 100_000
    assert algo.epsilon() == pytest.approx(0.2 * (1 - 1e-6) ** 100_000)
    assert 0.180 < algo.epsilon() < 0.182


def test_greedy_ties_are_broken_at_random_and_a_strict_max_always_wins():
    rng = np.random.default_rng(0)
    picks = [greedy_action([1.0, 3.0, 3.0, 0.0], rng) for _ in range(400)]
    assert set(picks) == {1, 2} and 150 < picks.count(1) < 250
    assert {greedy_action([0.0, 0.0, 0.5], rng) for _ in range(50)} == {2}


def test_greedy_act_never_explores():
    algo = q(epsilon0=1.0)
    algo.q[0] = [0.0, 1.0]
    rng = np.random.default_rng(0)
    assert {algo.act(0, 0, False, rng) for _ in range(100)} == {1}
    assert {algo.act(0, 0, True, rng) for _ in range(100)} == {0, 1}


def test_state_round_trip_and_shape_check():
    algo = q()
    algo.q[2][1] = 7.0
    algo.steps = 12
    other = q()
    other.set_state(algo.get_state())
    assert other.q[2][1] == 7.0 and other.steps == 12
    assert algo.get_state().arrays["q"].shape == (3, 2)
    wrong = TabularQ(TabularQConfig(), spaces.Discrete(4), spaces.Discrete(2), 1)
    with pytest.raises(ValueError, match="does not fit"):
        wrong.set_state(algo.get_state())


def test_refuses_continuous_spaces():
    with pytest.raises(IncompatibleTasks, match="discrete"):
        TabularQ(TabularQConfig(), spaces.Box(-1, 1, (3,)), spaces.Discrete(2), 1)
