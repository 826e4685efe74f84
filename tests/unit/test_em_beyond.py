"""Beyond the paper's E-step: racing, the automatic number of policies, soft assignments; hand-computed."""

import math

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.em.auto_n import LivePolicies, assign_auto
from emcluster_dist.em import policies_of
from emcluster_dist.types import Plan
from emcluster_dist.em.auto_n import schedule
from emcluster_dist.em.m_step import policy_sampler
from emcluster_dist.em.e_step import assign
from emcluster_dist.em.racing import (Race, can_save, eliminate, episodes_to_leave, leader, paired, round_confidence,
                                      rounds_tested, sign_p_value, t_quantile)
from emcluster_dist.em.soft import policy_task_probs, soft_weights
from emcluster_dist.em.strategies import AutoEMStrategy
from emcluster_dist.types import EvalCost, EvalResult

from conftest import CONFIGS


NAN = math.nan


def test_racing_drops_a_policy_a_one_sided_paired_t_test_and_a_sign_test_put_below_the_leader():
    returns = np.array([[10, 12, 11, 13],      # mean 11.5, the leader (ties to the lowest index)
                        [9, 11, 10, 12],       # always 1 below: sd 0, mean 1 > 0, 4 of 4 signs -> out
                        [12, 10, 13, 11],      # mean 11.5 too: d = -2, 2, -2, 2, mean 0 -> stays
                        [9, 9, 10, 10]], float)  # d = 1, 3, 1, 3: mean 2, se 0.577; 2 - 1.638 x 0.577 > 0 -> out
    alive = np.ones(4, bool)
    assert leader(returns, alive) == 0
    # 4 of 4 signs: p = 1/16 = 0.0625, below 0.1, above 0.05
    assert eliminate(returns, alive, 0.9).tolist() == [True, False, True, False]
    assert eliminate(returns, alive, 0.95).tolist() == [True, True, True, True]
    # d = 0, 3, 0, 3: the t-test drops it at 0.8 (1.5 - 0.978 x 0.866 > 0), the sign test does not
    # (2 of 2 nonzero: p = 0.25 > 0.2); at 0.75 both do
    close = np.array([[10, 13, 10, 13], [10, 10, 10, 10]], float)
    assert eliminate(close, np.ones(2, bool), 0.8).tolist() == [True, True]
    assert eliminate(close, np.ones(2, bool), 0.75).tolist() == [True, False]
    assert eliminate(close, np.ones(2, bool), 0.95).tolist() == [True, True]
    # 6 one-signed episodes: p = 1/64, gone at 0.95 (t-test: sd 0)
    assert eliminate(np.array([[5.0] * 6, [4.0] * 6]), np.ones(2, bool), 0.95).tolist() == [True, False]


def test_the_sign_test_counts_the_nonzero_differences():
    assert sign_p_value(np.array([1.0, 2.0, 3.0])) == 1 / 8
    assert sign_p_value(np.array([1.0, 0.0, 2.0, -1.0])) == 4 / 8          # 2 of 3 nonzero: (3 + 1) / 8
    assert sign_p_value(np.zeros(4)) == 1.0


def test_the_t_quantiles_are_the_tables():
    table = {(0.95, 1): 6.314, (0.95, 2): 2.920, (0.95, 3): 2.353, (0.975, 9): 2.262, (0.95, 19): 1.729,
             (0.99, 30): 2.457, (0.9, 4): 1.533}
    for (p, dof), t in table.items():
        assert t_quantile(p, dof) == pytest.approx(t, abs=5e-4)
    with pytest.raises(ValueError):
        t_quantile(0.4, 3)


