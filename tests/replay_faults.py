"""Helpers of the replay-failure tests on Ray (tests/ray/test_faults_ray.py, the gate's cases, and
tests/full/test_faults_variants.py, the rest): two M-steps of TD3 on the pendulum with persisted
replays, what each disturbed run must equal, and the ways a replay actor fails."""

from __future__ import annotations

import re
import time

import numpy as np

from emcluster_dist import config as C
from emcluster_dist.tasks import make_task_set

from conftest import CONFIGS, PENDULUM, deadline_s, ray_workers



def rows(results):
    return [(r.policy, r.task, r.mean_return, r.steps) for r in results]


def warnings_in(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("warning: ")]


def train_pendulum(cfg, tmp_path):
    """Two M-steps of TD3 on the two pendulums of PENDULUM (with two policies one each, with one both);
    (results of the second, states, replay sizes, failures)."""
    import ray

    n = cfg.em.n_policies
    workers = ray_workers(cfg, n, run_dir=tmp_path if cfg.replay.persist else None)
    try:
        assignment = np.arange(2) % n
        workers.train(0, assignment)
        results = workers.train(1, assignment)
        states = workers.get_states()
        sizes = ray.get([r.sizes.remote() for r in workers.replays])
        return results, states, sizes, list(workers.budget.events)
    finally:
        workers.close()


def the_second_m_step():
    """When a replay actor's add is 100 rows into the second M-step (600 rows per M-step). A closure,
    so that Ray ships it by value (a test module is not importable on its workers)."""
    return lambda self, calls, args: self.rows >= 700


# two M-steps of 600 steps of TD3 with persisted replays, a 4 s stall deadline (the deadline changes no result)
# one policy (a learner, its replay actor and an evaluator: as few actor starts as a replay failure needs)
TWO_M_STEPS = [*PENDULUM, "em.n_policies=1", "replay.persist=true", "replay.segment_rows=64",
               "em.steps_per_m_step=600", "faults.m_step_stall_s=4"]


def the_first_m_steps_write():
    """The write to disk of what the first M-step added, asked as it ends (the first persist call is the
    one before it, of the empty replay)."""
    return lambda self, calls, args: calls == 2


def the_second_size():
    """The driver's size call after the second M-step (it asks one after each)."""
    return lambda self, calls, args: calls == 2


# how a replay actor fails in the second M-step -> (its method, when, how, what the one failure says)
FAILING_REPLAY = {
    # hung (alive, stuck) in a learner's batch request: the M-step's watch sees the learner make no progress
    "hung in sample": ("sample", the_second_m_step, "hangs",
                       r"the learner of policy \d made no progress for 4 s during the M-step of iteration 1 "
                       r"\(faults.m_step_stall_s\): hung"),
    # hung in the size the driver asks once the learner is done: the watch has ended, the size has its own deadline
    "hung in size": ("size", the_second_size, "hangs",
                     r"the replay actor of policy \d did not answer its size in 4 s after the M-step of "
                     r"iteration 1 \(faults.m_step_stall_s\): hung"),
    "dead in size": ("size", the_second_size, "dies",
                     r"the replay actor of policy \d died after the M-step of iteration 1 \("),
    # dead in the write to disk of what the first M-step added (asked as it ends): the rows are lost, so
    # that M-step is redone on new actors before the second one starts
    "dead in persist": ("persist", the_first_m_steps_write, "dies",
                        r"the replay actor of policy \d died between M-steps \(.*\), the last M-step's rows not "
                        r"yet on disk: that M-step redone"),
}



