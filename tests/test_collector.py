"""Collector actors (runtime.collectors): rounds of play with pulled weights, whole episodes,
their own streams; on Ray, feeding a replay actor while the learner only trains."""
import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.collector import Collector
from emcluster_dist.learner import Learner, replay_spec
from emcluster_dist.replay import LocalReplay
from emcluster_dist.types import NonFinite

import conftest
from conftest import CONFIGS, RecordingObserver, nan_envs

PENDULUM = [*conftest.PENDULUM, "runtime.collectors=1"]
ASSIGNMENT = np.array([0, 0])


def collector(*overrides, index=0):
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, *overrides])
    c = Collector(cfg, 0, index, None)
    c.replay = LocalReplay(replay_spec(cfg, c.task_set).make())
    return cfg, c


def test_rounds_play_their_steps_carry_the_episode_over_and_the_last_round_finishes_it():
    cfg, c = collector()
    state = c.algo.acting_state()
    a = c.collect(0, ASSIGNMENT, state, 150)
    assert a.steps == 150 and sum(n for _, n in a.task_steps) == 150
    assert len(a.returns) == 1 and not a.finished            # one 100-step episode done, the next half played
    b = c.collect(0, ASSIGNMENT, state, 30)
    assert b.steps == 30 and b.returns == [] and not b.finished
    last = c.collect(0, ASSIGNMENT, state, 0, finish=True)
    assert last.steps == 20 and len(last.returns) == 1 and last.finished
    assert c.collect(0, ASSIGNMENT, state, 0, finish=True).steps == 0    # nothing left in progress
    assert len(c.replay.service.store) == 200


def test_each_collector_plays_its_own_derived_stream_with_the_weights_it_is_given():
    learner = Learner(C.load(CONFIGS / "pendulum.yaml", PENDULUM), 0)
    state = learner.algo.acting_state()
    assert set(state.arrays) == {k for k in learner.get_state().arrays if k.startswith("actor/")}

    def rows(index):
        _, c = collector("algorithm.random_warmup=false", index=index)
        c.collect(4, ASSIGNMENT, state, 120)
        for key, value in state.arrays.items():
            np.testing.assert_array_equal(c.algo.actor.state_dict()[key.split("/", 1)[1]].numpy(), value)
        ring = c.replay.service.store.rings[0]
        return ring.obs[:120].copy(), ring.action[:120].copy()

    first, again, other = rows(0), rows(0), rows(1)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    assert not np.array_equal(first[0], other[0])


def test_a_non_finite_step_in_a_collector_stops_naming_it_or_is_skipped_and_counted():
    _, c = collector()
    nan_envs(c, 5)
    with pytest.raises(NonFinite, match=r"policy 0, M-step of iteration 2, collector 0, task \d, step 5 of the "
                                        r"episode: non-finite reward nan"):
        c.collect(2, ASSIGNMENT, c.algo.acting_state(), 50)
    _, c = collector("faults.on_nonfinite=skip")
    nan_envs(c, 5)
    got = c.collect(0, ASSIGNMENT, c.algo.acting_state(), 50)
    assert got.steps == 50 and got.skipped == 10 and got.returns == []
    assert len(c.replay.service.store) == 40 and np.isfinite(c.replay.service.store.rings[0].reward[:40]).all()


def test_collectors_need_a_replay_actor_and_gpus_need_collectors():
    with pytest.raises(C.ConfigError, match="runtime.collectors: collectors feed a replay actor"):
        C.from_dict({"runtime": {"collectors": 1}})                       # tabular_q
    with pytest.raises(C.ConfigError, match="runtime.collectors: collectors feed a replay actor"):
        C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "replay.actor=false"])
    with pytest.raises(C.ConfigError, match="runtime.collector_gpus: set runtime.collectors too"):
        C.load(CONFIGS / "pendulum.yaml", ["runtime.collector_gpus=0.5"])
    with pytest.raises(C.ConfigError, match="runtime.collector_gpus: above 1 it must be a whole number"):
        C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "runtime.collector_gpus=1.5"])


