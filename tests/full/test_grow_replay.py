"""em.n_policies grow with a replay on Ray (TD3, the replay on disk as shipped): a split's child is a
copy of its parent's learner and replay actor, its segments copied into the slot's next life; a new
set of workers restores it from the checkpoint's states. A whole growing TD3 run killed and resumed:
tests/full/test_resume_variants.py."""

import numpy as np
import ray

from emcluster_dist import config as C

from conftest import CONFIGS, PENDULUM, ray_workers

GROW = [*PENDULUM, "em.n_policies=grow", "em.max_policies=2", "runtime.evaluators=1"]


def _batches(workers, policy):
    return ray.get(workers.replays[policy].sample.remote(2, 16, None, 7))


def test_a_childs_learner_and_replay_actor_are_copies_of_its_parents_and_a_resume_restores_them(ray_local, tmp_path):
    cfg = C.load(CONFIGS / "pendulum.yaml", GROW)
    assert cfg.replay.persist                           # the shipped default: the replay on disk
    workers = ray_workers(cfg, 3, run_dir=tmp_path)
    try:
        workers.train(0, np.zeros(2, np.int64), [0])
        workers.copy_policy(0, 2)
        sizes = ray.get([r.size.remote() for r in workers.replays])
        assert sizes == [300, 0, 300]
        for a, b in zip(_batches(workers, 0), _batches(workers, 2), strict=True):
            np.testing.assert_array_equal(a.obs, b.obs)
        states = workers.get_states()
        assert [s.counters.get("replay_life", 0) for s in states] == [0, 0, 1]
        assert [s.counters["replay_rows"] for s in states] == [300, 0, 300]
        assert (tmp_path / "replay" / "policy_002" / "life_000001").is_dir()
        for k, v in states[0].arrays.items():
            np.testing.assert_array_equal(v, states[2].arrays[k], err_msg=k)
        workers.train(1, np.full(2, 2), [2])            # the child adds to its own replay only
        assert ray.get([r.size.remote() for r in workers.replays]) == [300, 0, 600]
        after = workers.get_states()
        expected = _batches(workers, 2)
    finally:
        workers.close()
    again = ray_workers(cfg, 3, run_dir=tmp_path)
    try:
        again.set_states(after)                         # a resume: the child's rows from its life's segments
        assert ray.get([r.size.remote() for r in again.replays]) == [300, 0, 600]
        for a, b in zip(_batches(again, 2), expected, strict=True):
            np.testing.assert_array_equal(a.obs, b.obs)
        assert [s.counters.get("replay_life", 0) for s in again.get_states()] == [0, 0, 1]
    finally:
        again.close()
