"""The cost model of docs/scaling.md, on hand-computed cases."""

import json
from dataclasses import asdict

import pytest

from emcluster_dist import config as C
from emcluster_dist.costmodel import Layout, Rates, _makespan, pair_steps, predict, updates_in, whole_episodes
from emcluster_dist.observe.files import write_json_atomic

from conftest import CONFIGS



def test_updates_start_after_min_replay_one_every_update_period():
    smoke = C.load(CONFIGS / "atari_smoke.yaml")          # T_M 1,000, min_replay 500, period 4
    assert [updates_in(smoke, i) for i in range(3)] == [125, 250, 250]
    assert [updates_in(smoke, i, played=1200) for i in range(2)] == [175, 300]     # 501-1200, 1201-2400
    paper = C.load(CONFIGS / "atari12.yaml")              # T_M 250,000, min_replay 20,000
    assert [updates_in(paper, i) for i in range(2)] == [57_500, 62_500]
    assert updates_in(C.load(CONFIGS / "atari_smoke.yaml", ["algorithm.min_replay=5000"]), 3) == 0


def test_budgets_are_played_in_whole_episodes_and_items_go_longest_first_to_the_least_loaded():
    assert whole_episodes(1000, 300) == 1200 and whole_episodes(1000, None) == 1000
    assert whole_episodes(250_000, 27_000, writers=4) == 4 * 3 * 27_000      # each collector ends its episode
    assert pair_steps(C.load(CONFIGS / "atari_smoke.yaml")) == 300          # budget 200, episodes cut at 300
    assert pair_steps(C.load(CONFIGS / "atari_smoke.yaml"), episode=150) == 300
    assert pair_steps(C.load(CONFIGS / "atari12.yaml")) == 27_000
    assert _makespan([3.0, 2.0, 2.0, 1.0], 2) == 4.0
    assert _makespan([5.0, 1.0], 4) == 5.0


def test_a_prediction_by_hand(tmp_path):
    cfg = C.load(CONFIGS / "atari_smoke.yaml")
    rates = Rates("atari_smoke", eval_steps_per_s=100.0, raw_steps_per_s=1000.0, collect_steps_per_s=50.0,
                  updates_per_s=2.0, sample_s=0.1)
    write_json_atomic(tmp_path / "r.json", asdict(rates))
    assert Rates.load(tmp_path / "r.json") == rates and json.loads((tmp_path / "r.json").read_text())["config"]
    # episodes of 250 steps: a pair plays 200 -> 250 steps, a policy's collector 1,000 -> 1,000
    got = predict(cfg, rates, Layout(cpus=2, evaluators=1, collectors_per_policy=1, learner_updates_per_s=2.0,
                                     episode_steps=250))
    # E-step: 2 items (one per policy) of 2 games x 250 steps at 100 steps/s, one evaluator
    assert got.eval_steps == 1000 and got.e_step_s == pytest.approx(10.0) and got.e_bound == "the busiest evaluator"
    # M-step 0: per policy play 1,000 / 50 = 20 s beside 125 updates / 2 = 62.5 s, whose batches cost the
    # replay actor 125 x 0.1 = 12.5 s; both policies' CPU time 2 x (20 + 62.5 + 12.5) over 2 CPUs = 95 s.
    # M-step 1: 250 updates: 2 x (20 + 125 + 25) / 2 = 170 s
    assert got.played == 1000 and got.updates == [250, 500]
    assert got.m_step_s == pytest.approx([95.0, 170.0]) and got.m_bound == ["CPUs", "CPUs"]
    assert got.loop_s() == pytest.approx(3 * 10.0 + 95.0 + 170.0)
    # em.schedule overlap: iteration 1's E-step beside its M-step on the same 2 CPUs: the M-step's 340 CPU
    # seconds and the E-step's 10 over 2 CPUs, 175 s, more than either half alone
    assert got.iteration_s(1, "overlap") == pytest.approx((10.0 + 340.0) / 2)
    assert got.loop_s("overlap") == pytest.approx(10.0 + 95.0 + 175.0 + 10.0)
    wide = predict(cfg, rates, Layout(cpus=64, evaluators=4, collectors_per_policy=1, learner_updates_per_s=2.0,
                                      episode_steps=250))
    assert wide.e_step_s == pytest.approx(5.0) and wide.m_step_s == pytest.approx([62.5, 125.0])
    assert wide.m_bound == ["updates", "updates"]
    # with CPUs to spare the E-step hides behind the M-step: 5 + 62.5, then 125, then the final 5
    assert wide.loop_s("overlap") == pytest.approx(5.0 + 62.5 + 125.0 + 5.0)
    # at the cap (300): pairs play 300 steps, a collector 1,200, so 175 and 300 updates
    capped = predict(cfg, rates, Layout(cpus=2, evaluators=1, collectors_per_policy=1, learner_updates_per_s=2.0))
    assert capped.played == 1200 and capped.updates == [350, 600] and capped.e_step_s == pytest.approx(12.0)
    assert capped.m_step_s == pytest.approx([2 * (24 + 87.5 + 17.5) / 2, 2 * (24 + 150 + 30) / 2])


