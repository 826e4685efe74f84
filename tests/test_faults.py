"""Failures during a run, on real Ray: evaluators that die or hang, learners, replay actors and
collectors that die inside their calls (conftest.dies_once: the actor's process exits at a set
point of its own work, so the failure lands mid-call on any host speed), a node that leaves,
non-finite data, a full disk, the failure budget and what it prints."""
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import NonFinite

from conftest import CONFIGS, PENDULUM, ROOT, RecordingObserver, dying, nan_envs, ray_workers, run_on_ray

GRID = CONFIGS / "corner_grid.yaml"


def rows(results):
    return [(r.policy, r.task, r.mean_return, r.steps) for r in results]


# ---------------------------------------------------------------- evaluators


def warnings_in(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("warning: ")]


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
    assert time.monotonic() - start < 10 and made == [] and pool.failures == 1 and len(pool.budget.events) == 1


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
        assert rows(again) == rows(expected) and time.time() - start < 30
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


# ---------------------------------------------------------------- learners and replay actors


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


def train_pendulum(cfg, tmp_path):
    """Two M-steps of TD3; (results of the second, states, replay sizes, failures)."""
    import ray

    workers = ray_workers(cfg, 2, run_dir=tmp_path if cfg.replay.persist else None)
    try:
        assignment = np.array([0, 1])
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
TWO_M_STEPS = [*PENDULUM, "replay.persist=true", "replay.segment_rows=64", "em.steps_per_m_step=600",
               "faults.m_step_stall_s=4"]


@pytest.fixture(scope="module")
def undisturbed(ray_local, tmp_path_factory):
    """train_pendulum of TWO_M_STEPS with nothing failing: what every disturbed run of it must equal (run
    once per test process)."""
    return train_pendulum(C.load(CONFIGS / "pendulum.yaml", TWO_M_STEPS), tmp_path_factory.mktemp("undisturbed"))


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
}


@pytest.mark.slow
@pytest.mark.parametrize("case", list(FAILING_REPLAY))
def test_a_failing_replay_actor_is_detected_replaced_from_disk_and_the_m_step_redone(undisturbed, tmp_path,
                                                                                    monkeypatch, case):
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
    # a replay that failed its size is handed over as lost (not asked again); one hung in sample is not known
    assert restarts == [(method == "size",)]
    # well short of the hour a hung call sleeps; the two M-steps and a redo beside the chaos soak on 2
    # cores have taken 129 s
    assert (tmp_path / "failed").exists() and time.time() - start < 400
    assert len(events) == 1, events
    assert re.search(failure, events[0]), events[0]
    assert [(r.env_steps, r.mean_episode_return, r.metrics["replay_size"]) for r in got] == \
           [(r.env_steps, r.mean_episode_return, r.metrics["replay_size"]) for r in want]
    assert sizes == want_sizes
    for a, b in zip(states, want_states):
        np.testing.assert_array_equal(a.arrays["actor/layers.0.weight"], b.arrays["actor/layers.0.weight"])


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
        assert (tmp_path / "hung").exists() and time.time() - start < 60
    finally:
        workers.close()


def test_a_replay_known_lost_is_replaced_empty_without_being_asked_again(ray_local, monkeypatch, tmp_path, capfd):
    import ray

    from conftest import hangs_once
    from emcluster_dist.replay import ReplayServer
    from emcluster_dist.runtime import ray_workers as rw

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "faults.m_step_stall_s=30"])
    hung = hangs_once(ReplayServer, "size", lambda self, calls, args: True, tmp_path / "hung")
    monkeypatch.setattr(rw, "ReplayActor", ray.remote(hung))
    workers = ray_workers(cfg, 2)
    try:
        state, old = workers.get_states()[0], workers.replays[0]
        old.size.remote()                                   # replay 0 is now stuck in it
        deadline = time.time() + 60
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

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "em.steps_per_m_step=600"])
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
def test_a_persisted_replay_actor_that_dies_between_m_steps_stops_the_run_with_replay_lost(ray_local, tmp_path):
    import ray

    from emcluster_dist.runtime.ray_workers import ReplayLost

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "replay.persist=true", "replay.segment_rows=64"])
    workers = ray_workers(cfg, 2, run_dir=tmp_path)
    try:
        workers.train(0, np.array([0, 1]))
        ray.kill(workers.replays[1], no_restart=True)       # between M-steps: its rows not yet on disk are gone
        with pytest.raises(ReplayLost, match=r"the replay actor of policy 1 died between M-steps .*; continue with "
                                             r"--resume, from the last checkpoint \(intact; a run stopped before its "
                                             r"first checkpoint starts over\)") as e:
            workers.train(1, np.array([0, 1]))
        assert "\n" not in str(e.value)
    finally:
        workers.close()


