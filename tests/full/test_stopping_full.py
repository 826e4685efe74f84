"""Stops beyond the gate's SIGTERM: the agents a kill -9 of the driver orphans are reaped by the next
local start, and a SIGTERM that arrives inside ray.get still counts as SIGTERM."""

import os
import signal
import subprocess
import sys
import time

import pytest

from emcluster_dist import procs

from conftest import CONFIGS, ROOT, deadline_s, driver, read_until, session_left, sigterm


GRID = CONFIGS / "corner_grid.yaml"


@pytest.mark.ray
@pytest.mark.slow
def test_the_agents_a_kill_9_of_the_driver_orphans_are_reaped_by_the_next_local_start(tmp_path):
    from emcluster_dist.runtime import cluster

    run_dir = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", str(GRID), "--set", "em.iterations=500",
                             "--set", "runtime.num_cpus=2", "--run-dir", str(run_dir)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + deadline_s(120)
    while time.time() < deadline and not list((run_dir / "checkpoints").glob("iter_*")):
        time.sleep(0.1)
    agents = [p for p in procs.in_session(proc.pid) if procs.program(p) in cluster.AGENTS]
    assert len(agents) == 2, agents
    os.kill(proc.pid, signal.SIGKILL)          # the driver alone, as the OOM killer would
    proc.wait()
    deadline = time.time() + deadline_s(30)               # the raylet goes with its driver; its agents stay
    while time.time() < deadline and sorted(set(agents) & set(cluster.orphaned_agents())) != sorted(agents):
        time.sleep(0.2)
    assert sorted(set(agents) & set(cluster.orphaned_agents())) == sorted(agents)
    assert cluster.reap_orphaned_agents() >= 2
    time.sleep(0.5)

    assert not [p for p in agents if procs.alive(p)] and not set(agents) & set(cluster.orphaned_agents())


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


@pytest.mark.ray
@pytest.mark.slow
def test_sigterm_in_a_busy_first_e_step_stops_the_driver_in_seconds_with_the_one_line(tmp_path):
    """SIGTERM while the Atari smoke job's first E-step plays (its actors just placed, the evaluator
    busy): exit 143 within seconds with the one stop line, none of Ray's own lines (no "Failed to
    connect to GCS"), and no process of its local Ray left."""
    run = tmp_path / "run"
    with driver("train", "atari_smoke", "--run-dir", run, "--set", "runtime.num_cpus=2",
                "--set", "em.eval_steps=2000") as proc:
        read_until(proc, "metrics: run=", 120)                       # the first E-step starts
        time.sleep(2.0)
        assert not list((run / "checkpoints").glob("iter_*")), "the first E-step ended before the SIGTERM"
        err, took = sigterm(proc, 90)
    assert proc.returncode == 143, err[-3000:]
    assert took < deadline_s(20), took
    assert "Failed to connect to GCS" not in err and "Traceback" not in err, err[-3000:]
    assert err.strip().splitlines()[-1].startswith("stopped by SIGTERM; continue with: emcluster train atari_smoke")
    assert session_left(proc) == []