def test_the_footprint_counts_each_replays_memory_on_its_groups_node_and_batches_that_would_cross():
    from emcluster_dist.costmodel import footprint
    from emcluster_dist.frame_replay import frame_ring_bytes

    cfg = C.load(CONFIGS / "atari12.yaml")
    rates = Rates("atari12", eval_steps_per_s=662.0, raw_steps_per_s=1500.0, collect_steps_per_s=248.0,
                  updates_per_s=1.87, sample_s=0.002)
    got = predict(cfg, rates, Layout(cpus=64, evaluators=24, collectors_per_policy=4, learner_updates_per_s=248.0,
                                     episode_steps=1))
    four = footprint(cfg, 4, got)
    # a ring of 3e5 84x84 frames per game, 12 games a policy can train, and the log rows not yet on disk
    assert four.replay_bytes == 12 * frame_ring_bytes(300_000, (84, 84)) + 4 * 10_000 * 84 * 84
    assert four.groups_per_node == 1 and four.memory_per_node == four.replay_bytes
    # 32 rows of two 4x84x84 uint8 stacks; 62,500 updates per policy per M-step
    assert four.batch_bytes == 32 * 2 * 4 * 84 * 84 and four.batches == 250_000
    assert four.batch_bytes_apart == 250_000 * four.batch_bytes
    one = footprint(cfg, 1, got)
    assert one.groups_per_node == 4 and one.memory_per_node == 4 * four.replay_bytes and one.batch_bytes_apart == 0
    assert footprint(cfg, 3, got).groups_per_node == 2


def test_the_evaluator_rate_is_taken_at_the_rows_a_batch_plays():
    rates = Rates("atari12", eval_steps_per_s=100.0, raw_steps_per_s=1000.0, collect_steps_per_s=50.0,
                  updates_per_s=2.0, sample_s=0.1, rows_steps_per_s={"1": 30.0, "2": 50.0, "4": 80.0, "8": 100.0})
    assert rates.eval_rate(2) == 50.0 and rates.eval_rate(8) == 100.0
    assert rates.eval_rate(3) == 75.0 and rates.eval_rate(12) == 150.0      # scaled from the count below
    assert Rates("x", 100.0, 1.0, 1.0, 1.0, 0.1).eval_rate(2) == 100.0     # no rows measured
    # atari12 with envs_per_actor 2: 24 items of one batch of 2 games, each at the 2-row rate
    cfg = C.load(CONFIGS / "atari12.yaml", ["runtime.envs_per_actor=2"])
    got = predict(cfg, rates, Layout(cpus=256, evaluators=24, collectors_per_policy=16, learner_updates_per_s=990.0,
                                     episode_steps=1))
    assert got.e_step_s == pytest.approx(2 * 27_000 / 50.0)


