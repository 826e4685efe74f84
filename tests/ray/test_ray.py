"""The Ray runtime for real on the shared local 2-CPU instance: actors, the object store, work items,
the CPU plan, replay actors and their clients, determinism, and Ray runs equal to in-process runs
(automatic n, racing; any evaluator count and soft: tests/ray/test_ray_equals.py)."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.config import RuntimeConfig
from emcluster_dist.driver import Driver
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set

from conftest import (CONFIGS, PENDULUM, RecordingObserver, assert_same_e_steps, ray_workers,
                      run_on_ray, scored_and_trained)


GRID = CONFIGS / "corner_grid.yaml"


def test_work_items_cover_every_pair_once_and_never_mix_policies(ray_local):
    cfg = C.load(GRID, ["runtime.evaluators=2"])
    workers = ray_workers(cfg, 4)
    try:
        pairs = [(p, t) for p in range(4) for t in range(12)]
        items = workers.work_items(pairs)
        assert sorted((p, t) for p, tasks in items for t in tasks) == pairs
        assert items == [(p, list(range(12))) for p in range(4)]     # 3 batches of 5, 5, 2 per policy, bundled
        diag = workers.work_items([(t, t) for t in range(4)])
        assert diag == [(0, [0]), (1, [1]), (2, [2]), (3, [3])]
    finally:
        workers.close()


def test_cpu_plan_shares_the_cluster_and_refuses_what_does_not_fit(ray_local):
    from emcluster_dist.runtime.cluster import ClusterError
    from emcluster_dist.runtime.placement import plan_cpus

    assert plan_cpus(RuntimeConfig(evaluators=2), 4) == (0.3333,) * 3      # 2/6 rounded down to Ray's 1e-4
    assert plan_cpus(RuntimeConfig(evaluators=1), 1) == (1.0, 1.0, 1.0)
    assert plan_cpus(RuntimeConfig(evaluators=1, learner_cpus=0.5, evaluator_cpus=1.0), 2) == (0.5, 1.0, 0.6666)
    # 2 learners + 2 replay actors + 1 evaluator + 4 collectors share 2 CPUs
    assert plan_cpus(RuntimeConfig(evaluators=1), 2, 2, 4) == (0.2222,) * 3
    with pytest.raises(ClusterError, match="need 9 CPUs; the cluster has 2"):
        plan_cpus(RuntimeConfig(evaluators=1, learner_cpus=2.0, evaluator_cpus=1.0), 4)
    with pytest.raises(ClusterError, match=r"\+ 4 collectors x 0.5 CPU need 4.5 CPUs; the cluster has 2"):
        plan_cpus(RuntimeConfig(evaluators=1, learner_cpus=0.5, evaluator_cpus=0.5, collector_cpus=0.5), 2, 2, 4)


def test_replay_actor_client_chunks_adds_and_prefetches_reproducibly(ray_local):
    import ray

    from emcluster_dist.replay import ReplayServer
    from emcluster_dist.runtime.replay_client import RemoteReplay
    from emcluster_dist.types import Transition

    def row(i):
        return Transition(np.full(3, i, np.float32), np.full(1, i, np.float32), float(i),
                          np.full(3, i + 1, np.float32), False, False, i % 7)

    draws = []
    for _ in range(2):
        server = ray.remote(ReplayServer).remote(100, (3,), (1,))
        client = RemoteReplay(server, ReplayServer, chunk=8, prefetch=4)
        for i in range(20):
            client.add(row(i))
        assert ray.get(server.size.remote()) == 16          # two chunks of 8 sent, 4 pending
        rng = np.random.default_rng(0)
        batches = [client.sample(5, rng) for _ in range(6)]
        assert ray.get(server.size.remote()) == 20          # a sample request sends what is pending first
        assert all(len(b) == 5 and b.reward.max() < 20 for b in batches)
        assert all((b.task == b.reward.astype(int) % 7).all() for b in batches)
        draws.append(np.concatenate([b.reward for b in batches]))
        ray.kill(server)
    np.testing.assert_array_equal(draws[0], draws[1])


@pytest.mark.slow
def test_td3_on_ray_with_replay_actors_is_reproducible(ray_local):
    # one policy on both pendulums: its learner and replay actor (and one evaluator) are what is shown
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.iterations=2", "em.n_policies=1"])
    names = make_task_set(cfg.tasks).names
    runs = []
    for _ in range(2):
        workers = ray_workers(cfg, 1)
        assert len(workers.replays) == 1
        try:
            obs = RecordingObserver()
            Driver(cfg, names, workers, obs).run()
            runs.append(obs)
        finally:
            workers.close()
    for a, b in zip(runs[0].e_steps, runs[1].e_steps, strict=True):
        np.testing.assert_array_equal(a[2], b[2])
    assert all(r.metrics["updates"] > 0 for _, results in runs[0].m_steps[1:] for r in results)


def test_more_gpus_than_the_cluster_has_are_refused(ray_local):
    from emcluster_dist.runtime.cluster import ClusterError
    from emcluster_dist.runtime.placement import check_gpus

    with pytest.raises(ClusterError, match=r"runtime.learner_gpus: 4 learners x 0.5 GPU need 2 GPUs; the cluster has 0"):
        check_gpus(RuntimeConfig(learner_gpus=0.5), 4)
    check_gpus(RuntimeConfig(), 4)


def test_a_frame_replay_actor_takes_chunks_of_frames_and_serves_stacked_batches(ray_local):
    import ray

    from emcluster_dist.frame_replay import FrameReplay, FrameReplayServer
    from emcluster_dist.runtime.replay_client import RemoteReplay
    from emcluster_dist.types import Transition

    server = ray.remote(FrameReplayServer).remote(100, (2, 2), 3, 2, 2, 0.5, 1.0)
    client = RemoteReplay(server, FrameReplayServer, chunk=4, prefetch=3)
    local = FrameReplay(100, (2, 2), 3, 2, 2, 0.5, 1.0)
    rng = np.random.default_rng(0)
    try:
        stack = np.zeros((3, 2, 2), np.uint8)
        for t in range(10):
            nxt = np.concatenate([stack[1:], np.full((1, 2, 2), t + 1, np.uint8)])
            args = (stack, 0, 5.0, nxt, False, t == 9, 1)
            client.add(Transition(*args))
            local.add(*args)
            stack = nxt
        assert ray.get(server.size.remote()) == 8                     # two chunks of 4 sent, 2 pending
        fallback = client.sample(4, rng, task=0)                      # sends the pending steps first; game 0
        assert (fallback.task == 1).all()                             # has no ring: the fullest one serves
        batch = client.sample(4, rng, task=1)                         # another game: fetched anew
        assert ray.get(server.sizes.remote()) == [0, 11] == [0, len(local.rings[1])]
        assert batch.obs.shape == (4, 3, 2, 2) and (batch.task == 1).all()
        assert (batch.reward <= 1.0 + 0.5 * 1.0).all()               # rewards of 5 clipped to 1 when sampled
        client.drain()
        assert not client._ready and client._in_flight is None
    finally:
        ray.kill(server)


def test_prometheus_metrics_take_the_driver_reports_and_count_failures_by_actor(ray_local):
    from emcluster_dist.runtime import metrics as M
    from emcluster_dist.runtime.faults import FailureBudget, TooManyFailures
    from emcluster_dist.types import EvalCost, TrainResult

    sink = M.RayMetrics("grid-0a1b2c", ("a", "b"), config="grid", iterations=3)
    sink.e_step(0, None, np.array([[1.0, -np.inf], [0.5, 2.0]]), np.array([0, 1]), 0.5, EvalCost(30, 120))
    sink.m_step(0, None, [TrainResult(0, 100, 2, 1.0, 0.5, {"updates": 10.0, "replay_size": 100.0}),
                          TrainResult(1, 50, 1, 1.0, 0.0, {})], 0.6)
    assert sink._steps == {0: 100, 1: 50}
    budget = FailureBudget(1, stream=__import__("io").StringIO())
    seen = []
    budget.listener = lambda actor, recovered: (seen.append((actor, recovered)), sink.failure(actor, recovered))
    budget.spend("evaluator 1 died", "evaluator")
    with pytest.raises(TooManyFailures):
        budget.spend("the learner of policy 0 died", "learner")
    assert seen == [("evaluator", True), ("learner", False)]
    with pytest.raises(ValueError, match="not a valid Prometheus metric name"):
        M._checked("emcluster-env-steps")


def test_auto_n_on_ray_trains_only_live_policies_and_equals_the_in_process_run(ray_local):
    over = ["em.n_policies=auto", "em.max_policies=5", "em.retire_warmup=1", "em.retire_after=1", "em.iterations=5"]
    cfg = C.load(GRID, over)
    names = make_task_set(cfg.tasks).names
    inline = RecordingObserver()
    Driver(cfg, names, InlineWorkers(cfg, 5), inline).run()
    summary, on_ray = run_on_ray(cfg, 5)
    assert_same_e_steps(inline, on_ray)
    trained = [sorted(r.policy for r in results) for _, results in on_ray.m_steps]
    assert trained == [sorted(r.policy for r in results) for _, results in inline.m_steps]
    # the final E-step scores the live policies: the last M-step's, and one back from a failed
    # merge trial (scored again, trained from its next E-step)
    scored = scored_and_trained(on_ray)[0][-1]
    assert len(trained[-1]) < 5 and set(trained[-1]) <= scored and summary["live_policies"] == len(scored)


def test_a_racing_e_step_on_ray_equals_the_in_process_run(ray_local):
    """Each round's pairs go to the evaluator pool with the round (its EvalRequest); the scores, the steps spent
    and the assignments do not depend on which evaluator plays which round."""
    cfg = C.load(GRID, ["em.iterations=12", "em.e_step=racing", "em.eval_episodes=10"])
    names = make_task_set(cfg.tasks).names
    inline = RecordingObserver()
    Driver(cfg, names, InlineWorkers(cfg, 4), inline).run()
    summary, on_ray = run_on_ray(cfg, 4)
    assert_same_e_steps(inline, on_ray)
    assert on_ray.costs == inline.costs and on_ray.costs[-1].saved > 0
    assert summary["eval_steps"] == sum(c.spent for c in inline.costs)


def test_the_join_probe_takes_a_real_gcs_for_ray(ray_local):
    """runtime.address's probe (runtime/cluster._reachable: HTTP/2's preface, answered by a SETTINGS
    frame) passes Ray's own GCS, token authentication on; what is not Ray: tests/unit/test_cli.py."""
    import ray

    from emcluster_dist.runtime.cluster import _reachable

    assert _reachable(ray.get_runtime_context().gcs_address) is None
