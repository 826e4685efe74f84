"""Failures on real Ray beyond the gate's cases (tests/ray/test_faults_ray.py): a replay actor
that fails its size call or dies writing an M-step's rows to disk (the M-step redone), one known
lost, one lost without persistence, a learner
that died between M-steps or hangs outside the M-step's watch, an evaluator dying in a racing round,
an item's timeout counted from its start, skipped non-finite losses, a resume whose replay segments
are gone, and a resume with a persisted frame replay fed by a collector (IQN on MinAtar) equal to the
uninterrupted run (TD3's ring: the kill -9 variants, tests/full/test_resume_variants.py)."""

import re
import time

import numpy as np
import pytest

from emcluster_dist import config as C

from conftest import CONFIGS, PENDULUM, deadline_s, dying, ray_workers, run_on_ray
from replay_faults import (FAILING_REPLAY, check_failing_replay, check_persisted_resume, rows, the_second_m_step,
                           train_pendulum, warnings_in)


GRID = CONFIGS / "corner_grid.yaml"


@pytest.mark.slow
@pytest.mark.parametrize("case", [c for c in FAILING_REPLAY if c != "hung in sample"])
def test_a_failing_replay_actor_is_detected_replaced_from_disk_and_the_m_step_redone(undisturbed, tmp_path,
                                                                                    monkeypatch, case):
    check_failing_replay(undisturbed, tmp_path, monkeypatch, case)


@pytest.mark.slow
def test_a_learner_that_died_between_m_steps_is_restarted_by_the_next_one_with_the_same_result(ray_local):
    import ray

    cfg = C.load(GRID, ["runtime.evaluators=1"])
    assignment = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3])
    results = []
    for kill in (False, True):
        workers = ray_workers(cfg, 4)
        try:
            workers.train(0, assignment)
            if kill:
                ray.kill(workers.learners[1], no_restart=True)
            results.append([(r.env_steps, r.mean_episode_return) for r in workers.train(1, assignment)])
            events = list(workers.budget.events)
        finally:
            workers.close()
    assert results[0] == results[1]
    assert len(events) == 1 and "the learner of policy 1 died during the M-step of iteration 1" in events[0]


def test_a_replay_known_lost_is_replaced_empty_without_being_asked_again(ray_local, monkeypatch, tmp_path, capfd):
    import ray

    from conftest import hangs_once
    from emcluster_dist.replay import ReplayServer
    from emcluster_dist.runtime import ray_workers as rw

    # the replay not on disk (replay.persist off): a lost one starts empty
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "faults.m_step_stall_s=30", "replay.persist=false"])
    hung = hangs_once(ReplayServer, "size", lambda self, calls, args: True, tmp_path / "hung")
    monkeypatch.setattr(rw, "ReplayActor", ray.remote(hung))
    workers = ray_workers(cfg, 2)
    try:
        state, old = workers.get_states()[0], workers.replays[0]
        old.size.remote()                                   # replay 0 is now stuck in it
        deadline = time.time() + deadline_s(60)
        while not (tmp_path / "hung").exists() and time.time() < deadline:
            time.sleep(0.1)
        asked = []
        monkeypatch.setattr(rw.RayWorkers, "_replay_answers", lambda self, replay: asked.append(replay) or True)
        # known lost (it failed its size after the M-step): replaced without the probe's wait of up to 30 s
        workers._restart_policy(0, state, None, replay_lost=True)
        assert asked == [] and workers.replays[0] is not old
        assert ray.get(workers.replays[0].size.remote(), timeout=30) == 0
        # not known lost (a learner failed): the replay is asked, and kept where it answers
        kept = workers.replays[1]
        workers._restart_policy(1, workers.get_states()[1], None)
        assert asked == [kept] and workers.replays[1] is kept
        assert warnings_in(capfd.readouterr().err) == [
            "warning: the replay of policy 0 was lost and starts empty (replay.persist keeps it on disk)"]
    finally:
        workers.close()


@pytest.mark.slow
def test_a_replay_actor_lost_mid_m_step_without_persist_is_replaced_empty_with_a_warning(ray_local, tmp_path,
                                                                                       monkeypatch, capfd):
    from emcluster_dist.replay import ReplayServer

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.steps_per_m_step=600", "replay.persist=false"])
    dying(monkeypatch, "ReplayActor", ReplayServer, "add", the_second_m_step(), tmp_path / "died")
    got, _, sizes, events = train_pendulum(cfg, tmp_path)
    assert (tmp_path / "died").exists() and len(events) == 1
    lost = int(re.search(r"the learner of policy (\d) failed", events[0])[1])
    # the new, empty buffer holds the redone M-step's rows only; the other buffer both M-steps'
    assert sizes[lost] == [got[lost].env_steps] and sizes[1 - lost] == [1200]
    lines = warnings_in(capfd.readouterr().err)
    assert len(lines) == 2, lines
    assert lines[0].startswith(f"warning: the learner of policy {lost} failed during the M-step of iteration 1")
    assert lines[1] == (f"warning: the replay of policy {lost} was lost and starts empty (replay.persist keeps it "
                        "on disk)")


