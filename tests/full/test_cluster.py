"""A real two-node Ray cluster on loopback, started the way users start one: `ray start --head` and
`ray start --address` (separate processes, token authentication on), a tiny EM job submitted with
`ray job submit`, and this system's custom metrics read from the head's metrics endpoint."""

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from emcluster_dist import procs

from conftest import deadline_s, exported_names


pytestmark = [pytest.mark.ray, pytest.mark.slow]

BIN = Path(sys.executable).parent


def free_ports(n):
    socks = [socket.socket() for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def stop_cluster(temp_dir: str) -> None:
    """Stop only this cluster's processes (found by its temp dir): `ray stop` would stop every Ray on the machine."""
    mine = [pid for pid in procs.pids() if temp_dir in procs.title(pid)]
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for pid in mine:
            try:
                os.kill(pid, sig)
            except ProcessLookupError:
                pass
        time.sleep(2)


def metrics_text(port: int, token: str | None) -> tuple[int, str]:
    request = urllib.request.Request(f"http://127.0.0.1:{port}/metrics")
    if token:
        request.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(request, timeout=5) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, ""
    except OSError:
        return 0, ""


def test_a_job_submitted_to_a_two_node_cluster_runs_and_its_metrics_are_exported(tmp_path):
    token = secrets.token_hex(16)
    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_ADDRESS")}
    env.update(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=token, RAY_USAGE_STATS_ENABLED="0",
               PATH=f"{BIN}:{env.get('PATH', '')}", PYTHONUNBUFFERED="1")

    def ray(*args, timeout=120):
        return subprocess.run([str(BIN / "ray"), *map(str, args)], env=env, capture_output=True, text=True,
                              timeout=timeout, cwd=tmp_path)

    def start(temp_dir: str) -> tuple[subprocess.CompletedProcess | None, list[int]]:
        """The two nodes on fresh free ports (the head first): the `ray start` that failed, or None; the ports."""
        ports = free_ports(11)
        gcs, dash, m_head, m_worker, client, *agents = ports
        # The head keeps no CPUs, so every actor of the job runs on the worker node; the driver on the head.
        head = ray("start", "--head", f"--port={gcs}", "--node-ip-address=127.0.0.1", "--num-cpus=0",
                   f"--dashboard-port={dash}", "--dashboard-host=127.0.0.1", "--include-dashboard=true",
                   f"--metrics-export-port={m_head}", f"--ray-client-server-port={client}",
                   f"--dashboard-agent-listen-port={agents[0]}", f"--dashboard-agent-grpc-port={agents[1]}",
                   f"--runtime-env-agent-port={agents[2]}", f"--temp-dir={temp_dir}", "--disable-usage-stats")
        if head.returncode != 0:
            return head, ports
        worker = ray("start", f"--address=127.0.0.1:{gcs}", "--node-ip-address=127.0.0.1", "--num-cpus=2",
                     f"--metrics-export-port={m_worker}", f"--dashboard-agent-listen-port={agents[3]}",
                     f"--dashboard-agent-grpc-port={agents[4]}", f"--runtime-env-agent-port={agents[5]}",
                     "--disable-usage-stats")
        return (worker if worker.returncode != 0 else None), ports

    temp_dir = tempfile.mkdtemp(prefix="rt", dir="/tmp")        # short: Ray's socket paths must fit 107 bytes
    try:
        # A free port found here can be taken before Ray binds it (another Ray on the machine, e.g. a
        # second test worker's): such a start is tried again on other ports, any other failure is one.
        for _ in range(3):
            failed, ports = start(temp_dir)
            said = "" if failed is None else failed.stdout + failed.stderr
            if not ("already occupied" in said or "in use" in said):
                break
            stop_cluster(temp_dir)
        assert failed is None, said[-4000:]
        dash, m_head = ports[1], ports[2]

        run_dir = tmp_path / "grid"
        # `ray job submit` as users run it: it waits for the job, streams its output, exits 0 or 1
        submit = subprocess.Popen(
            [str(BIN / "ray"), "job", "submit", "--address", f"http://127.0.0.1:{dash}", "--submission-id", "grid",
             "--", "emcluster", "train", "corner_grid", "--address", "auto", "--run-dir",
             str(run_dir), "--set", "em.iterations=30", "--set", "runtime.evaluators=1"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)

        # the custom metrics appear at the driver's node (the head)
        deadline, text, status = time.time() + deadline_s(150), "", 0
        while time.time() < deadline and "ray_emcluster_env_steps" not in text:
            time.sleep(1)
            status, text = metrics_text(m_head, token)
        logs, _ = submit.communicate(timeout=deadline_s(240))
        assert submit.returncode == 0, logs[-3000:]
        assert "done: 30 iterations" in logs and (run_dir / "summary.json").exists()
        assert "starting Ray: 4 learners, 1 evaluators" in logs
        assert "ray_emcluster_env_steps" in text, f"no emcluster metrics at the head's endpoint (HTTP {status})"
        series = [line for line in text.splitlines() if line.startswith("ray_emcluster_")]
        names = {line.split("{")[0] for line in series}
        assert {"ray_emcluster_env_steps", "ray_emcluster_env_steps_per_second", "ray_emcluster_e_step_seconds",
                "ray_emcluster_m_step_seconds", "ray_emcluster_task_return", "ray_emcluster_iteration",
                "ray_emcluster_updates_per_second", "ray_emcluster_clusters", "ray_emcluster_task_policy"} <= names, names
        # exactly the names the dashboard, the alert rules and docs/metrics.md use (no unit suffix)
        assert names <= exported_names(), names - exported_names()
        # the run's id (its directory's name and a suffix: run.json) and its config's name
        run_id = json.loads((run_dir / "run.json").read_text())["run_id"]
        assert run_id.startswith("grid-") and f"metrics: run={run_id} config=corner_grid" in logs
        assert any('policy="3"' in line and f'run="{run_id}"' in line and 'config="corner_grid"' in line
                   for line in series if line.startswith("ray_emcluster_env_steps{"))
        assert metrics_text(m_head, None)[0] in (401, 403)           # the endpoint wants the token

        # a job the CLI refuses (exit 2) is a FAILED job, and `ray job submit` exits 1 for it (docs/deploying.md)
        bad = subprocess.run(
            [str(BIN / "ray"), "job", "submit", "--address", f"http://127.0.0.1:{dash}", "--", "emcluster", "train",
             "nosuch", "--address", "auto"], env=env, capture_output=True, text=True, cwd=tmp_path, timeout=120)
        assert bad.returncode == 1, bad.stdout[-2000:]
        assert "emcluster: error: nosuch: no such config file" in bad.stdout + bad.stderr
    finally:
        stop_cluster(temp_dir)


def test_bench_colocation_fetches_from_a_replay_on_the_learners_node_and_on_the_other():
    import re

    from conftest import emcluster

    out = emcluster("bench", "colocation", "--repeats", "1", "--steps", "600", timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "replay filled: " in out.stdout and "repeat 1: co-located " in out.stdout
    got = re.search(r"seconds per batch: co-located ([\d.]+) ms .*, other node ([\d.]+) ms .*; other node / "
                    r"co-located ([\d.]+)", out.stdout)
    assert got, out.stdout
    near, far, ratio = map(float, got.groups())
    assert near > 0 and far > 0 and abs(ratio - far / near) < 0.02 * ratio
