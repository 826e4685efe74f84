"""Collector actors on real ALE games: every Atari episode stored whole in the frame replay actor."""

import numpy as np
import pytest

from emcluster_dist import config as C


pytest.importorskip("ale_py")


@pytest.mark.ray
@pytest.mark.slow
def test_collectors_on_ray_store_every_atari_episode_whole_in_the_frame_replay(ray_local):
    import ray

    from conftest import ray_workers

    from conftest import CONFIGS

    cfg = C.load(CONFIGS / "atari_smoke.yaml", ["runtime.collectors=2", "runtime.collector_sync_steps=40",
                                                "tasks.max_episode_steps=60", "algorithm.min_replay=100",
                                                "em.steps_per_m_step=200", "em.n_policies=1"])
    workers = ray_workers(cfg, 1)
    try:
        (result,) = workers.train(0, np.array([0, 0]))
        replay = workers.replays[0]
        sizes, held = ray.get([replay.sizes.remote(), replay.held_steps.remote()])
    finally:
        workers.close()
    # two writers, each episode written as one run: a frame per step plus a last frame per episode
    assert held == 0 and sum(sizes) == result.env_steps + result.episodes and min(sizes) > 0
    assert result.metrics["updates"] == (result.env_steps - 100) // 4 and "quantile_loss" in result.metrics