@pytest.mark.slow
@pytest.mark.ray
def test_a_node_that_leaves_takes_its_actors_and_the_run_goes_on(tmp_path):
    script = tmp_path / "node_loss.py"
    script.write_text(NODE_LOSS)
    out = subprocess.run([sys.executable, str(script), str(GRID)], capture_output=True, text=True, timeout=240,
                         cwd=ROOT)
    lines = [l for l in out.stdout.splitlines() if l.startswith("RESULT")]
    assert lines, out.stdout[-3000:] + out.stderr[-3000:]
    assert lines[0] == "RESULT same True lost>0 True", out.stdout[-2000:] + out.stderr[-2000:]


NODE_LOSS = """
import sys
import numpy as np
import ray
from ray.cluster_utils import Cluster
from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.runtime.ray_workers import RayWorkers
from emcluster_dist.tasks import make_task_set
sys.path.insert(0, "tests")
from conftest import RecordingObserver

cfg = C.load(sys.argv[1], ["em.iterations=4", "runtime.evaluators=2", "faults.max_failures=10",
                           "runtime.learner_cpus=0.25", "runtime.evaluator_cpus=0.25"])
names = make_task_set(cfg.tasks).names
reference = RecordingObserver()
Driver(cfg, names, InlineWorkers(cfg, 4), reference).run()

cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
node_a = cluster.add_node(num_cpus=2)
ray.init(address=cluster.address, logging_level="ERROR")
workers = RayWorkers.start(cfg, 4)

class LoseANode(RecordingObserver):
    def m_step(self, iteration, loop, results, wall_s):
        super().m_step(iteration, loop, results, wall_s)
        if iteration == 1:
            cluster.add_node(num_cpus=2)
            cluster.remove_node(node_a)

observed = LoseANode()
Driver(cfg, names, workers, observed).run()
same = all(np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])
           for a, b in zip(reference.e_steps, observed.e_steps, strict=True))
print("RESULT same", same, "lost>0", len(workers.budget.events) > 0)
print("EVENTS", workers.budget.events)
"""


