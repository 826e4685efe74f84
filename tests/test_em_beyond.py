"""Beyond the paper's E-step: racing, the automatic number of policies, soft assignments; hand-computed."""
import math

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.em.auto_n import LivePolicies, assign_auto
from emcluster_dist.em.m_step import policy_sampler
from emcluster_dist.em.racing import eliminate, leader, played_by_all
from emcluster_dist.em.soft import policy_task_probs, soft_weights
from emcluster_dist.em.strategies import AutoEMStrategy

from conftest import CONFIGS

NAN = math.nan


def test_racing_drops_a_policy_paired_differences_put_confidently_below_the_leader():
    returns = np.array([[10, 12, 11, 13],      # mean 11.5, the leader (ties to the lowest index)
                        [9, 11, 10, 12],       # always 1 below: sd 0, mean 1 > 0 -> out
                        [12, 10, 13, 11],      # mean 11.5 too: d = -2, 2, -2, 2, mean 0 -> stays
                        [9, 9, 10, 10]], float)  # d = 1, 3, 1, 3: mean 2, se 0.577; 2 - 1.645 x 0.577 > 0 -> out
    alive = np.ones(4, bool)
    assert leader(returns, alive) == 0
    assert eliminate(returns, alive, 0.95).tolist() == [True, False, True, False]
    # d = 0, 3, 0, 3: mean 1.5, se sqrt(3)/2 = 0.866: out at 0.95 (1.5 - 1.645 x 0.866 = 0.08 > 0), in at 0.99
    close = np.array([[10, 13, 10, 13], [10, 10, 10, 10]], float)
    assert eliminate(close, np.ones(2, bool), 0.95).tolist() == [True, False]
    assert eliminate(close, np.ones(2, bool), 0.99).tolist() == [True, True]


def test_racing_compares_only_episodes_every_candidate_played_and_waits_for_two():
    returns = np.array([[10, 10, 10, NAN], [1, 1, NAN, NAN], [5, 5, 5, 5]])
    assert played_by_all(returns, np.ones(3, bool)) == 2
    assert played_by_all(returns, np.array([True, False, True])) == 3
    assert eliminate(returns, np.ones(3, bool), 0.95).tolist() == [True, False, False]
    assert eliminate(returns[:, :1], np.ones(3, bool), 0.95).tolist() == [True, True, True]      # one episode
    assert eliminate(returns, np.array([False, False, True]), 0.95).tolist() == [False, False, True]
    # a dropped policy stays dropped, and the leader is chosen among the alive ones only
    assert leader(returns, np.array([False, True, True])) == 2


def test_near_ties_join_the_policy_with_the_most_argmax_wins():
    returns = np.array([[10.0, 10.0, 5.0, 9.8],
                        [9.9, 2.0, 8.0, 10.0],
                        [1.0, 1.0, 9.0, 1.0]])
    # argmax: 0, 0, 2, 1 (wins 2, 1, 1); within 5% of the best: task 0 {0, 1} -> 0, task 3 {0, 1} -> 0
    assert assign_auto(returns, np.ones(3, bool), 0.05).tolist() == [0, 0, 2, 0]
    assert assign_auto(returns, np.ones(3, bool), 0.0).tolist() == [0, 0, 2, 1]          # plain argmax
    # policy 2 retired: task 2 goes to policy 1 (8 > 5); wins 2 and 2, so task 3's tie goes to policy 0
    assert assign_auto(returns, np.array([True, True, False]), 0.05).tolist() == [0, 0, 1, 0]
    # negative returns: within 5% of |best| = 7.5 of -150
    assert assign_auto(np.array([[-150.0, -100.0], [-156.0, -300.0], [-140.0, -90.0]]), np.ones(3, bool),
                       0.05).tolist() == [2, 2]


def test_a_policy_idle_for_retire_after_e_steps_in_a_row_retires_after_the_warmup():
    live = LivePolicies(3, retire_after=2, warmup=1)
    assert live.update(np.array([0, 0, 2, 0])).tolist() == []           # policy 1 idle once (and in warm-up)
    assert live.update(np.array([0, 0, 2, 0])).tolist() == [1]          # twice: retired
    assert live.live.tolist() == [True, False, True]
    assert live.update(np.array([0, 0, 2, 2])).tolist() == []
    assert live.update(np.array([0, 0, 0, 0])).tolist() == []           # policy 2 idle once: the count restarted
    assert live.update(np.array([0, 0, 0, 0])).tolist() == [2]
    assert live.live.tolist() == [True, False, False] and live.e_steps == 5
    warm = LivePolicies(2, retire_after=1, warmup=3)
    assert [warm.update(np.array([0, 0])).tolist() for _ in range(4)] == [[], [], [], [1]]
    last = LivePolicies(2, retire_after=1, warmup=0, live=np.array([True, False]))
    assert last.update(np.array([1, 1])).tolist() == [] and last.live.tolist() == [True, False]   # never the last