@pytest.mark.ray
@pytest.mark.slow
def test_on_ray_collectors_feed_the_replay_the_learner_keeps_its_schedule_and_a_dead_one_is_replaced(
        ray_local, tmp_path, monkeypatch):
    import ray

    from emcluster_dist.driver import Driver
    from emcluster_dist.runtime import ray_workers as rw
    from emcluster_dist.tasks import make_task_set

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.iterations=1", "runtime.collectors=2", "em.n_policies=1",
                                             "runtime.collector_sync_steps=50", "em.steps_per_m_step=400"])

    def second_round_of_iteration_1(self, calls, args):     # collect(iteration, ...); a closure: Ray ships it by value
        self.rounds_in_1 = getattr(self, "rounds_in_1", 0) + (args[0] == 1)
        return args[0] == 1 and self.rounds_in_1 == 2

    # one collector dies inside its second round of the M-step of iteration 1
    conftest.dying(monkeypatch, "CollectorActor", Collector, "collect", second_round_of_iteration_1,
                   tmp_path / "died")
    workers = rw.RayWorkers.start(cfg, 1)
    try:
        assert [len(c) for c in workers.collectors] == [2]
        obs = RecordingObserver()
        summary = Driver(cfg, make_task_set(cfg.tasks).names, workers, obs).run()
        results = obs.m_steps[0][1]
        sizes = ray.get([r.size.remote() for r in workers.replays])
        for r, size in zip(results, sizes):
            # 400 steps handed out in rounds of 50, then each collector finishes its 100-step episode
            assert r.env_steps == size == 100 * r.episodes and 400 <= r.env_steps <= 600
            assert r.metrics["updates"] == r.env_steps - 200          # one update per step after the warm-up
            assert r.metrics["collector_steps_per_s"] > 0 and np.isfinite(r.mean_episode_return)
        assert summary["env_steps"] == sum(sizes)
        assert not (tmp_path / "died").exists()
        # the collector that dies mid-M-step: its policy is restarted and the M-step redone
        again = workers.train(1, np.array([0, 0]))
        assert (tmp_path / "died").exists() and len(workers.budget.events) == 1
        assert "the learner of policy 0 failed during the M-step of iteration 1" in workers.budget.events[0]
        assert all(r.env_steps >= 400 for r in again)
    finally:
        workers.close()


def _two_m_steps_with_collectors(cfg, run_dir):
    """Two M-steps of one TD3 policy fed by its collectors: (results, states, replay sizes, failures)."""
    import ray

    workers = conftest.ray_workers(cfg, 1, run_dir=run_dir)
    try:
        plan = np.array([0, 0])
        results = workers.train(0, plan) + workers.train(1, plan)
        return results, workers.get_states(), ray.get(workers.replays[0].sizes.remote()), list(workers.budget.events)
    finally:
        workers.close()


@pytest.mark.ray
@pytest.mark.slow
def test_under_fixed_order_two_runs_with_collectors_are_identical_and_a_redone_m_step_too(ray_local, tmp_path,
                                                                                       monkeypatch):
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "runtime.collectors=2", "runtime.collector_order=fixed",
                                             "em.n_policies=1", "runtime.collector_sync_steps=50",
                                             "em.steps_per_m_step=400", "replay.persist=true",
                                             "replay.segment_rows=64"])
    want, want_states, want_sizes, _ = _two_m_steps_with_collectors(cfg, tmp_path / "a")

    def second_round_of_iteration_1(self, calls, args):     # a closure: Ray ships it by value
        self.rounds_in_1 = getattr(self, "rounds_in_1", 0) + (args[0] == 1)
        return args[0] == 1 and self.rounds_in_1 == 2

    conftest.dying(monkeypatch, "CollectorActor", Collector, "collect", second_round_of_iteration_1,
                   tmp_path / "died")
    got, states, sizes, events = _two_m_steps_with_collectors(cfg, tmp_path / "b")
    assert (tmp_path / "died").exists() and len(events) == 1
    assert "the learner of policy 0 failed during the M-step of iteration 1" in events[0]
    assert [(r.env_steps, r.episodes, r.mean_episode_return, r.metrics["updates"]) for r in got] == \
        [(r.env_steps, r.episodes, r.mean_episode_return, r.metrics["updates"]) for r in want]
    assert sizes == want_sizes
    for key in want_states[0].arrays:
        np.testing.assert_array_equal(states[0].arrays[key], want_states[0].arrays[key])


def test_collector_order_fixed_needs_collectors():
    with pytest.raises(C.ConfigError, match="runtime.collector_order: set runtime.collectors too"):
        C.load(CONFIGS / "pendulum.yaml", ["runtime.collector_order=fixed"])