def test_racing_compares_only_episodes_every_candidate_played_and_waits_for_two():
    returns = np.array([[10, 10, 10, NAN], [1, 1, NAN, NAN], [5, 5, 5, 5]])
    assert paired(returns, np.ones(3, bool)).tolist() == [True, True, False, False]
    assert paired(returns, np.array([True, False, True])).tolist() == [True, True, True, False]
    # 2 paired episodes: the sign test allows at most 0.75 (1/4)
    assert eliminate(returns, np.ones(3, bool), 0.7).tolist() == [True, False, False]
    assert eliminate(returns, np.ones(3, bool), 0.95).tolist() == [True, True, True]
    assert eliminate(returns[:, :1], np.ones(3, bool), 0.7).tolist() == [True, True, True]      # one episode
    assert eliminate(returns, np.array([False, False, True]), 0.7).tolist() == [False, False, True]
    # a dropped policy stays dropped, and the leader is chosen among the alive ones only
    assert leader(returns, np.array([False, True, True])) == 2
    # a cut episode (NaN) of one policy leaves that episode out of every comparison
    cut = np.array([[10, NAN, 10], [1, 1, 1]])
    assert paired(cut, np.ones(2, bool)).tolist() == [True, False, True]
    assert eliminate(cut, np.ones(2, bool), 0.7).tolist() == [True, False]


def _scripted(table, lengths):
    """An evaluator for Race from fixed per-episode returns table[p][t][j] and episode lengths
    lengths[p][t]: plays what each EvalRequest asks, as Evaluator does."""
    asked = []

    def evaluate(pairs, rnd):
        asked.append((sorted(pairs), rnd))
        out = []
        for p, t in pairs:
            j, steps, rets = rnd.first[(p, t)], 0, []
            while (len(rets) < rnd.episodes) if rnd.steps is None else (steps < rnd.steps[(p, t)]):
                rets.append(float(table[p][t][j]))
                steps += lengths[p][t]
                j += 1
            out.append(EvalResult(p, t, float(np.mean(rets)), len(rets), steps, 0, tuple(rets)))
        return out
    return evaluate, asked


def test_a_race_plays_rounds_drops_confident_losers_and_counts_the_steps_saved():
    table = [[[10] * 9, [1, 2, 3, 4, 5, 6, 7, 8, 9]],
             [[5] * 9, [3, 4, 5, 6, 7, 8, 9, 10, 11]],                 # task 0: 5 below every time -> out after round 0
             [[10, 9, 11, 10, 10, 10, 10, 10, 10], [3, 4, 5, 6, 8, 8, 9, 10, 12]]]   # task 1: policy 0 2 below -> out
    evaluate, asked = _scripted(table, [[10, 10]] * 3)
    pairs = [(p, t) for p in range(3) for t in range(2)]
    # 3 rounds, 2 of them tested: each at 1 - 0.25 / 2 = 0.875, where 3 one-signed paired episodes are
    # enough (sign test 1/8)
    race = Race(pairs, 3, 2, episodes=9, step_budget=None, round_episodes=3, round_share=0.5, confidence=0.75)
    assert race.rounds == 3
    race.run(evaluate)
    assert [a[0] for a in asked] == [pairs, [(0, 0), (1, 1), (2, 0), (2, 1)], [(0, 0), (1, 1), (2, 0), (2, 1)]]
    assert [(r.stream_index[0], r.episodes, set(r.first.values())) for _, r in asked] == [(0, 3, {0}), (1, 3, {3}), (2, 3, {6})]
    assert race.alive.tolist() == [[True, False], [False, True], [True, True]]
    got = {(r.policy, r.task): (r.mean_return, r.episodes, r.steps) for r in race.results()}
    assert got[(1, 0)] == (5.0, 3, 30) and got[(0, 1)] == (2.0, 3, 30)
    assert got[(2, 1)] == (pytest.approx(65 / 9), 9, 90) and got[(1, 1)] == (7.0, 9, 90)
    returns = np.full((3, 2), NAN)
    for (p, t), (mean, _, _) in got.items():
        returns[p, t] = mean
    # task 0: 0 and 2 tie at 10 to the end (to the lowest index); task 1: 7.0 < 7.22
    assert assign(np.where(race.alive, returns, NAN)).tolist() == [0, 2]
    assert race.spent == 180 + 120 + 120 and race.full_steps() == 540
    assert EvalCost(race.spent, race.full_steps()).saved == pytest.approx(120 / 540)
    # without the correction (one tested round's confidence, 0.75) 2 one-signed episodes would do
    # (1/4); with it, a race of 4 episodes in rounds of 2 has one tested round and the same cut
    assert round_confidence(0.75, 2) == 0.875 and round_confidence(0.75, 1) == 0.75 and rounds_tested(4, 2) == 1
    assert rounds_tested(9, 3) == 2 and rounds_tested(3, 2) == 1 and rounds_tested(2, 2) == 1