def test_pool_sized_batches_keep_every_item_within_an_evaluators_mean_load(tmp_path):
    from emcluster_dist.evaluator import eval_batch_size, work_items
    from emcluster_dist.observe.run_dir import prepare

    pairs = [(p, t) for p in range(4) for t in range(12)]                   # atari12: 48 pairs
    fixed = C.load(CONFIGS / "atari12.yaml")
    assert eval_batch_size(fixed) == 8                                      # 8 items for 24 evaluators
    assert len(work_items(pairs, 8, 24)) == 8
    for evaluators, batch, items in ((24, 2, 24), (12, 4, 12), (96, 1, 48), (2, 8, 4)):
        cfg = C.load(CONFIGS / "atari12.yaml", ["runtime.eval_batch=pool", f"runtime.evaluators={evaluators}"])
        assert eval_batch_size(cfg) == batch, evaluators
        got = work_items(pairs, batch, evaluators)
        # no item longer than the mean load (48 / evaluators pairs), where one pair is not already longer
        assert len(got) == items and max(len(tasks) for _, tasks in got) <= max(1, 48 / evaluators), evaluators
    rates = Rates("atari12", eval_steps_per_s=315.0, raw_steps_per_s=1000.0, collect_steps_per_s=50.0,
                  updates_per_s=2.0, sample_s=0.001, rows_steps_per_s={"1": 158.0, "2": 194.0, "4": 250.0, "8": 315.0})
    pool = C.load(CONFIGS / "atari12.yaml", ["runtime.eval_batch=pool"])
    layout = Layout(cpus=64, evaluators=24, collectors_per_policy=4, learner_updates_per_s=248.0, episode_steps=1)
    assert predict(pool, rates, layout).e_step_s == pytest.approx(2 * 27_000 / 194.0)
    assert predict(fixed, rates, layout).e_step_s == pytest.approx(8 * 27_000 / 315.0)     # the 8-game item
    with pytest.raises(C.ConfigError, match="runtime.eval_batch: pool sizes step-budget E-steps"):
        C.load(CONFIGS / "corner_grid.yaml", ["runtime.eval_batch=pool"])
    # under pool the evaluator count sizes the batches: a resume may not change it
    prepare(tmp_path / "run", pool, resume=False)
    with pytest.raises(C.ConfigError, match="runtime.evaluators: is 12"):
        prepare(tmp_path / "run", C.load(CONFIGS / "atari12.yaml", ["runtime.eval_batch=pool", "runtime.evaluators=12"]),
                resume=True)


def test_queue_batches_are_a_policys_tasks_one_item_each_on_the_evaluators_slots(tmp_path):
    from emcluster_dist.evaluator import eval_batch_size, eval_envs, work_items
    from emcluster_dist.observe.run_dir import prepare

    queue = C.load(CONFIGS / "atari12.yaml", ["runtime.eval_batch=queue", "runtime.evaluators=2"])
    assert eval_batch_size(queue) == 12 and eval_envs(queue, 12) == 8          # 12 games queued on 8 slots
    items = work_items([(p, t) for p in range(4) for t in range(12)], 12, 2)
    assert [(p, len(tasks)) for p, tasks in items] == [(p, 12) for p in range(4)]
    rates = Rates("atari12", eval_steps_per_s=315.0, raw_steps_per_s=1000.0, collect_steps_per_s=50.0,
                  updates_per_s=2.0, sample_s=0.001, rows_steps_per_s={"1": 158.0, "2": 194.0, "4": 250.0, "8": 315.0})
    layout = Layout(cpus=8, evaluators=2, collectors_per_policy=1, learner_updates_per_s=248.0, episode_steps=1)
    assert predict(queue, rates, layout).e_step_s == pytest.approx(2 * 12 * 27_000 / 315.0)  # two items each
    with pytest.raises(C.ConfigError, match="runtime.eval_batch: queue sizes step-budget E-steps"):
        C.load(CONFIGS / "corner_grid.yaml", ["runtime.eval_batch=queue"])
    # the batches make the scores: a resume may not change eval_batch, though runtime.* may change
    prepare(tmp_path / "run", queue, resume=False)
    with pytest.raises(C.ConfigError, match="runtime.eval_batch: is 'fixed'"):
        prepare(tmp_path / "run", C.load(CONFIGS / "atari12.yaml", ["runtime.evaluators=2"]), resume=True)
