"""Failures during a run, on real Ray (the gate's cases; tests/full/test_faults_variants.py has the
rest): evaluators that die or hang, a learner and a replay actor that die inside their calls
(conftest.dies_once: the actor's process exits at a set point of its own work, so the failure lands
mid-call on any host speed), a replay actor hung in a batch request, non-finite data, a full disk,
the failure budget and what it prints. A node that leaves: tests/system/test_node_loss.py."""

import re
import threading
import time

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import NonFinite

from conftest import CONFIGS, PENDULUM, RecordingObserver, deadline_s, dying, ray_workers
from replay_faults import (TWO_M_STEPS, check_failing_replay, rows, the_second_m_step,
                           train_pendulum, warnings_in)


GRID = CONFIGS / "corner_grid.yaml"


@pytest.mark.slow
def test_an_evaluator_that_dies_mid_e_step_is_replaced_and_its_pairs_rescheduled(ray_local, tmp_path, monkeypatch,
                                                                                capfd):
    from emcluster_dist.evaluator import Evaluator
    from emcluster_dist.runtime.inline import InlineWorkers

    cfg = C.load(GRID, ["runtime.evaluators=2"])
    pairs = [(p, t) for p in range(4) for t in range(12)]
    expected = InlineWorkers(cfg, 4).evaluate(0, pairs)
    # the first evaluator to start its second work item dies inside it
    dying(monkeypatch, "EvaluatorActor", Evaluator, "evaluate", lambda self, calls, args: calls == 2,
          tmp_path / "died")
    workers = ray_workers(cfg, 4)
    try:
        again = workers.evaluate(0, pairs)
        assert (tmp_path / "died").exists()
        assert rows(again) == rows(expected)
        assert workers.pool.failures == 1
        assert len(workers.budget.events) == 1 and re.search(r"evaluator \d died", workers.budget.events[0])
    finally:
        workers.close()
    (line,) = warnings_in(capfd.readouterr().err)          # one warning line per recovery
    assert re.match(r"warning: evaluator \d died .*; recovering \(failure 1 of 3 survivable\)$", line), line


def test_a_pool_whose_owner_closed_it_replaces_no_actor_but_still_counts_the_death(ray_local):
    """An interrupted sweep closes its runs' workers while an E-step waits on them: the pool stops at
    once with PoolClosed, instead of starting a replacement and waiting for it (about 30 s, past the
    sweep's deadline for its threads). The death is counted all the same: it may be another's kill
    landing then (the chaos soak counts every one)."""
    import ray

    from emcluster_dist.runtime.pool import ActorPool, PoolClosed

    @ray.remote(num_cpus=0)
    class Slow:
        def work(self, x):
            time.sleep(30)
            return x

    made, closed = [], []
    actor = Slow.remote()
    ray.get(actor.__ray_ready__.remote())
    pool = ActorPool([actor], make_actor=lambda: made.append(1) or Slow.remote(), name="slow",
                     closed=lambda: bool(closed))
    threading.Timer(1.0, lambda: (closed.append(1), ray.kill(actor, no_restart=True))).start()
    start = time.monotonic()
    with pytest.raises(PoolClosed, match="the slows were closed while slow 0 had work"):
        pool.map(lambda a, x: a.work.remote(x), [1, 2])
    assert time.monotonic() - start < deadline_s(10) and made == [] and pool.failures == 1 and len(pool.budget.events) == 1


@pytest.mark.slow
def test_a_hung_evaluator_times_out_is_replaced_and_the_result_is_unchanged(ray_local):
    import ray

    @ray.remote(num_cpus=0)
    class Hanging:
        def evaluate(self, *args):
            time.sleep(3600)

    workers = ray_workers(C.load(GRID, ["runtime.evaluators=2", "faults.eval_timeout_s=2"]), 4)
    try:
        pairs = [(p, t) for p in range(4) for t in range(12)]
        expected = workers.evaluate(0, pairs)
        ray.kill(workers.pool.actors[1], no_restart=True)          # its CPU share goes to the hanging one
        workers.pool.actors[1] = Hanging.remote()
        start = time.time()
        again = workers.evaluate(0, pairs)
        assert rows(again) == rows(expected) and time.time() - start < deadline_s(30)
        assert workers.pool.failures == 1 and "evaluator 1 hung (no result in 2 s" in workers.budget.events[0]
    finally:
        workers.close()


def test_past_the_failure_budget_the_run_stops_with_one_line(ray_local):
    import ray

    from emcluster_dist.runtime.faults import TooManyFailures

    workers = ray_workers(C.load(GRID, ["runtime.evaluators=2", "faults.max_failures=1"]), 4)
    try:
        pairs = [(p, t) for p in range(4) for t in range(12)]
        for actor in list(workers.pool.actors):
            ray.kill(actor, no_restart=True)
        with pytest.raises(TooManyFailures, match="failure 2, more than faults.max_failures=1") as e:
            workers.evaluate(0, pairs)
        assert "\n" not in str(e.value) and "last checkpoint intact" in str(e.value)
    finally:
        workers.close()


