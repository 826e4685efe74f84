"""em.n_policies grow (em/grow.py): the split rules on hand-made returns, then whole in-process runs
on the chain and the corner grid: the tree they grow, its table, determinism and resume."""

import numpy as np
import pyarrow.parquet as pq
import pytest

from emcluster_dist import config as C
from emcluster_dist.em.clusters import is_exact
from emcluster_dist.em.grow import Growth, cut_at_largest_gap, gain, spread

from conftest import CONFIGS, PENDULUM, assert_same_e_steps, cli, one_error_line, resume_inline, run_inline

GRID = CONFIGS / "corner_grid.yaml"
CHAIN = CONFIGS / "chain.yaml"
NAN = np.nan


def test_spread_cut_and_gain_on_hand_made_returns():
    assert spread(np.array([10.0, 10.0])) == 0.0 and spread(np.array([10.0, 2.0])) == pytest.approx(0.8)
    assert spread(np.array([-1.0, -3.0])) == pytest.approx(2 / 3) and spread(np.zeros(3)) == 0.0
    keep, give = cut_at_largest_gap(np.array([4, 7, 9, 2]), np.array([9.0, 1.0, 8.5, 2.0]))
    assert keep.tolist() == [4, 9] and give.tolist() == [2, 7]          # 1, 2 | 8.5, 9: the gap of 6.5
    # the better child per task against the parent, over the parent's summed |returns|
    assert gain(np.array([10.0, 2.0]), np.array([10.0, 1.0]), np.array([3.0, 9.0])) == pytest.approx(7 / 12)
    assert gain(np.array([-4.0, -4.0]), np.array([-2.0, -4.0]), np.array([-5.0, -5.0])) == pytest.approx(0.25)


def _returns(rows):
    return np.array(rows, dtype=float)


def test_a_wide_spread_starts_a_trial_with_the_parent_as_control_and_a_gain_keeps_it():
    g = Growth(n=5, warmup=1, trial=2, gain_needed=0.25)
    r0 = _returns([[10, 10, 1, 2], *[[NAN] * 4] * 4])
    assert g.update(r0, 0) == [] and g.live.tolist() == [True, False, False, False, False]   # warm-up
    assert g.assignment(r0).tolist() == [0, 0, 0, 0]
    (split,) = g.update(r0, 1)
    assert (split.kind, split.parent, split.first, split.second) == ("split", 0, 1, 2)
    assert split.first_tasks == (0, 1) and split.second_tasks == (2, 3) and split.parent_returns == (10, 10, 1, 2)
    sets, shares = g.training_sets()
    assert {p: t.tolist() for p, t in sets.items()} == {0: [0, 1, 2, 3], 1: [0, 1], 2: [2, 3]}
    assert shares == {1: 0.5, 2: 0.5}
    # during the trial the cluster stays the parent's; the children are scored
    r2 = _returns([[10, 10, 3, 3], [10, 10, 2, 2], [4, 4, 9, 9], *[[NAN] * 4] * 2])
    assert g.assignment(r2).tolist() == [0, 0, 0, 0] and g.update(r2, 2) == []
    # judged: the better child per task (10, 10, 9, 9) against the parent (10, 10, 3, 3): +12 / 26
    r3 = r2.copy()
    assert g.assignment(r3).tolist() == [1, 1, 2, 2]
    (kept,) = g.update(r3, 3)
    assert kept.kind == "kept" and kept.first_tasks == (0, 1) and kept.second_tasks == (2, 3)
    assert kept.gain == pytest.approx(12 / 26) and g.live.tolist() == [False, True, True, False, False]
    assert g.training_sets() is None


def test_no_gain_undoes_the_split_and_the_parent_waits_before_it_is_tried_again():
    g = Growth(n=3, warmup=0, trial=1, gain_needed=0.25)
    r0 = _returns([[10, 5], [NAN, NAN], [NAN, NAN]])
    (split,) = g.update(r0, 0)
    assert split.kind == "split" and split.first_tasks == (0,) and split.second_tasks == (1,)
    (undone,) = g.update(_returns([[10, 6], [10, 5], [9, 6.5]]), 1)      # +0.5 / 16: below 0.25
    assert undone.kind == "undone" and undone.gain == pytest.approx(0.5 / 16)
    assert g.live.tolist() == [True, False, False]
    # the parent is not proposed again for 2 x trial E-steps, then it is
    assert g.update(r0, 2) == [] and g.update(r0, 3)[0].kind == "split"


