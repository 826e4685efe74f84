"""SIGTERM (docker stop, a pod's deletion, a spot node's notice) stops a run as cleanly as Ctrl-C."""
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import CONFIGS, ROOT, emcluster
from emcluster_dist import procs

GRID = CONFIGS / "corner_grid.yaml"


def session_pids(sid: int) -> list[int]:
    """Processes of the session `sid` (the driver started one; Ray's processes it spawns are in it)."""
    return procs.in_session(sid)


@pytest.mark.ray
@pytest.mark.slow
def test_sigterm_stops_a_run_with_143_one_resume_line_no_temporary_files_and_no_ray_left(tmp_path):
    run = tmp_path / "run"
    args = [str(GRID), "--run-dir", str(run), "--set", "em.iterations=300", "--set", "runtime.num_cpus=2"]
    proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        deadline = time.time() + 180
        while time.time() < deadline and len(list((run / "checkpoints").glob("iter_*"))) < 3:
            time.sleep(0.05)
        assert len(list((run / "checkpoints").glob("iter_*"))) >= 3, "no 3 checkpoints in 180 s"
        assert len(session_pids(proc.pid)) > 3                       # the driver and its local Ray
        start = time.time()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, err[-3000:]
    assert time.time() - start < 60
    assert "Traceback" not in err and "Aborted" not in err, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("stopped by SIGTERM; continue with: emcluster train ") and last.endswith("--resume"), last
    assert not list((run / "checkpoints").glob(".tmp-*"))
    deadline = time.time() + 20
    while session_pids(proc.pid) and time.time() < deadline:
        time.sleep(0.2)
    assert session_pids(proc.pid) == [], "Ray processes of the run outlived it"
    done = max(int(p.name.split("_")[1]) for p in (run / "checkpoints").glob("iter_*"))
    again = emcluster("train", GRID, "--run-dir", run, "--resume", "--set", f"em.iterations={done + 1}",
                      "--set", "runtime.num_cpus=2")
    assert again.returncode == 0 and "resuming" in again.stdout, again.stderr[-2000:]


@pytest.mark.ray
@pytest.mark.slow
def test_the_agents_a_kill_9_of_the_driver_orphans_are_reaped_by_the_next_local_start(tmp_path):
    from emcluster_dist.runtime import cluster

    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", str(GRID), "--set", "em.iterations=500",
                             "--set", "runtime.num_cpus=2", "--run-dir", str(run_dir)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while time.time() < deadline and not list((run_dir / "checkpoints").glob("iter_*")):
        time.sleep(0.1)
    agents = [p for p in session_pids(proc.pid) if procs.program(p) in cluster.AGENTS]
    assert len(agents) == 2, agents
    os.kill(proc.pid, signal.SIGKILL)          # the driver alone, as the OOM killer would
    proc.wait()
    deadline = time.time() + 30               # the raylet goes with its driver; its agents stay
    while time.time() < deadline and sorted(set(agents) & set(cluster.orphaned_agents())) != sorted(agents):
        time.sleep(0.2)
    assert sorted(set(agents) & set(cluster.orphaned_agents())) == sorted(agents)
    assert cluster.reap_orphaned_agents() >= 2
    time.sleep(0.5)

    assert not [p for p in agents if procs.alive(p)] and not set(agents) & set(cluster.orphaned_agents())


@pytest.mark.ray
def test_a_driver_that_mutes_worker_output_prints_no_more_of_it(ray_local, capfd):
    """After Ctrl-C or SIGTERM the run's actors are killed inside their calls; what they print while
    dying is not shown (runner.stop_workers). Before the mute an actor's line reaches the driver."""
    import ray
    from ray._private.ray_logging import global_worker_stdstream_dispatcher as dispatcher

    from emcluster_dist.runtime import cluster

    @ray.remote(num_cpus=0)
    class Talker:
        def say(self, word: str) -> None:
            print(word, file=sys.stderr, flush=True)

    talker, saved, seen = Talker.remote(), list(dispatcher.handlers), ""
    try:
        ray.get(talker.say.remote("heard-before-the-mute"))
        deadline = time.time() + 30
        while "heard-before-the-mute" not in seen and time.time() < deadline:
            time.sleep(0.2)
            seen += capfd.readouterr().err
        assert "heard-before-the-mute" in seen
        cluster.mute_worker_output()
        ray.get(talker.say.remote("said-after-the-mute"))
        time.sleep(3)                            # Ray's log monitor forwards within about a second
        assert "said-after-the-mute" not in capfd.readouterr().err
    finally:
        dispatcher.handlers = saved
        ray.kill(talker)


@pytest.mark.ray
@pytest.mark.slow
def test_a_sigterm_that_arrives_inside_ray_get_still_counts_as_sigterm(tmp_path):
    """Ray turns what a signal handler raises inside a blocking ray.get into a plain KeyboardInterrupt:
    the stop must still say SIGTERM and exit 143 (the chaos soak caught exit 130 there)."""
    script = """
import os, pathlib, signal, sys, threading, time, ray
from emcluster_dist import stopping
ray.init(address="local", num_cpus=1, include_dashboard=False, log_to_driver=False)   # never a `ray start` cluster
stopping.install()
started = pathlib.Path(sys.argv[1])

@ray.remote
def slow():
    started.write_text("running")
    time.sleep(120)

def terminate_once_inside_the_get():      # the main thread is blocked in ray.get by then
    while not started.exists():
        time.sleep(0.05)
    time.sleep(1.0)
    os.kill(os.getpid(), signal.SIGTERM)

threading.Thread(target=terminate_once_inside_the_get, daemon=True).start()
try:
    ray.get(slow.remote())
except KeyboardInterrupt as e:
    print(type(e).__name__, stopping.exit_code(e), stopping.what(e))
ray.shutdown()
"""
    out = subprocess.run([sys.executable, "-c", script, str(tmp_path / "started")], cwd=ROOT, capture_output=True,
                         text=True, timeout=240)
    assert out.stdout.strip().endswith("KeyboardInterrupt 143 stopped by SIGTERM"), (out.stdout, out.stderr[-2000:])