def test_a_race_plays_at_once_the_episodes_before_which_no_test_can_drop_anyone():
    # 20 episodes in rounds of 2 at 0.95: each round tests at 1 - 0.05 / 9, where the sign test needs
    # 8 one-signed episodes; so round 0 plays 8, then rounds of 2: 7 rounds
    table = [[[1.0] * 20], [[0.0] * 20]]
    evaluate, asked = _scripted(table, [[1], [1]])
    race = Race([(0, 0), (1, 0)], 2, 1, episodes=20, step_budget=None, round_episodes=2, round_share=0.5,
                confidence=0.95)
    assert (race.tested_rounds, race.first_episodes, race.rounds) == (9, 8, 7)
    race.run(evaluate)
    assert [(r.stream_index[0], r.episodes, set(r.first.values())) for _, r in asked] == [(0, 8, {0})]    # 8 one-signed: out
    assert race.alive[:, 0].tolist() == [True, False] and race.spent == 16
    # 3 episodes at 0.95: nobody can leave, so the race is one round of all 3, as the full E-step
    race = Race([(0, 0), (1, 0)], 2, 1, episodes=3, step_budget=None, round_episodes=2, round_share=0.5,
                confidence=0.95)
    assert (race.first_episodes, race.rounds) == (3, 1)


def test_a_race_keeps_a_policy_within_the_margin_of_the_leader():
    # policy 1 is 0.5 below the leader's 100 in every episode: out without a margin, in with 1% (1.0)
    table = [[[100.0] * 8], [[99.5] * 8]]
    for margin, alive in ((0.0, [True, False]), (0.01, [True, True]), (0.004, [True, False])):
        evaluate, _ = _scripted(table, [[1], [1]])
        race = Race([(0, 0), (1, 0)], 2, 1, episodes=8, step_budget=None, round_episodes=4, round_share=0.5,
                    confidence=0.9, margin=margin)
        race.run(evaluate)
        assert race.alive[:, 0].tolist() == alive
    # the margin scales with the leader's |mean|: below a negative leader too
    d = np.array([[-100.0] * 6, [-100.5] * 6])
    assert eliminate(d, np.ones(2, bool), 0.95, margin=0.01).tolist() == [True, True]
    assert eliminate(d, np.ones(2, bool), 0.95, margin=0.004).tolist() == [True, False]


