"""The E/M loop end to end, in-process (the same Learner and Evaluator classes the Ray actors wrap)."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.em import policies_of
from emcluster_dist.em.clusters import is_exact
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set

from conftest import (CONFIGS, RecordingObserver, assert_same_e_steps, resume_inline, run_inline,
                      scored_and_trained)


GRID = CONFIGS / "corner_grid.yaml"

CHAIN = CONFIGS / "chain.yaml"


def test_same_seed_same_assignments_other_seed_other_run():
    a = run_inline(GRID, "em.iterations=15")[1]
    b = run_inline(GRID, "em.iterations=15")[1]
    c = run_inline(GRID, "em.iterations=15", "seed=1")[1]
    for (_, _, ra, aa), (_, _, rb, ab) in zip(a.e_steps, b.e_steps):
        np.testing.assert_array_equal(aa, ab)
        np.testing.assert_array_equal(ra, rb)
    assert any((x[2] != y[2]).any() for x, y in zip(a.e_steps, c.e_steps))


def test_loop_counts_steps_reports_every_e_step_and_checkpoints_when_due():
    summary, obs, ts, _ = run_inline(GRID, "em.iterations=5", "observe.checkpoint_every=2")
    assert [e[0] for e in obs.e_steps] == [0, 1, 2, 3, 4, 5]          # a final E-step after the last M-step
    assert obs.checkpoints == [2, 4, 5]
    trained = sum(r.env_steps for _, results in obs.m_steps for r in results)
    assert summary["env_steps"] == trained and trained >= 5 * 4 * 500
    assert all(r.env_steps >= 500 for _, results in obs.m_steps for r in results)
    assert all(r.metrics["abs_td_error"] > 0 for _, results in obs.m_steps for r in results)
    env_steps = [e[1] for e in obs.e_steps]
    assert env_steps[0] == 0 and all(b > a for a, b in zip(env_steps, env_steps[1:]))
    assert summary["eval_steps"] > 0
    assert set(summary) >= {"tasks", "assignment", "returns", "env_steps", "eval_steps", "wall_time_s"}
    assert summary["tasks"] == list(ts.names) and len(summary["returns"]) == 12


def test_resume_from_a_checkpointed_state_continues_exactly():
    cfg = C.load(GRID, ["em.iterations=8"])
    ts = make_task_set(cfg.tasks)
    full = RecordingObserver()
    Driver(cfg, ts.names, InlineWorkers(cfg, 4), full).run()
    summary, part = resume_inline(cfg, ts.names, full, 3, 4)
    assert [e[0] for e in part.e_steps] == list(range(3, 9))
    assert_same_e_steps(full, part, first=3)
    assert summary["env_steps"] == full.summary["env_steps"]
    assert summary["eval_steps"] == full.summary["eval_steps"]


def test_baselines_run_through_the_same_loop():
    ppt, obs, ts, _ = run_inline(CHAIN, "em.strategy=per_task", "em.iterations=30")
    assert ppt["n_policies"] == 10 and ppt["assignment"] == list(range(10))
    assert np.isnan(obs.e_steps[0][2]).sum() == 10 * 10 - 10            # only the diagonal is scored
    fixed, obs, _, _ = run_inline(GRID, "em.strategy=random_fixed", "em.iterations=3")
    assert all((e[3] == obs.e_steps[0][3]).all() for e in obs.e_steps)
    assert np.bincount(fixed["assignment"], minlength=4).tolist() == [3, 3, 3, 3]


def test_idle_policies_train_on_every_task():
    cfg = C.load(GRID, ["em.n_policies=13", "em.iterations=1"])
    ts = make_task_set(cfg.tasks)
    assert policies_of(cfg.em, 12) == 13
    obs = RecordingObserver()
    Driver(cfg, ts.names, InlineWorkers(cfg, 13), obs).run()
    assert len(obs.m_steps[0][1]) == 13 and all(r.episodes > 0 for r in obs.m_steps[0][1])


def test_soft_assignments_train_each_policy_on_its_weighted_tasks_and_report_the_argmax():
    from emcluster_dist.em.soft import policy_task_probs, soft_weights

    plans = []
    real = InlineWorkers.train

    def spy(self, iteration, plan, policies=None):
        plans.append(plan)
        return real(self, iteration, plan, policies)

    InlineWorkers.train = spy
    try:
        summary, obs, _, _ = run_inline(GRID, "em.assignment=soft", "em.iterations=4")
        again = run_inline(GRID, "em.assignment=soft", "em.iterations=4")[1]
    finally:
        InlineWorkers.train = real
    assert [i for i, _ in obs.weights] == [0, 1, 2, 3, 4]          # every E-step, the final one too
    for (i, w), (_, _, returns, assignment) in zip(obs.weights, obs.e_steps, strict=True):
        np.testing.assert_allclose(w, soft_weights(returns, 0.1))
        np.testing.assert_array_equal(assignment, np.argmax(returns, axis=0))     # the reported one is hard
    for plan, (_, w), (_, _, _, assignment) in zip(plans[:4], obs.weights, obs.e_steps):
        assert plan.probs.shape == (4, 12)             # a typed plan: the soft probabilities beside the assignment
        np.testing.assert_allclose(plan.probs, policy_task_probs(w))
        np.testing.assert_array_equal(plan.assignment, assignment)
    assert all((w > 0).sum() > 12 for _, w in obs.weights)          # tasks weigh on more than their argmax
    for (_, a), (_, b) in zip(obs.weights, again.weights):
        np.testing.assert_array_equal(a, b)


def test_auto_n_retires_idle_policies_which_are_then_neither_scored_nor_trained_and_resumes_exactly():
    over = ["em.n_policies=auto", "em.max_policies=6", "em.retire_warmup=2", "em.retire_after=2", "em.iterations=12"]
    cfg = C.load(GRID, over)
    ts = make_task_set(cfg.tasks)
    full = RecordingObserver()
    summary = Driver(cfg, ts.names, InlineWorkers(cfg, 6), full).run()
    scored, trained = scored_and_trained(full)
    assert scored[0] == set(range(6)) and len(scored[-1]) < 6            # some retired ...
    assert all(later <= earlier for earlier, later in zip(scored, scored[1:]))   # ... for good
    for i, policies in enumerate(trained):                                # trained: the live after E-step i
        assert policies <= scored[i] and (i + 1 >= len(scored) or scored[i + 1] <= policies)
    assert summary["live_policies"] == len(scored[-1]) and summary["n_policies"] == 6
    _, part = resume_inline(cfg, ts.names, full, 6, 6)
    assert_same_e_steps(full, part, first=6)


def test_a_merge_trial_suspends_a_policy_brings_it_back_and_resumes_exactly_from_inside_the_trial():
    over = ["em.n_policies=auto", "em.iterations=20", "em.retire_warmup=2", "em.retire_after=2", "em.merge_trial=3"]
    cfg = C.load(GRID, over)
    ts = make_task_set(cfg.tasks)
    full = RecordingObserver()
    Driver(cfg, ts.names, InlineWorkers(cfg, 8), full).run()
    scored, trained = scored_and_trained(full)
    # 4 live policies after the retirements; E-steps 7-9: one of them is on trial (not scored), and
    # at E-step 10 it is back; no trial starts at E-step 9, which judged this one
    assert [len(s) for s in scored[6:12]] == [4, 3, 3, 3, 4, 4]
    (suspended,) = scored[6] - scored[7]
    assert suspended in trained[6] and all(suspended not in trained[i] for i in (7, 8, 9))
    assert suspended in scored[10] and suspended in trained[10]
    _, part = resume_inline(cfg, ts.names, full, 8, 8)           # checkpointed inside the trial
    assert_same_e_steps(full, part, first=8)


def test_a_racing_e_step_spends_fewer_evaluation_steps_finds_the_corners_and_resumes_exactly():
    over = ["em.e_step=racing", "em.eval_episodes=20", "em.iterations=40"]
    cfg = C.load(GRID, over)
    ts = make_task_set(cfg.tasks)
    full = RecordingObserver()
    summary = Driver(cfg, ts.names, InlineWorkers(cfg, 4), full).run()
    assert is_exact(summary["assignment"], ts.true_clusters())
    spent = [c.spent for c in full.costs]
    assert sum(spent) == summary["eval_steps"]
    assert all(0 < c.spent <= c.full for c in full.costs)
    # 4 x 12 pairs x 20 episodes of at most 7 steps; once the corners are learnt a losing pair leaves
    # after the first round's 8 (the sign test needs 8 one-signed paired episodes at 0.95 over 9 tested rounds)
    assert full.costs[-1].full >= 4 * 12 * 20 * 3 and full.costs[-1].saved > 0.5
    # the same config and seed: the same race
    again = RecordingObserver()
    Driver(cfg, ts.names, InlineWorkers(cfg, 4), again).run()
    assert_same_e_steps(full, again)
    assert [c.spent for c in again.costs] == spent
    _, part = resume_inline(cfg, ts.names, full, 30, 4)
    assert_same_e_steps(full, part, first=30)
    assert [c.spent for c in part.costs] == spent[30:]


def test_a_racing_e_step_on_a_step_budget_saves_steps_and_is_deterministic():
    cfg = C.load(GRID, ["em.e_step=racing", "em.eval_steps=100", "em.iterations=30"])
    ts = make_task_set(cfg.tasks)
    runs = []
    for _ in range(2):
        observer = RecordingObserver()
        summary = Driver(cfg, ts.names, InlineWorkers(cfg, 4), observer).run()
        runs.append((summary, observer))
    (summary, observer), (_, again) = runs
    assert_same_e_steps(observer, again)
    assert [c.spent for c in observer.costs] == [c.spent for c in again.costs]
    # the full E-step's estimate: the budget per pair, or what a pair that raced to the end played (a budget
    # overruns by less than one 7-step episode)
    assert all(4 * 12 * 100 <= c.full < 4 * 12 * 107 and c.spent <= c.full for c in observer.costs)
    assert observer.costs[-1].saved > 0.3 and is_exact(summary["assignment"], ts.true_clusters())


def test_the_final_assignment_is_scored_held_out_on_start_states_of_its_own_shared_by_every_strategy():
    from emcluster_dist.evaluator import start_seed

    asked = []
    real = InlineWorkers.evaluate

    def spy(self, iteration, pairs, request=None):
        asked.append((iteration, list(pairs), request))
        return real(self, iteration, pairs, request)

    InlineWorkers.evaluate = spy
    try:
        em, obs, ts, _ = run_inline(GRID, "em.iterations=3")
        first = asked[:]
        again = run_inline(GRID, "em.iterations=3")[0]
        del asked[:]
        run_inline(GRID, "em.iterations=3", "em.strategy=single")
    finally:
        InlineWorkers.evaluate = real
    iteration, pairs, request = first[-1]                    # after the final E-step
    assert iteration == 0 and request.start_stream == "held_out_start" and request.stream == "held_out"
    assert pairs == sorted((p, t) for t, p in enumerate(em["assignment"]))
    assert asked[-1][0] == 0 and asked[-1][2] == request   # SP meets the same start states
    assert len(em["held_out_returns"]) == 12 and em["held_out_mean"] == pytest.approx(np.mean(em["held_out_returns"]))
    assert em["held_out_eval_steps"] > 0 and em["eval_steps"] == sum(c.spent for c in obs.costs)   # counted apart
    assert em["held_out_returns"] == again["held_out_returns"]                                     # reproducible
    held = {start_seed(0, 0, t, j, "held_out_start") for t in range(12) for j in range(3)}
    chosen = {start_seed(0, i, t, j) for i in range(4) for t in range(12) for j in range(3)}
    assert not held & chosen                                  # none of the states that chose the assignment


def test_held_out_episodes_sets_the_held_out_scores_episodes_and_nothing_else():
    from emcluster_dist.em.rules import full_request, held_out_request

    em = C.load(CONFIGS / "corner_grid.yaml", ["em.held_out_episodes=10"]).em
    assert held_out_request(em).episodes == 10 and full_request(em).episodes == em.eval_episodes == 3
    steps = C.load(CONFIGS / "atari_smoke.yaml", ["em.held_out_episodes=10"]).em
    assert (held_out_request(steps).steps, held_out_request(steps).min_episodes) == (steps.eval_steps, 10)
    assert full_request(steps).min_episodes == 0
    plain = C.load(CONFIGS / "atari_smoke.yaml").em
    assert held_out_request(plain).min_episodes == 0 and held_out_request(plain).steps == plain.eval_steps