def test_soft_weights_are_a_softmax_of_per_task_normalised_returns():
    returns = np.array([[10.0, 0.0], [5.0, 0.0], [0.0, NAN]])
    w = soft_weights(returns, temperature=0.5)
    e = np.exp([2.0, 1.0, 0.0])                         # normalised 1, 0.5, 0 over temperature 0.5
    np.testing.assert_allclose(w[:, 0], e / e.sum())    # 0.665, 0.245, 0.090
    np.testing.assert_allclose(w[:, 1], [0.5, 0.5, 0.0])   # all equal: even; not scored: 0
    np.testing.assert_allclose(w.sum(axis=0), 1.0)
    p = policy_task_probs(w)
    np.testing.assert_allclose(p[0], [0.6652 / 1.1652, 0.5 / 1.1652], atol=1e-4)
    np.testing.assert_allclose(p[2], [1.0, 0.0])
    assert soft_weights(returns, 0.01)[:, 0].round(6).tolist() == [1.0, 0.0, 0.0]      # nearly the argmax
    with pytest.raises(ValueError, match="temperature must be > 0"):
        soft_weights(returns, 0.0)


def test_a_weighted_sampler_draws_tasks_in_proportion_and_never_a_zero_weight_one():
    draws = [policy_sampler("uniform", np.array([[0.0, 0.5, 0.25, 0.25], [1.0, 0.0, 0.0, 0.0]]), 0,
                            np.random.default_rng(3)) for _ in range(2)]
    got = [[s.next_task() for _ in range(4000)] for s in draws]
    assert got[0] == got[1]                                          # a seed fixes the draws
    counts = np.bincount(got[0], minlength=4) / 4000
    assert counts[0] == 0 and abs(counts[1] - 0.5) < 0.03 and abs(counts[2] - 0.25) < 0.03
    # a hard assignment: the configured sampler over tasks_of (a policy that wins nothing: all tasks)
    hard = policy_sampler("uniform", np.array([1, 1, 0]), 2, np.random.default_rng(0))
    assert {hard.next_task() for _ in range(100)} == {0, 1, 2}


def test_soft_assignment_config_is_for_em_with_uniform_sampling():
    cfg = C.load(CONFIGS / "corner_grid.yaml", ["em.assignment=soft", "em.soft_temperature=0.2"])
    assert cfg.em.assignment == "soft" and cfg.em.soft_temperature == 0.2
    with pytest.raises(C.ConfigError, match="em.assignment: soft assignments are for strategy em, not single"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.assignment=soft", "em.strategy=single"])
    with pytest.raises(C.ConfigError, match="em.assignment: soft samples each episode's task by its weights"):
        C.load(CONFIGS / "atari_smoke.yaml", ["em.assignment=soft"])
    with pytest.raises(C.ConfigError, match="em.soft_temperature"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.soft_temperature=0"])


def test_the_auto_strategy_stops_scoring_retired_policies_and_rebuilds_its_live_set():
    s = AutoEMStrategy(3, 4, tolerance=0.05, retire_after=2, warmup=1)
    scripted = [np.array([[10.0, 10.0, 5.0, 9.8], [9.9, 2.0, 8.0, 10.0], [1.0, 1.0, 9.0, 1.0]])] * 2
    assert len(s.pairs()) == 12
    got = [s.assign(r) for r in scripted]
    assert [a.tolist() for a in got] == [[0, 0, 2, 0]] * 2             # policy 1 idle twice: retired
    assert s.live_policies() == [0, 2] and {p for p, _ in s.pairs()} == {0, 2}
    third = np.array([[10.0, 10.0, 5.0, 9.8], [np.nan] * 4, [1.0, 1.0, 9.0, 1.0]])
    assert s.assign(third).tolist() == [0, 0, 2, 0]
    again = AutoEMStrategy(3, 4, tolerance=0.05, retire_after=2, warmup=1)
    again.restore([*got, np.array([0, 0, 2, 0])])
    assert again.live_policies() == s.live_policies() and again.state.idle.tolist() == s.state.idle.tolist()


def test_auto_n_config():
    cfg = C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=auto", "em.max_policies=6"])
    assert cfg.em.n_policies == "auto" and C.policies_of(cfg) == 6
    assert C.policies_of(C.load(CONFIGS / "corner_grid.yaml")) == 4
    with pytest.raises(C.ConfigError, match="em.n_policies: auto is for strategy em, not random_fixed"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=auto", "em.strategy=random_fixed"])
    with pytest.raises(C.ConfigError, match="em.n_policies"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=many"])
    with pytest.raises(C.ConfigError, match="em.n_policies: must be >= 1"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=0"])