def check_failing_replay(undisturbed, tmp_path, monkeypatch, case: str) -> None:
    """A replay actor failing as FAILING_REPLAY[case] says in the second M-step of TWO_M_STEPS is detected
    (one failure, its line), replaced from its segments on disk, and the M-step redone: the run ends as
    `undisturbed` (the same two M-steps, nothing failing) did."""
    import ray

    from conftest import dies_once, hangs_once
    from emcluster_dist.replay import ReplayServer
    from emcluster_dist.runtime import ray_workers as rw

    cfg = C.load(CONFIGS / "pendulum.yaml", TWO_M_STEPS)
    want, want_states, want_sizes, _ = undisturbed
    method, when, how, failure = FAILING_REPLAY[case]
    # before, a hang in sample made the M-step wait forever, one in size stopped the run (ActorHung), and a
    # death in size let Ray's error out of train
    failing = {"hangs": hangs_once, "dies": dies_once}[how](ReplayServer, method, when(), tmp_path / "failed")
    monkeypatch.setattr(rw, "ReplayActor", ray.remote(failing))
    restarts, restart = [], rw.RayWorkers._restart_policy
    monkeypatch.setattr(rw.RayWorkers, "_restart_policy",
                        lambda self, *args: restarts.append(args[3:]) or restart(self, *args))
    start = time.time()
    got, states, sizes, events = train_pendulum(cfg, tmp_path / "b")
    # a replay that failed its size or its write is handed over as lost (not asked again); one hung in
    # sample is not known
    assert restarts == [(method in ("size", "persist"),)]
    # well short of the hour a hung call sleeps (the two M-steps and a redo take 30 to 60 s on 2 cores)
    assert (tmp_path / "failed").exists() and time.time() - start < deadline_s(200)
    assert len(events) == 1, events
    assert re.search(failure, events[0]), events[0]
    assert [(r.env_steps, r.mean_episode_return, r.metrics["replay_size"]) for r in got] == \
           [(r.env_steps, r.mean_episode_return, r.metrics["replay_size"]) for r in want]
    assert sizes == want_sizes
    for a, b in zip(states, want_states):
        np.testing.assert_array_equal(a.arrays["actor/layers.0.weight"], b.arrays["actor/layers.0.weight"])


# IQN's frame replay (MinAtar, two games) fed by a collector in fixed order, so that its log holds steps
# of two streams (the learner's and the collector's) and each writer's stream reset (TD3's ring: the kill -9 variant td3-defaults in tests/full/test_resume_variants.py, on the shipped defaults)
PERSISTED = {"iqn": ("minatar_smoke.yaml", ["tasks.games=[breakout,freeway]", "em.steps_per_m_step=200",
                                            "em.eval_steps=40", "algorithm.min_replay=100",
                                            "algorithm.buffer_capacity=2000", "runtime.collector_sync_steps=100",
                                            "runtime.collector_order=fixed"])}


def check_persisted_resume(tmp_path, kind: str) -> None:
    """A run of PERSISTED[kind] with replay.persist, cut after its second checkpoint with an M-step played
    past it (the crash) and resumed, ends as the same run uninterrupted: returns, assignments, env steps
    and the replay's rows (tests/full/test_faults_variants.py)."""
    import io

    from emcluster_dist.runner import train

    config, base = PERSISTED[kind]
    overrides = [*base, "em.n_policies=1", "replay.persist=true", "replay.segment_rows=100", "em.iterations=3"]
    cfg = C.load(CONFIGS / config, overrides)
    short = C.load(CONFIGS / config, [*overrides[:-1], "em.iterations=2"])
    ts = make_task_set(cfg.tasks)
    quiet = io.StringIO()

    def run(c, name, resume=False):
        workers = ray_workers(c, 1, run_dir=tmp_path / name)
        try:
            return train(c, ts, tmp_path / name, resume, quiet, workers=workers)
        finally:
            workers.close()

    whole = run(cfg, "whole")
    run(short, "cut")
    from emcluster_dist.observe.checkpoints import CheckpointStore

    workers = ray_workers(short, 1, run_dir=tmp_path / "cut")        # the crash: an M-step past the checkpoint
    try:
        workers.set_states(CheckpointStore(tmp_path / "cut" / "checkpoints").latest().states)
        workers.train(2, np.array([0, 0]))
        workers.get_states()                                          # its rows reach the disk
    finally:
        workers.close()
    resumed = run(cfg, "cut", resume=True)
    assert resumed["returns"] == whole["returns"] and resumed["assignment"] == whole["assignment"]
    assert resumed["env_steps"] == whole["env_steps"]
    a = CheckpointStore(tmp_path / "whole" / "checkpoints").latest()
    b = CheckpointStore(tmp_path / "cut" / "checkpoints").latest()
    for x, y in zip(a.loop.returns, b.loop.returns, strict=True):
        np.testing.assert_array_equal(x, y)
    assert [s.counters["replay_rows"] for s in a.states] == [s.counters["replay_rows"] for s in b.states]