def test_a_race_on_a_step_budget_plays_on_to_each_rounds_share_and_to_the_full_budget():
    # budget 100 in rounds of a quarter: each pair plays whole episodes until it has spent 25, 50, 75, 100
    table = [[[1] * 10], [[0] * 10]]
    evaluate, asked = _scripted(table, [[10], [5]])
    race = Race([(0, 0), (1, 0)], 2, 1, episodes=None, step_budget=100, round_episodes=2, round_share=0.25,
                confidence=0.85)
    assert race.rounds == 4
    race.run(evaluate)
    # 3 tested rounds, each at 1 - 0.15 / 3 = 0.95. Round 0: 3 episodes (30 steps) and 5 (25); 3 are
    # paired. Round 1: 20 and 25 more steps, from episodes 3 and 5 on; the 5 paired differences are
    # all 1 (sign test 1/32 <= 0.05) -> policy 1 out.
    assert [(r.first, r.steps) for _, r in asked] == [({(0, 0): 0, (1, 0): 0}, {(0, 0): 25, (1, 0): 25}),
                                                      ({(0, 0): 3, (1, 0): 5}, {(0, 0): 20, (1, 0): 25})]
    assert race.alive[:, 0].tolist() == [True, False] and race.spent == 100 and race.full_steps() == 200
    # two policies nobody can tell apart race to the end and play what the full budget plays: 4 x 30 steps
    evaluate, asked = _scripted([[[1] * 10], [[1] * 10]], [[30], [30]])
    race = Race([(0, 0), (1, 0)], 2, 1, episodes=None, step_budget=100, round_episodes=2, round_share=0.25,
                confidence=0.95)
    race.run(evaluate)
    assert [r.episodes for r in race.results()] == [4, 4] and race.spent == 240 == race.full_steps()
    with pytest.raises(ValueError, match="not both"):
        Race([(0, 0)], 1, 1, episodes=3, step_budget=100, round_episodes=2, round_share=0.25, confidence=0.95)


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
    probs = np.array([[0.0, 0.5, 0.25, 0.25], [1.0, 0.0, 0.0, 0.0]])
    draws = [policy_sampler("uniform", Plan(np.array([1, 0, 0, 0]), probs), 0, np.random.default_rng(3))
             for _ in range(2)]
    got = [[s.next_task() for _ in range(4000)] for s in draws]
    assert got[0] == got[1]                                          # a seed fixes the draws
    counts = np.bincount(got[0], minlength=4) / 4000
    assert counts[0] == 0 and abs(counts[1] - 0.5) < 0.03 and abs(counts[2] - 0.25) < 0.03
    # a hard assignment: the configured sampler over tasks_of (a policy that wins nothing: all tasks)
    hard = policy_sampler("uniform", Plan(np.array([1, 1, 0])), 2, np.random.default_rng(0))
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
    got = []
    for r in scripted:
        got.append(s.assign(r))
        assert s.assign(r).tolist() == got[-1].tolist()                 # assign keeps no state
        s.observe(r, got[-1])
    assert [a.tolist() for a in got] == [[0, 0, 2, 0]] * 2             # policy 1 idle twice: retired
    assert s.live_policies() == [0, 2] and {p for p, _ in s.pairs()} == {0, 2}
    third = np.array([[10.0, 10.0, 5.0, 9.8], [np.nan] * 4, [1.0, 1.0, 9.0, 1.0]])
    assert s.assign(third).tolist() == [0, 0, 2, 0]
    s.observe(third, s.assign(third))
    again = AutoEMStrategy(3, 4, tolerance=0.05, retire_after=2, warmup=1)
    again.restore([*got, np.array([0, 0, 2, 0])], [*scripted, third])
    assert again.live_policies() == s.live_policies() and again.state.idle.tolist() == s.state.idle.tolist()


def _trial(final_score):
    """Policy 1 holds task 2 alone (9.0) and is put on trial for 2 E-steps after the warm-up; policy 0
    takes task 2 over and scores `final_score` there at the trial's last E-step."""
    live = LivePolicies(3, retire_after=9, warmup=1, trial=2, tolerance=0.05)
    steps = [(np.array([0, 0, 1]), np.array([[10.0, 10.0, 4.0], [3.0, 3.0, 9.0], [1.0, 1.0, 1.0]]))] * 2 + [
        (np.array([0, 0, 0]), np.array([[10.0, 10.0, 6.0], [NAN] * 3, [1.0, 1.0, 1.0]])),
        (np.array([0, 0, 0]), np.array([[10.0, 10.0, final_score], [NAN] * 3, [1.0, 1.0, 1.0]]))]
    seen = []
    for assignment, returns in steps:
        retired = live.update(assignment, returns)
        seen.append((retired.tolist(), live.scored.tolist(), live.trained.tolist()))
    return live, seen