@pytest.mark.slow
@pytest.mark.ray
def test_a_learner_and_its_replay_share_a_node_and_are_replaced_together_when_it_is_lost(tmp_path):
    script = tmp_path / "colocation.py"
    script.write_text(COLOCATION)
    out = subprocess.run([sys.executable, str(script), str(CONFIGS / "pendulum.yaml")],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    lines = dict(l.split(" ", 1) for l in out.stdout.splitlines() if l.startswith("RESULT_"))
    assert "RESULT_after" in lines, out.stdout[-3000:] + out.stderr[-3000:]
    assert lines["RESULT_before"] == "together True groups True", lines
    # the node of policy 0's pair is lost: the learners on it fail their M-step (one failure each),
    # and are replaced together with their replays on the node left (empty: no replay.persist)
    after = lines["RESULT_after"]
    assert after.startswith("together True moved True failures "), out.stdout[-2000:]
    lost = int(after.split()[-1])
    assert lost in (1, 2) and out.stderr.count("was lost and starts empty") == lost, out.stderr[-2000:]


# Two policies of TD3 with replay actors on a cluster of a CPU-less head and two 2-CPU nodes; between
# two M-steps the node holding policy 0's learner and replay is removed.
COLOCATION = """
import sys
import numpy as np
import ray
from ray.cluster_utils import Cluster
from emcluster_dist import config as C
from emcluster_dist.runtime.ray_workers import RayWorkers
sys.path.insert(0, "tests")
from conftest import PENDULUM

cfg = C.load(sys.argv[1], [*PENDULUM, "faults.max_failures=4", "runtime.learner_cpus=0.4", "runtime.evaluator_cpus=0.4",
                           "runtime.start_timeout_s=60"])   # all of it fits on one node
cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
nodes = [cluster.add_node(num_cpus=2), cluster.add_node(num_cpus=2)]
ray.init(address=cluster.address, logging_level="ERROR")
workers = RayWorkers.start(cfg, 2)
plan = np.array([0, 1])
workers.train(0, plan)
where = workers.nodes()
# each actor runs in its policy's STRICT_PACK group
groups = [ray.get(a.__ray_call__.remote(lambda _: ray.util.get_current_placement_group().id.hex()))
          for a in [*workers.learners, *workers.replays]]
print("RESULT_before together", where["learner"] == where["replay"], "groups",
      groups[:2] == groups[2:] and len(set(groups)) == 2)
lost = next(n for n in nodes if n.node_id == where["learner"][0])
other = next(n for n in nodes if n is not lost)
cluster.remove_node(lost)
workers.train(1, plan)
where_after = workers.nodes()
print("RESULT_after together", where_after["learner"] == where_after["replay"], "moved",
      where_after["learner"][0] == other.node_id, "failures", len(workers.budget.events))
print("EVENTS", where, where_after, workers.budget.events)
workers.close()
"""


@pytest.mark.slow
@pytest.mark.ray
def test_past_the_failure_budget_the_cli_exits_1_with_one_line_and_keeps_its_checkpoints(tmp_path):
    """The command line as a user runs it, with an evaluator that dies in the second E-step and a
    budget of no failures."""
    script = tmp_path / "budget.py"
    script.write_text(BUDGET_CLI)
    run_dir = tmp_path / "run"
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "died"), str(run_dir)], capture_output=True,
                         text=True, timeout=240, cwd=ROOT)
    assert out.returncode == 1, out.stdout[-2000:] + out.stderr[-2000:]
    errors = [l for l in out.stderr.splitlines() if l.startswith("emcluster: error: ")]
    assert len(errors) == 1 and "Traceback" not in out.stderr, out.stderr[-3000:]
    assert re.match(r"emcluster: error: evaluator \d died .*; that is failure 1, more than faults.max_failures=0: "
                    r"the run stops with its last checkpoint intact \(continue with --resume\)$", errors[0]), errors
    assert (run_dir / "checkpoints" / "iter_000001").is_dir() and not (run_dir / "summary.json").exists()


BUDGET_CLI = """
import sys
import ray
sys.path.insert(0, "tests")
from conftest import dies_once
from emcluster_dist import cli
from emcluster_dist.evaluator import Evaluator
from emcluster_dist.runtime import ray_workers

# an evaluator dies in its first work item of the second E-step (iteration 1)
ray_workers.EvaluatorActor = ray.remote(dies_once(Evaluator, "evaluate", lambda self, calls, args: args[0] == 1,
                                                  sys.argv[1]))
sys.exit(cli.main(["train", "corner_grid", "--set", "faults.max_failures=0", "--set", "em.iterations=3",
                   "--set", "runtime.num_cpus=2", "--set", "observe.tensorboard=false", "--run-dir", sys.argv[2]]))
"""


# ---------------------------------------------------------------- non-finite data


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
def test_skip_mode_drops_non_finite_losses_and_counts_them(ray_local):
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "algorithm.lr=1e38", "em.n_policies=1",
                                             "faults.on_nonfinite=skip", "em.iterations=1"])
    obs = run_on_ray(cfg, 1)[1]
    metrics = obs.m_steps[0][1][0].metrics
    assert metrics["nonfinite_skipped"] > 0 and metrics["nonfinite_loss"] == 1.0