@pytest.mark.slow
def test_a_learner_that_dies_mid_m_step_is_restarted_and_its_m_step_redone_exactly(ray_local, tmp_path,
                                                                                    monkeypatch, capfd):
    from emcluster_dist.learner import Learner

    cfg = C.load(GRID, ["runtime.evaluators=1"])
    assignment = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3])
    reference = ray_workers(cfg, 4)
    try:
        want = [(r.env_steps, r.mean_episode_return) for r in reference.train(0, assignment)]
        want_states = reference.get_states()
    finally:
        reference.close()
    # policy 2's learner dies at its 300th step of the M-step (of 500)
    dying(monkeypatch, "LearnerActor", Learner, "_online_step",
          lambda self, calls, args: self.policy == 2 and calls == 300, tmp_path / "died")
    workers = ray_workers(cfg, 4)
    try:
        got = [(r.env_steps, r.mean_episode_return) for r in workers.train(0, assignment)]
        assert (tmp_path / "died").exists()
        assert got == want
        for a, b in zip(workers.get_states(), want_states):
            np.testing.assert_array_equal(a.arrays["q"], b.arrays["q"])
        assert len(workers.budget.events) == 1
        assert "the learner of policy 2 died during the M-step of iteration 0" in workers.budget.events[0]
    finally:
        workers.close()
    (line,) = warnings_in(capfd.readouterr().err)
    assert line.startswith("warning: the learner of policy 2 died during the M-step of iteration 0")


@pytest.mark.slow
def test_a_replay_actor_that_dies_mid_m_step_is_restored_from_disk_and_the_m_step_redone(undisturbed, tmp_path,
                                                                                        monkeypatch):
    from emcluster_dist.replay import ReplayServer

    cfg = C.load(CONFIGS / "pendulum.yaml", [*TWO_M_STEPS, "faults.m_step_stall_s=600"])
    want, want_states, want_sizes, _ = undisturbed
    dying(monkeypatch, "ReplayActor", ReplayServer, "add", the_second_m_step(), tmp_path / "died")
    got, states, sizes, events = train_pendulum(cfg, tmp_path / "b")
    assert (tmp_path / "died").exists()
    assert len(events) == 1 and re.search(r"the learner of policy \d failed during the M-step of iteration 1",
                                          events[0])
    assert [(r.env_steps, r.mean_episode_return) for r in got] == [(r.env_steps, r.mean_episode_return) for r in want]
    assert sizes == want_sizes
    for a, b in zip(states, want_states):
        for key in ("actor/layers.0.weight", "critic1/layers.2.bias"):
            np.testing.assert_array_equal(a.arrays[key], b.arrays[key])


# the gate's case; "hung in size" and "dead in size" are in tests/full/test_faults_variants.py
@pytest.mark.slow
def test_a_replay_actor_hung_in_sample_is_detected_replaced_from_disk_and_the_m_step_redone(undisturbed, tmp_path,
                                                                                           monkeypatch):
    check_failing_replay(undisturbed, tmp_path, monkeypatch, "hung in sample")


@pytest.mark.slow
def test_a_non_finite_loss_stops_the_run_naming_policy_and_task(ray_local):
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "algorithm.lr=1e38", "em.n_policies=1"])
    names = make_task_set(cfg.tasks).names
    workers = ray_workers(cfg, 1)
    try:
        with pytest.raises(NonFinite, match=r"policy 0, M-step of iteration 0, task \d: non-finite loss") as e:
            Driver(cfg, names, workers, RecordingObserver()).run()
        assert "\n" not in str(e.value)
    finally:
        workers.close()


@pytest.mark.slow
def test_a_full_disk_at_a_checkpoint_stops_the_run_and_keeps_the_previous_one(ray_local, tmp_path, monkeypatch):
    import emcluster_dist.observe.checkpoints as ck

    from emcluster_dist.observe.checkpoints import CheckpointError, CheckpointStore
    from emcluster_dist.observe.observer import RunObserver
    from emcluster_dist.observe.run_dir import prepare

    cfg = C.load(GRID, ["em.iterations=4", "runtime.evaluators=1"])
    names = make_task_set(cfg.tasks).names
    prepare(tmp_path, cfg, resume=False)
    real_fsync, calls = ck.os.fsync, []

    def fsync(fd):
        calls.append(fd)
        if (tmp_path / "checkpoints" / ".tmp-iter_000003").exists():
            raise OSError(28, "No space left on device")
        real_fsync(fd)

    monkeypatch.setattr(ck.os, "fsync", fsync)
    workers = ray_workers(cfg, 4)
    observer = RunObserver(cfg, tmp_path, names, 4, None)
    try:
        with pytest.raises(CheckpointError, match="could not write checkpoint iter_000003 .No space left on device.; "
                                                  "the previous checkpoint iter_000002 is intact") as e:
            Driver(cfg, names, workers, observer).run()
        assert "\n" not in str(e.value)
    finally:
        observer.close()
        workers.close()
    monkeypatch.undo()
    latest = CheckpointStore(tmp_path / "checkpoints").latest()
    assert latest.loop.iteration == 2 and not list((tmp_path / "checkpoints").glob(".tmp-*"))