def test_a_merge_trial_retires_a_small_clusters_policy_when_the_others_hold_its_tasks():
    live, seen = _trial(8.6)                  # within 5% of 9.0 (8.55): merged
    # E-step 1: warm-up. E-step 2: policy 1 holds 1 task, fewer than policy 0's 2 -> suspended: not
    # scored from E-step 3 on, but it trains in the M-step after E-step 2 (it held task 2 there).
    # E-step 3: suspended, not trained. E-step 4: judged (2 E-steps on), retired.
    assert seen == [([], [True, True, True], [True, True, True]),
                    ([], [True, False, True], [True, True, True]),
                    ([], [True, False, True], [True, False, True]),
                    ([1], [True, False, True], [True, False, True])]
    assert live.tried.tolist() == [False, True, False] and live.suspended == -1


def test_a_failed_merge_trial_brings_the_policy_back_and_never_tries_it_again():
    live, seen = _trial(8.5)                  # below 8.55: back
    # E-step 4: scored again at the next E-step, trained from the one after (it holds no task now)
    assert seen[-1] == ([], [True, True, True], [True, False, True])
    assert live.live.tolist() == [True, True, True] and live.tried.tolist() == [False, True, False]
    back = live.update(np.array([0, 0, 1]), np.array([[10.0, 10.0, 8.5], [3.0, 3.0, 9.0], [1.0, 1.0, 1.0]]))
    assert back.tolist() == [] and live.trained.tolist() == [True, True, True] and live.suspended == -1
    # no trial starts at the E-step that judged one: there policy 0 holds policy 1's task too, which
    # would put policy 2 (1 task against 4) on trial at once; it waits for the next E-step
    live = LivePolicies(3, retire_after=9, warmup=1, trial=1)
    hold = np.array([[5.0, 5.0, 5.0, 1.0, 1.0], [1.0, 1.0, 1.0, 5.0, 1.0], [1.0, 1.0, 1.0, 1.0, 5.0]])
    live.update(np.array([0, 0, 0, 1, 2]), hold)
    live.update(np.array([0, 0, 0, 1, 2]), hold)
    assert live.suspended == 1
    live.update(np.array([0, 0, 0, 0, 2]), np.where([[True], [False], [True]], hold, NAN))    # 1.0 < 4.75: back
    assert live.suspended == -1 and live.resting == 1
    live.update(np.array([0, 0, 0, 1, 2]), hold)
    assert live.suspended == 2
    # clusters of equal size are never put on trial
    even = LivePolicies(2, retire_after=9, warmup=0, trial=2)
    even.update(np.array([0, 1]), np.array([[5.0, 1.0], [1.0, 5.0]]))
    assert even.suspended == -1