# ---------------------------------------------------------------- a full disk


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


# ---------------------------------------------------------------- resume with the replay on disk


# TD3's ring replay, and IQN's frame replay (MinAtar, two games) fed by a collector in fixed order, so that
# its log holds steps of two streams (the learner's and the collector's) and each writer's stream reset
PERSISTED = {"td3": ("pendulum.yaml", [*PENDULUM]),
             "iqn": ("minatar_smoke.yaml", ["tasks.games=[breakout,freeway]", "em.steps_per_m_step=300",
                                            "em.eval_steps=60", "algorithm.min_replay=100",
                                            "algorithm.buffer_capacity=2000", "runtime.collector_sync_steps=100",
                                            "runtime.collector_order=fixed"])}


@pytest.mark.slow
@pytest.mark.parametrize("kind", sorted(PERSISTED))
def test_resume_with_a_persisted_replay_reproduces_an_uninterrupted_run(ray_local, tmp_path, kind):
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




def nan_learner(what, mode, envs=1):
    from emcluster_dist.learner import Learner

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, f"faults.on_nonfinite={mode}",
                                              f"runtime.train_envs_per_actor={envs}"])
    return nan_envs(Learner(cfg, 0), 5, what)


# One environment is played without arrays (rollout.TrainPlay's scalar path), several as a batch.
@pytest.mark.parametrize("envs", [1, 2])
@pytest.mark.parametrize("what,shown", [("reward", "reward nan"), ("observation", "observation [inf")])
def test_a_non_finite_reward_or_observation_stops_naming_policy_task_and_step(what, shown, envs):
    with pytest.raises(NonFinite, match=rf"policy 0, M-step of iteration 3, task \d, step 5 of the episode: "
                                        rf"non-finite {re.escape(shown)}"):
        nan_learner(what, "stop", envs).train(3, np.array([0, 0]))


@pytest.mark.parametrize("envs", [1, 2])
def test_skip_mode_cuts_the_episode_learns_nothing_from_it_and_counts_it(envs):
    learner = nan_learner("reward", "skip", envs)
    result = learner.train(0, np.array([0, 0]))
    cut = int(result.metrics["nonfinite_skipped"])
    assert cut > 0 and result.episodes == 0                   # every episode was cut at its 5th step
    assert result.env_steps == 5 * cut                         # the bad step counts against T_M ...
    assert len(learner.replay.service.store) == 4 * cut                # ... but is not learned from
    assert np.isfinite(learner.replay.service.store.rings[0].reward[:4 * cut]).all()


def test_an_evaluation_episode_cut_by_nan_scores_minus_inf_in_skip_mode_and_stops_otherwise():
    from emcluster_dist.evaluator import Evaluator

    for mode in ("stop", "skip"):
        cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, f"faults.on_nonfinite={mode}"])
        ev = nan_envs(Evaluator(cfg), 5)
        state = ev.algo.get_state()
        if mode == "stop":
            with pytest.raises(NonFinite, match=r"E-step of iteration 2, policy 1, task 0, step 5"):
                ev.evaluate(2, 1, state, [0])
        else:
            (r,) = ev.evaluate(2, 1, state, [0])
            assert r.mean_return == -np.inf and r.skipped == r.episodes == 1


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


def test_a_restore_is_waited_for_in_proportion_to_its_rows_and_never_forever():
    from emcluster_dist.runtime.ray_workers import RESTORE_FLOOR_S, RESTORE_ROWS_PER_S, restore_floor_s

    assert restore_floor_s(None) == restore_floor_s(0) == restore_floor_s(1000) == RESTORE_FLOOR_S
    assert restore_floor_s(50_000_000) == 50_000_000 / RESTORE_ROWS_PER_S == 10_000.0