@pytest.mark.slow
def test_skip_mode_drops_non_finite_losses_and_counts_them(ray_local):
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "algorithm.lr=1e38", "em.n_policies=1",
                                             "faults.on_nonfinite=skip", "em.iterations=1"])
    obs = run_on_ray(cfg, 1)[1]
    metrics = obs.m_steps[0][1][0].metrics
    assert metrics["nonfinite_skipped"] > 0 and metrics["nonfinite_loss"] == 1.0


@pytest.mark.slow
def test_resume_with_a_persisted_frame_replay_fed_by_a_collector_reproduces_an_uninterrupted_run(ray_local, tmp_path):
    check_persisted_resume(tmp_path, "iqn")


def test_a_learner_hung_outside_the_m_steps_watch_stops_the_run_with_one_line_within_the_deadline(
        ray_local, monkeypatch, tmp_path):
    import ray

    from conftest import hangs_once
    from emcluster_dist.runtime import ray_workers as rw

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "faults.m_step_stall_s=3"])
    # alive, but stuck loading the checkpoint's state (a resume): no M-step to redo, so the run stops
    hung = hangs_once(rw.WatchedLearner, "set_state", lambda self, calls, args: True, tmp_path / "hung")
    monkeypatch.setattr(rw, "LearnerActor", ray.remote(concurrency_groups={"watch": 1})(hung))
    workers = ray_workers(cfg, 2)
    try:
        states = workers.get_states()
        start = time.time()
        with pytest.raises(rw.ActorHung, match=r"^a learner's set_state did not answer in 3 s "
                                               r"\(faults.m_step_stall_s\): hung; continue with --resume"):
            workers.set_states(states)
        assert (tmp_path / "hung").exists() and time.time() - start < deadline_s(60)
    finally:
        workers.close()


def test_a_resume_whose_replay_segments_are_gone_stops_with_one_line(ray_local, tmp_path):
    import shutil

    from emcluster_dist.runtime.ray_workers import ReplayLost

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.n_policies=1", "replay.persist=true",
                                             "replay.segment_rows=64"])
    workers = ray_workers(cfg, 1, run_dir=tmp_path)
    try:
        workers.train(0, np.array([0, 0]))
        states = workers.get_states()                   # as a checkpoint holds them: with their replay rows
    finally:
        workers.close()
    assert states[0].counters["replay_rows"] > 0
    shutil.rmtree(tmp_path / "replay")
    workers = ray_workers(cfg, 1, run_dir=tmp_path)    # the resume
    try:
        with pytest.raises(ReplayLost, match=r"replay.persist: the replay of policy 0 cannot be restored to the "
                                             r"\d+ rows its checkpoint names \(.*\): its segments under the run "
                                             r"directory's replay/ are missing or damaged") as e:
            workers.set_states(states)
        assert "\n" not in str(e.value)
    finally:
        workers.close()


def test_a_racing_round_an_evaluator_dies_in_is_rerun_to_the_same_scores(ray_local, tmp_path, monkeypatch):
    from emcluster_dist.evaluator import Evaluator
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.types import EvalRequest

    cfg = C.load(GRID, ["runtime.evaluators=2", "em.e_step=racing", "em.eval_episodes=10"])
    pairs = [(p, t) for p in range(4) for t in range(12)]
    rnd = EvalRequest(2, None, {pair: 6 for pair in pairs}, "eval_race", (3,))        # the fourth round: episodes 6 and 7
    expected = InlineWorkers(cfg, 4).evaluate(0, pairs, rnd)
    dying(monkeypatch, "EvaluatorActor", Evaluator, "evaluate", lambda self, calls, args: calls == 2,
          tmp_path / "died")
    workers = ray_workers(cfg, 4)
    try:
        again = workers.evaluate(0, pairs, rnd)
        assert (tmp_path / "died").exists() and workers.pool.failures == 1
        assert [(*row, r.episode_returns) for row, r in zip(rows(again), again)] == \
               [(*row, r.episode_returns) for row, r in zip(rows(expected), expected)]
        assert all(r.episodes == 2 for r in again)
    finally:
        workers.close()


def test_an_items_timeout_counts_from_when_it_starts_running_not_from_its_submission(ray_local):
    import ray

    from emcluster_dist.runtime.pool import ActorPool

    @ray.remote(num_cpus=0)
    class Steady:
        def work(self, x):
            time.sleep(1.5)
            return x * 2

    # two items in flight on one actor: the second waits 1.5 s for the first, then runs 1.5 s; 3 s
    # from its submission, more than the 2.5 s timeout, yet neither item ran longer than 1.5 s
    actor = Steady.remote()
    ray.get(actor.__ray_ready__.remote())            # started (RayWorkers waits for its evaluators too)
    pool = ActorPool([actor], max_in_flight=2, make_actor=Steady.remote, timeout_s=2.5, name="steady")
    assert pool.map(lambda actor, x: actor.work.remote(x), [1, 2, 3, 4]) == [2, 4, 6, 8]
    assert pool.failures == 0 and pool.budget.events == []
