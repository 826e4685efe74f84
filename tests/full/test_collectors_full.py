"""Collectors on Ray beyond the gate's case (tests/ray/test_collector_ray.py): under
runtime.collector_order=fixed two runs with collectors are identical, and so is an M-step redone after
a collector died in it."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.collector import Collector

import conftest
from conftest import CONFIGS


PENDULUM = [*conftest.PENDULUM, "runtime.collectors=1"]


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