def test_no_split_without_room_nor_at_the_final_e_step_and_idle_policies_stop():
    # three slots, two live: no room for a trial's two children
    g = Growth(n=3, warmup=0, trial=2, gain_needed=0.1)
    g.live[:] = [True, True, False]
    assert g.update(_returns([[10, 1, 1], [1, 1, 10], [NAN] * 3]), 0) == []
    g = Growth(n=3, warmup=0, trial=2, gain_needed=0.1, last=1)
    assert g.update(_returns([[10, 1], [NAN, NAN], [NAN, NAN]]), 0) == []          # the final E-step
    # near-ties go to the bigger cluster; a policy that then holds nothing for `trial` E-steps stops
    g = Growth(n=4, warmup=100, trial=2, gain_needed=0.1, tolerance=0.05)
    g.live[:] = [True, True, False, False]
    r = _returns([[10, 10, 9.8], [1, 1, 10], [NAN] * 3, [NAN] * 3])
    assert g.assignment(r).tolist() == [0, 0, 0]
    g.update(r, 0)
    assert g.live.tolist() == [True, True, False, False]
    g.update(r, 1)
    assert g.live.tolist() == [True, False, False, False]


@pytest.mark.parametrize("key, value", [("em.e_step", "racing"), ("em.assignment", "soft"), ("em.schedule", "overlap")])
def test_grow_refuses_what_it_does_not_compose_with_in_one_line(tmp_path, capfd, key, value):
    line = one_error_line(cli(capfd, "train", GRID, "--set", "em.n_policies=grow", "--set", f"{key}={value}",
                              "--run-dir", tmp_path / "r"))
    assert f"{key}: {value} does not compose with em.n_policies grow" in line and not (tmp_path / "r").exists()


def test_grow_refuses_other_strategies_and_too_few_policies_and_takes_replay_algorithms():
    with pytest.raises(C.ConfigError, match="em.n_policies: grow is for strategy em, not single"):
        C.load(GRID, ["em.n_policies=grow", "em.strategy=single"])
    with pytest.raises(C.ConfigError, match="em.max_policies: a growing run needs room for 2 policies"):
        C.load(GRID, ["em.n_policies=grow", "em.max_policies=1"])
    assert C.load(CONFIGS / "pendulum.yaml", ["em.n_policies=grow"]).replay.persist     # a replay: copied


def test_a_child_of_a_replay_algorithm_starts_as_its_parents_weights_and_replay_and_then_goes_apart():
    """In-process (InlineWorkers), TD3: a split's child gets its parent's state and a deep copy of its
    replay; the child's M-step then adds to its own replay only. (On Ray, with the replay on disk:
    tests/full/test_grow_replay.py.)"""
    from emcluster_dist.runtime.inline import InlineWorkers

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.n_policies=grow", "em.max_policies=2"])
    workers = InlineWorkers(cfg, 3)
    both = np.zeros(2, np.int64)
    workers.train(0, both, [0])
    workers.copy_policy(0, 2)
    parent, child = workers.learners[0], workers.learners[2]
    for k, v in parent.get_state().arrays.items():
        np.testing.assert_array_equal(v, child.get_state().arrays[k], err_msg=k)
    assert child.get_state().counters == parent.get_state().counters
    held = len(parent.replay)
    assert held == len(child.replay) == 300
    a, b = (r.sample(8, np.random.default_rng(1)) for r in (parent.replay, child.replay))
    np.testing.assert_array_equal(a.obs, b.obs)
    workers.train(1, np.full(2, 2), [2])
    assert len(parent.replay) == held and len(child.replay) == held + 300


GROWN = ["em.n_policies=grow", "em.max_policies=4", "em.iterations=60", "observe.progress_interval_s=1000"]


@pytest.mark.slow
def test_a_growing_grid_run_finds_the_corners_from_one_policy_and_resumes_exactly():
    summary, obs, ts, _ = run_inline(GRID, *GROWN)
    assert is_exact(np.array(summary["assignment"]), ts.true_clusters())
    kinds = [e.kind for e in obs.splits]
    assert kinds.count("kept") >= 3 and kinds[0] == "split" and obs.splits[0].iteration == 6   # warmup 6
    # only live policies are scored: one at the start, the trial's three beside the others later
    assert np.isfinite(obs.e_steps[0][2]).any(axis=1).tolist() == [True, False, False, False, False]
    first = obs.splits[0]
    assert np.isfinite(obs.e_steps[first.iteration + 1][2]).any(axis=1)[[first.first, first.second]].all()
    # a trial's children train their parts for their shares of T_M, the parent T_M
    (it, results), = [m for m in obs.m_steps if m[0] == first.iteration]
    steps = {r.policy: r.env_steps for r in results}
    assert steps[first.parent] >= 500 and 0 < steps[first.first] < 500 and 0 < steps[first.second] < 500
    # the same config and seed grow the same tree; a resume from a checkpoint in a trial goes on as it did
    again = run_inline(GRID, *GROWN)[1]
    assert again.splits == obs.splits
    cfg = C.load(GRID, GROWN)
    resumed, part = resume_inline(cfg, ts.names, obs, first.iteration + 1, 5)
    assert_same_e_steps(obs, part, first=first.iteration + 1)
    assert part.splits == [e for e in obs.splits if e.iteration >= first.iteration + 1]
    def timeless(s):
        return {k: v for k, v in s.items() if "wall" not in k}

    assert timeless(resumed) == timeless(summary)


