"""Collector actors on Ray feeding a replay actor while the learner only trains: the learner keeps its
update schedule, and a dead collector is replaced (fixed order's identical runs:
tests/full/test_collectors_full.py)."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.collector import Collector

import conftest
from conftest import CONFIGS, RecordingObserver


PENDULUM = [*conftest.PENDULUM, "runtime.collectors=1"]


@pytest.mark.ray
@pytest.mark.slow
def test_on_ray_collectors_feed_the_replay_the_learner_keeps_its_schedule_and_a_dead_one_is_replaced(
        ray_local, tmp_path, monkeypatch):
    import ray

    from emcluster_dist.driver import Driver
    from emcluster_dist.tasks import make_task_set

    # arrival order, the collectors writing straight into the replay actor (the default, fixed order, is
    # what the MinAtar smoke runs here and tests/full/test_collectors_full.py checks for identical runs)
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.iterations=1", "runtime.collectors=2", "em.n_policies=1",
                                             "runtime.collector_sync_steps=50", "em.steps_per_m_step=400",
                                             "runtime.collector_order=arrival"])

    def second_round_of_iteration_1(self, calls, args):     # collect(iteration, ...); a closure: Ray ships it by value
        self.rounds_in_1 = getattr(self, "rounds_in_1", 0) + (args[0] == 1)
        return args[0] == 1 and self.rounds_in_1 == 2

    # one collector dies inside its second round of the M-step of iteration 1
    conftest.dying(monkeypatch, "CollectorActor", Collector, "collect", second_round_of_iteration_1,
                   tmp_path / "died")
    workers = conftest.ray_workers(cfg, 1)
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


