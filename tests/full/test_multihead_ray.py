"""The multi-head TD3 baseline on Ray: one policy's replay actor holds a ring per task, each filled
(the multi-head runs in-process: tests/unit/test_multitask_td3.py)."""

from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.tasks import make_task_set

from conftest import CONFIGS, PENDULUM, RecordingObserver, ray_workers


def test_multihead_on_ray_fills_one_ring_per_task_in_its_replay_actor(ray_local):
    import ray

    cfg = C.load(CONFIGS / "pendulum.yaml", ["algorithm.kind=multihead_td3", *PENDULUM, "em.strategy=single",
                                             "tasks.train_max_steps=50", "em.iterations=1", "algorithm.batch_size=16"])
    names = make_task_set(cfg.tasks).names
    workers = ray_workers(cfg, 1)
    try:
        obs = RecordingObserver()
        summary = Driver(cfg, names, workers, obs).run()
        sizes = ray.get(workers.replays[0].sizes.remote())
    finally:
        workers.close()
    assert len(sizes) == 2 and min(sizes) > 0 and sum(sizes) == summary["env_steps"]
    assert obs.m_steps[0][1][0].metrics["updates"] > 0