@pytest.mark.slow
def test_a_growing_chain_run_splits_once_into_the_two_directions():
    summary, obs, ts, _ = run_inline(CHAIN, "em.n_policies=grow", "em.max_policies=2", "em.iterations=60")
    assert is_exact(np.array(summary["assignment"]), ts.true_clusters())
    assert [e.kind for e in obs.splits if e.kind != "undone"][:2] == ["split", "kept"]


def test_the_splits_table_holds_each_event_with_its_evidence(tmp_path):
    from emcluster_dist.em.grow import Split
    from emcluster_dist.observe.tables import MetricsTables

    names = ("a", "b", "c")
    t = MetricsTables(tmp_path, names, resume_iteration=0)
    t.add_split(4, 100, Split("split", 4, 0, 1, 2, (0, 1, 2), (0, 2), (1,), (9.0, 1.0, 8.0), (9.0, 1.0, 8.0),
                              (9.0, 1.0, 8.0)))
    t.add_split(6, 300, Split("kept", 6, 0, 1, 2, (0, 1, 2), (0, 2), (1,), (9.0, 2.0, 8.0), (9.0, 1.0, 8.5),
                              (3.0, 7.0, 2.0), 0.3))
    table = pq.read_table(tmp_path / "splits.parquet").to_pydict()
    assert table["event"] == ["split", "kept"] and table["first_tasks"] == [["a", "c"]] * 2
    assert table["second_tasks"] == [["b"]] * 2 and table["tasks"] == [["a", "b", "c"]] * 2
    assert table["second_returns"][1] == [3.0, 7.0, 2.0] and table["gain"] == [0.0, 0.3]
    resumed = MetricsTables(tmp_path, names, resume_iteration=5)      # a resume from iteration 5 redoes E-step 6
    resumed.add_split(6, 300, Split("undone", 6, 0, 1, 2, (0, 1, 2), (0, 1, 2), (), (1.0,) * 3, (1.0,) * 3,
                                    (1.0,) * 3))
    assert pq.read_table(tmp_path / "splits.parquet").to_pydict()["event"] == ["split", "undone"]


@pytest.mark.slow
def test_a_growing_run_directory_holds_its_tree_and_plot_draws_it(tmp_path, capsys):
    from emcluster_dist.cli import main
    from emcluster_dist.em import policies_of
    from emcluster_dist.observe.plots import growth_tree
    from emcluster_dist.runner import train
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    cfg = C.load(GRID, [*GROWN, "observe.tensorboard=false"])
    ts = make_task_set(cfg.tasks)
    run = tmp_path / "run"
    summary = train(cfg, ts, run, resume=False, workers=InlineWorkers(cfg, policies_of(cfg.em, len(ts.names))))
    said = capsys.readouterr().out
    assert "split at E-step 6: policy 0 on trial as two copies, policy 1 on " in said
    assert "split of policy 0 kept at E-step 9 (gain +" in said
    table = pq.read_table(run / "metrics" / "splits.parquet").to_pydict()
    assert table["event"][:2] == ["split", "kept"] and table["tasks"][0] == list(ts.names)
    tree = growth_tree(run)
    finals = sorted(tuple(tasks) for tasks in tree["leaves"].values() if tasks)
    labels = np.array(ts.true_clusters())
    corners = [tuple(sorted((ts.names[t] for t in np.flatnonzero(labels == c)), key=str)) for c in set(labels)]
    assert sorted(tuple(sorted(f, key=str)) for f in finals) == sorted(corners)
    assert tree["nodes"][0]["children"] and tree["last"] == summary["iterations"]
    assert main(["plot", str(run), "--out", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "tree_run.png").stat().st_size > 10_000
