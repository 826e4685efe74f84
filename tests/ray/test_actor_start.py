"""No wait for an actor is without a limit: actors Ray cannot place stop the start with one line
naming them, a constructor that raises is reported at once, and closing workers leaves every
resource free for the next ones (the `bench estep` hang: a second set of workers asking for the
whole cluster while the first set's evaluator was still alive)."""

import time

import pytest
import ray

from emcluster_dist import config as C
from emcluster_dist.runtime.actors import ActorsNotPlaced, Ask, kill_and_release, wait_started
from emcluster_dist.runtime.pool import ActorPool
from emcluster_dist.runtime.ray_workers import RayWorkers

from conftest import CONFIGS, deadline_s


GRID = CONFIGS / "corner_grid.yaml"


@ray.remote
class Holder:
    """Holds whatever resources it was given."""

    def ping(self):
        return True


@ray.remote
class Broken:
    def __init__(self):
        raise ValueError("this constructor fails")


def free_cpus() -> float:
    return ray.available_resources().get("CPU", 0.0)


def wait_free(cpus: float, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while free_cpus() < cpus - 1e-3:
        assert time.monotonic() < deadline, f"{free_cpus()} CPUs free, expected {cpus}"
        time.sleep(0.05)


@pytest.mark.slow
def test_workers_that_cannot_be_placed_stop_with_one_line_naming_them(ray_local, capsys):
    wait_free(2.0)
    blocker = Holder.options(num_cpus=2).remote()          # the whole cluster, taken by someone else
    ray.get(blocker.ping.remote())
    try:
        cfg = C.load(GRID, ["runtime.start_timeout_s=3", "runtime.evaluators=2"])
        start = time.monotonic()
        with pytest.raises(ActorsNotPlaced) as err:
            RayWorkers.start(cfg, 4)
        took = time.monotonic() - start
        assert 3.0 <= took < deadline_s(30.0), took
        message = str(err.value)
        assert "\n" not in message
        assert message.startswith("runtime.start_timeout_s: 6 of 6 actors not started after 3 s: ")
        share = 2 / 6
        assert f"learner 0, 1, 2, 3 ({share:.3g} CPU each)" in message
        assert f"evaluator 0, 1 ({share:.3g} CPU each)" in message
        assert "the cluster has 2 CPU (0 free now)" in message
    finally:
        kill_and_release([(Ask("holder", "0", {"CPU": 2.0}), blocker)])
    # the refused workers left nothing pending behind: new ones start at once, on the whole cluster
    wait_free(2.0)
    workers = RayWorkers.start(C.load(GRID, ["runtime.start_timeout_s=60"]), 4)
    workers.close()


@pytest.mark.slow
def test_a_wait_longer_than_its_note_says_what_it_waits_for(ray_local):
    wait_free(2.0)
    blocker = Holder.options(num_cpus=2).remote()
    ray.get(blocker.ping.remote())
    late = Holder.options(num_cpus=1).remote()
    lines = []
    try:
        with pytest.raises(ActorsNotPlaced, match=r"1 of 1 actors not started after 1.5 s: collector 0.1 \(1 CPU\)"):
            wait_started([(Ask("collector", "0.1", {"CPU": 1.0}), late)], 1.5, progress=lines.append,
                         progress_after_s=0.5)
    finally:
        kill_and_release([(Ask("holder", "0", {"CPU": 2.0}), blocker), (Ask("collector", "0.1", {"CPU": 1.0}), late)])
    assert len(lines) == 1 and lines[0].startswith("waiting for Ray to place 1 of 1 actors ("), lines


def test_a_constructor_that_raises_is_reported_at_once_not_at_the_deadline(ray_local):
    wait_free(2.0)
    waiting = Holder.options(num_cpus=3).remote()           # never placeable: keeps the wait open
    broken = Broken.options(num_cpus=0).remote()
    start = time.monotonic()
    try:
        with pytest.raises(ray.exceptions.RayError, match="this constructor fails"):
            wait_started([(Ask("learner", "0", {"CPU": 3.0}), waiting), (Ask("evaluator", "0"), broken)], 120)
        assert time.monotonic() - start < deadline_s(60)
    finally:
        kill_and_release([(Ask("learner", "0", {"CPU": 3.0}), waiting), (Ask("evaluator", "0"), broken)])


@pytest.mark.slow
def test_close_kills_every_actor_made_and_gives_their_cpus_back(ray_local):
    """`bench estep` swaps the workers' pool for pools of its own: the evaluator outside the last
    pool used to live on, and the next workers, asking for the whole cluster, waited for it forever."""
    wait_free(2.0)
    cfg = C.load(GRID, ["runtime.evaluators=3", "runtime.start_timeout_s=60"])
    workers = RayWorkers.start(cfg, 4)
    first = workers.evaluators[0]
    workers.pool = ActorPool(workers.evaluators[1:])
    workers.close()
    assert free_cpus() == pytest.approx(2.0, abs=1e-3)     # back in Ray's view when close() returns
    with pytest.raises(ray.exceptions.RayActorError):
        ray.get(first.__ray_ready__.remote(), timeout=30)
    again = RayWorkers.start(cfg, 4)                        # the whole cluster again, at once
    again.close()


def test_with_the_replay_on_disk_every_replay_actor_must_see_the_run_directory(ray_local, tmp_path, monkeypatch):
    """replay.persist (the default): each replay actor looks for a file the driver has just written in
    the run directory. On one machine all see it (and the file is gone after); where one does not (a
    node with its own disk at that path, where a resume elsewhere would not find its segments) the
    start stops with one line, its actors closed."""
    from emcluster_dist.runtime import replay_states as rw
    from emcluster_dist.runtime.faults import RunDirectoryNotShared

    from conftest import PENDULUM, ray_workers

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "runtime.evaluators=1", "em.n_policies=1"])
    assert cfg.replay.persist
    run = tmp_path / "run"
    run.mkdir()
    looked = []
    real = rw.replays_see
    monkeypatch.setattr(rw, "replays_see", lambda *a: looked.append(real(*a)) or looked[-1])
    ray_workers(cfg, 1, run_dir=run).close()
    assert looked == [[]] and not list(run.iterdir())       # it saw it; the file is removed

    monkeypatch.setattr(rw, "replays_see", lambda replays, run_dir, answer: [0])
    with pytest.raises(RunDirectoryNotShared) as e:
        ray_workers(cfg, 1, run_dir=run)
    assert str(e.value) == (
        f"replay.persist: the replay actor of policy 0 runs on a node that does not see the run directory {run} "
        "(that node has its own disk there, where a resume elsewhere would not find the replay): put the run "
        "directory on storage every node mounts at the same path (docs/deploying.md), or set replay.persist=false")
    assert e.value.exit_code == 2
    wait_free(2.0)                                           # every actor of the refused start is gone