def test_auto_n_config():
    cfg = C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=auto", "em.max_policies=6"])
    assert cfg.em.n_policies == "auto" and policies_of(cfg.em, 12) == 6
    assert policies_of(C.load(CONFIGS / "corner_grid.yaml").em, 12) == 4
    # retire_after, retire_warmup, merge_trial: scaled to em.iterations unless set
    assert schedule(cfg.em) == (5, 10, 10)
    assert schedule(C.load(CONFIGS / "pendulum_reduced.yaml", ["em.n_policies=auto"]).em) == (1, 1, 1)
    assert schedule(C.load(CONFIGS / "corner_grid.yaml", ["em.iterations=60", "em.merge_trial=0"]).em) == (3, 6, 0)
    with pytest.raises(C.ConfigError, match="em.n_policies: auto is for strategy em, not random_fixed"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=auto", "em.strategy=random_fixed"])
    with pytest.raises(C.ConfigError, match="em.n_policies"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=many"])
    with pytest.raises(C.ConfigError, match="em.n_policies: must be >= 1"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=0"])


def test_racing_config_is_for_em():
    cfg = C.load(CONFIGS / "corner_grid.yaml", ["em.e_step=racing", "em.racing_confidence=0.99", "em.racing_round=3"])
    assert (cfg.em.e_step, cfg.em.racing_confidence, cfg.em.racing_round, cfg.em.racing_share) == ("racing", 0.99, 3, 0.125)
    with pytest.raises(C.ConfigError, match="em.e_step: racing decides assignments, and strategy per_task"):
        C.load(CONFIGS / "corner_grid.yaml", ["em.e_step=racing", "em.strategy=per_task"])
    for bad in ["em.racing_confidence=1", "em.racing_confidence=0.5", "em.racing_round=0", "em.racing_share=0",
                "em.racing_share=1.5", "em.e_step=fast"]:
        with pytest.raises(C.ConfigError, match=bad.split("=")[0]):
            C.load(CONFIGS / "corner_grid.yaml", [bad])


def test_racing_rounds_on_a_step_budget_play_the_full_budgets_episodes_from_its_start_states():
    """A real evaluator on pendulum: TD3 acts deterministically, so one pair scored in two racing rounds
    (episodes numbered on from the first round's) plays the same episodes as the full step budget."""
    from emcluster_dist.evaluator import Evaluator
    from emcluster_dist.types import EvalRequest
    from conftest import PENDULUM

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.eval_steps=240"])
    ev = Evaluator(cfg)
    state = ev.algo.get_state()
    full = ev.evaluate(3, 1, state, [0, 1])
    assert [r.episodes for r in full] == [5, 5] and [r.steps for r in full] == [250, 250]    # 50-step episodes
    first = ev.evaluate(3, 1, state, [0, 1], EvalRequest(None, {(1, 0): 120, (1, 1): 80}, {(1, 0): 0, (1, 1): 0}, "eval_race", (0,)))
    assert [r.episodes for r in first] == [3, 2]
    second = ev.evaluate(3, 1, state, [0, 1], EvalRequest(None, {(1, 0): 90, (1, 1): 140}, {(1, 0): 3, (1, 1): 2}, "eval_race", (1,)))
    for whole, a, b in zip(full, first, second):
        np.testing.assert_allclose(a.episode_returns + b.episode_returns, whole.episode_returns, rtol=1e-5)
        assert a.steps + b.steps == whole.steps


def test_racing_knows_when_no_policy_can_leave_before_the_last_round():
    assert [episodes_to_leave(c) for c in (0.75, 0.875, 0.9, 0.95, 0.99)] == [2, 3, 4, 5, 7]
    assert not can_save(3, 2, 0.95) and not can_save(5, 2, 0.95) and can_save(20, 2, 0.95)
    assert can_save(3, 2, 0.75) and not can_save(6, 2, 0.95) and can_save(7, 2, 0.95)
    # 20 episodes in rounds of 2: 9 tested rounds, each at 1 - 0.05 / 9, so 8 one-signed episodes (1/256)
    assert episodes_to_leave(round_confidence(0.95, rounds_tested(20, 2))) == 8
    # 12 in rounds of 4: 2 tested rounds, after 4 and 8 episodes. At 0.99 each tests at 0.995 and
    # needs 8 (1/256); at 0.999, 11
    assert can_save(12, 4, 0.99) and not can_save(12, 4, 0.999)


def test_a_racing_run_that_cannot_save_says_so(tmp_path):
    import io
    from contextlib import redirect_stderr

    from emcluster_dist.runner import train
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    cfg = C.load(CONFIGS / "corner_grid.yaml", ["em.e_step=racing", "em.iterations=2", "observe.tensorboard=false"])
    err = io.StringIO()
    with redirect_stderr(err):
        summary = train(cfg, make_task_set(cfg.tasks), tmp_path / "run", resume=False, stream=io.StringIO(),
                        workers=InlineWorkers(cfg, 4))
    assert "warning: em.e_step racing: with 3 episodes per pair in rounds of 2, no policy can leave" in err.getvalue()
    # every pair played all 3 episodes (a round draws its own greedy tie-breaks, so the steps are not the
    # full E-step's to the step): nothing saved
    assert summary["eval_saved_share"] == 0.0
    import pyarrow.parquet as pq
    e_steps = pq.read_table(tmp_path / "run" / "metrics" / "e_steps.parquet").to_pydict()
    assert e_steps["eval_steps_spent"] == e_steps["eval_steps_full"] and sum(e_steps["eval_steps_spent"]) == summary["eval_steps"]
