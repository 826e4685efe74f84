"""The command line, called in-process (cli.main) as `emcluster` runs it: parsing, refusals and
their one-line errors. Refusals that a run meets once it has joined Ray see fake node sizes
(conftest.fake_cluster); tests/system runs the CLI as a subprocess."""

import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import CONFIGS, cli, deadline_s, emcluster, fake_cluster, one_error_line


GRID = CONFIGS / "corner_grid.yaml"


@pytest.mark.parametrize("args, message", [
    (["train", GRID, "--set", "em.n_policy=3"], "em.n_policy: unknown key"),
    (["train", GRID, "--set", "em.iterations=-1"], "em.iterations: must be >= 1"),
    (["train", GRID, "--set", "tasks.goals=[[0,0],[9,9]]"], "tasks.goals[1]: [9, 9] lies outside"),
    (["train", GRID, "--set", "seed"], "expected KEY=VALUE"),
    (["train", "configs/missing.yaml"], "no such config file"),
    (["train", GRID, "--resume"], "--resume needs --run-dir"),
    (["train", GRID, "--address", "auto", "--set", "runtime.num_cpus=2"], "runtime.num_cpus"),
    (["eval", "/nonexistent/run"], "not a run directory"),
    (["bench", "plan", "atari_smoke"], "bench plan: --rates FILE is needed"),
    (["bench", "plan", "atari_smoke", "--rates", "/nonexistent.json"], "bench plan: --rates /nonexistent.json:"),
    (["bench", "plan", GRID, "--rates", CONFIGS / "chain.yaml"], "bench plan: --rates"),
    (["bench", "plan", "atari_smoke", "--rates", CONFIGS / "chain.yaml", "--nodes", "0"], "bench plan: --nodes 0"),
    (["train", GRID, "--address", "auto", "--set", "runtime.memory_gib=4"], "runtime.memory_gib: sets the memory"),
])
def test_bad_input_is_one_line_and_exit_2(args, message, capfd):
    assert message in one_error_line(cli(capfd, *args))


@pytest.mark.parametrize("args,message", [
    (["train"], "train: the following arguments are required: config (see emcluster train --help)"),
    (["frobnicate"], "argument command: invalid choice: 'frobnicate'"),
    (["sweep", "chain", "--seeds", "x"], "sweep: argument --seeds: invalid int value: 'x'"),
    (["bench", "nope"], "bench: argument what: invalid choice: 'nope'"),
    (["train", "chain", "--no-such-flag"], "unrecognized arguments: --no-such-flag"),
])
def test_usage_errors_are_one_line_and_exit_2(args, message, capfd):
    assert message in one_error_line(cli(capfd, *args))


def test_bench_plan_prints_the_cost_models_loop_from_a_rates_file(tmp_path, capfd):
    from dataclasses import asdict

    from emcluster_dist.costmodel import Rates
    from emcluster_dist.observe.files import write_json_atomic

    write_json_atomic(tmp_path / "rates.json", asdict(Rates("atari_smoke", 100.0, 1000.0, 50.0, 2.0, 0.1)))
    out = cli(capfd, "bench", "plan", "atari_smoke", "--rates", tmp_path / "rates.json", "--cpus", "2",
                    "--episode-steps", "250")
    assert out.returncode == 0, out.stderr
    # the hand-computed case of tests/unit/test_costmodel.py
    assert "E-step: 1,000 greedy steps, 10.0 s" in out.stdout and "M-step of iteration 1: 170.0 s" in out.stdout
    assert "predicted loop, em.schedule sync: 295.0 s for 2 iterations" in out.stdout
    assert "predicted loop, em.schedule overlap: 290.0 s for 2 iterations" in out.stdout


def test_help_is_still_argparse_help(capfd):
    out = cli(capfd, "train", "--help")
    assert out.returncode == 0 and out.stdout.startswith("usage: emcluster train") and "--resume" in out.stdout


def test_tasks_lists_every_task_set():
    out = emcluster("tasks")
    assert out.returncode == 0
    assert "chain: 10 tasks" in out.stdout and "corner_grid: 12 tasks" in out.stdout
    assert "goal_6_1" in out.stdout and "right_k16" in out.stdout
    small = ["--set", "tasks.goals=[[0,0],[2,2]]", "--set", "tasks.size=3", "--set", "tasks.start=null"]
    sized = emcluster("tasks", GRID, *small, "--set", "em.n_policies=2")
    assert sized.returncode == 0 and "corner_grid: 2 tasks" in sized.stdout
    # more policies than tasks could never each hold one: refused with the key
    too_many = emcluster("tasks", GRID, *small)
    assert "em.n_policies: 4 policies for 2 tasks; at most 2 can each hold a task" in one_error_line(too_many)


def test_console_script_is_the_same_program(capfd):
    script = shutil.which("emcluster", path=os.path.dirname(sys.executable))
    assert script, "the emcluster console script is not installed next to this Python"
    out = subprocess.run([script, "tasks"], capture_output=True, text=True, timeout=deadline_s(60))
    assert out.returncode == 0 and out.stdout == cli(capfd, "tasks").stdout


@pytest.mark.slow
def test_a_run_that_cannot_fit_the_cluster_is_refused(tmp_path, capfd, monkeypatch):
    fake_cluster(monkeypatch, {"CPU": 2.0, "GPU": 0.0, "memory": 4 * 2**30})
    out = cli(capfd, "train", GRID, "--set", "runtime.learner_cpus=4", "--run-dir", tmp_path / "r")
    assert "the cluster has 2" in one_error_line(out)


@pytest.mark.slow
def test_more_gpus_than_the_cluster_has_are_refused_with_one_line(tmp_path, capfd, monkeypatch):
    fake_cluster(monkeypatch, {"CPU": 2.0, "GPU": 0.0, "memory": 4 * 2**30})
    out = cli(capfd, "train", CONFIGS / "pendulum.yaml", "--set", "runtime.learner_gpus=64",
              "--run-dir", tmp_path / "r")
    assert out.returncode == 2
    assert "runtime.learner_gpus: 4 learners x 64 GPU need 256 GPUs; the cluster has" in one_error_line(out)


def test_an_unreachable_cluster_is_refused_in_seconds(tmp_path, capfd):
    start = time.time()
    out = cli(capfd, "train", GRID, "--address", "127.0.0.1:1", "--run-dir", tmp_path / "r")
    assert "runtime.address: cannot reach a Ray cluster at 127.0.0.1:1" in one_error_line(out)
    assert time.time() - start < deadline_s(30)


@pytest.mark.parametrize("answer", [b"HTTP/1.1 400 Bad Request\r\n\r\n", None], ids=["http", "silent"])
def test_an_address_that_listens_but_is_not_ray_is_refused_in_seconds(tmp_path, capfd, answer, monkeypatch):
    """Something else on the port (a web server, or a listener that says nothing): Ray would retry it
    every ~40 s with no end; the join is refused in one line within the probe's deadline (5 s; 1 s
    here, so that the silent case costs the gate less)."""
    import socket
    import threading

    from emcluster_dist.runtime import cluster

    monkeypatch.setattr(cluster._reachable, "__defaults__", (1.0,))

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    held = []

    def serve():
        conn, _ = server.accept()
        held.append(conn)
        conn.recv(64)
        if answer:
            conn.sendall(answer)
            conn.close()

    threading.Thread(target=serve, daemon=True).start()
    start = time.time()
    try:
        line = one_error_line(cli(capfd, "train", GRID, "--address", f"127.0.0.1:{port}", "--run-dir", tmp_path / "r"))
    finally:
        server.close()
        for conn in held:
            conn.close()
    assert f"runtime.address: cannot reach a Ray cluster at 127.0.0.1:{port} (it accepts connections but" in line
    assert ("it said: 'HTTP/1.1 400 Bad Request'" in line) if answer else "(timed out)" in line
    assert time.time() - start < deadline_s(15)


def test_a_replay_capacity_the_node_cannot_hold_is_refused_before_ray_starts(tmp_path, capfd):
    start = time.time()
    out = cli(capfd, "train", CONFIGS / "pendulum.yaml", "--set", "algorithm.buffer_capacity=100000000000",
                    "--run-dir", tmp_path / "r")
    line = one_error_line(out)
    assert "algorithm.buffer_capacity: 4 replay buffers need" in line and "GiB; this machine has" in line
    assert time.time() - start < deadline_s(20)


def test_the_replay_check_reads_a_containers_memory_limit_and_leaves_a_clusters_nodes_to_placement(tmp_path):
    """Locally the buffers must fit the machine or its container's cgroup limit, whichever is lower;
    joining a cluster, the driver's own memory is no measure (the buffers live on the workers:
    placement.check_group_fits judges every node once joined)."""
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.cluster import ClusterError

    v2, v1 = tmp_path / "memory.max", tmp_path / "memory.limit_in_bytes"
    v2.write_text("max\n")
    v1.write_text(f"{2**63 - 4096}\n")                 # v1's "unlimited"
    assert cluster.memory_limit_bytes((str(v2), str(v1))) == cluster.node_memory_bytes()
    v2.write_text(f"{4 * 2**30}\n")
    assert cluster.memory_limit_bytes((str(v2), str(v1))) == 4 * 2**30
    with pytest.raises(ClusterError, match=r"4 replay buffers need 4.0 GiB; this machine has 4.0 GiB for them"):
        cluster.check_replay_memory(2**30, 4, available=4 * 2**30)
    cluster.check_replay_memory(2**30, 3, available=4 * 2**30)


@pytest.mark.slow
def test_a_replay_that_fits_no_node_is_refused_at_start_with_the_node_sizes(tmp_path, capfd, monkeypatch):
    # pendulum's replay (1e6 rows, 65 MiB) asked of a local instance that hands out 10 MiB
    fake_cluster(monkeypatch, {"CPU": 2.0, "GPU": 0.0, "memory": 0.01 * 2**30})
    out = cli(capfd, "train", CONFIGS / "pendulum.yaml", "--set", "runtime.memory_gib=0.01", "--run-dir", tmp_path / "r")
    line = one_error_line(out)
    assert ("algorithm.buffer_capacity: a policy's learner and replay actor share a node and need 0.4 CPU, "
            "0.0652 GiB memory there (its replay 0.0652 GiB); no node has that (1 node: 2 CPU, 0.01 GiB memory)") in line


def test_eval_of_an_automatic_n_run_scores_what_the_runs_own_last_e_step_scored(tmp_path):
    """emcluster eval restores the run's rules from its checkpoint: retired policies (em.n_policies auto)
    are neither scored nor assigned, and the returns and assignment are the run's summary's."""
    import io

    from emcluster_dist import runner
    from emcluster_dist.em import policies_of
    from emcluster_dist.runtime.inline import InlineWorkers

    cfg, task_set = runner.load_config(str(GRID), ["em.n_policies=auto", "em.max_policies=6", "em.iterations=12",
                                                   "observe.tensorboard=false"])
    run_dir = tmp_path / "auto"
    summary = runner.train(cfg, task_set, run_dir, resume=False, stream=io.StringIO(),
                           workers=InlineWorkers(cfg, policies_of(cfg.em, len(task_set.names))))
    assert summary["live_policies"] < 6                     # some retired: the case the eval used to miss
    out = emcluster("eval", run_dir)
    assert out.returncode == 0, out.stderr
    rows = [line.split() for line in out.stdout.splitlines() if line.split() and line.split()[0] in task_set.names]
    assert [r[0] for r in rows] == list(task_set.names)
    assert [int(r[1]) for r in rows] == summary["assignment"]
    np.testing.assert_allclose([float(r[2]) for r in rows], summary["returns"], atol=5e-4)
    scored = [sum(v != "-" for v in r[4:]) for r in rows]
    assert scored == [summary["live_policies"]] * len(rows)  # only the live policies have a score


def test_a_config_file_that_is_not_utf8_or_too_large_is_one_line(tmp_path, capfd):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("name: caf\xe9\n".encode("latin-1"))
    assert f"{bad}: not UTF-8 text" in one_error_line(cli(capfd, "train", bad))
    big = tmp_path / "big.yaml"
    big.write_text("tasks:\n  kind: pendulum\n  lengths: [" + ", ".join(["1.0"] * 300_000) + "]\n")
    start = time.time()
    assert "a config file is at most 1,048,576" in one_error_line(cli(capfd, "train", big))
    assert time.time() - start < deadline_s(20)


def test_an_even_cpu_split_too_thin_for_the_host_is_refused(tmp_path, capfd, monkeypatch):
    fake_cluster(monkeypatch, {"CPU": 2.0, "GPU": 0.0, "memory": 4 * 2**30})
    line = one_error_line(cli(capfd, "train", GRID, "--set", "runtime.evaluators=200", "--run-dir", tmp_path / "r"))
    assert "runtime: 204 actors (4 learners, 200 evaluators" in line and "below 0.02" in line
    line = one_error_line(cli(capfd, "train", GRID, "--set", "em.n_policies=400", "--run-dir", tmp_path / "r"))
    assert "em.n_policies: 400 policies for 12 tasks" in line


def test_bench_random_scores_random_play_per_task_the_same_twice_with_the_human_normalised_score(capfd):
    """`emcluster bench random`: per task, the mean return of uniform actions over 10 x --repeats
    seeded episodes, its standard error, episode length and steps/s; Atari adds the human-normalised
    score. The same seed gives the same table (but steps/s)."""
    def table(*args):
        out = cli(capfd, "bench", "random", *args)
        assert out.returncode == 0, out.stderr
        return [line.split() for line in out.stdout.splitlines()[2:]]

    from emcluster_dist import config as config_mod
    from emcluster_dist.tasks import make_task_set
    from emcluster_dist.tasks.atari_scores import human_normalised

    chain = table("chain", "--repeats", "1")
    assert [row[0] for row in chain] == list(make_task_set(config_mod.load(CONFIGS / "chain.yaml").tasks).names)
    assert all(float(row[1]) < 0 and row[3] == "50" for row in chain)      # the step cost over 50 steps
    assert [row[:4] for row in table("chain", "--repeats", "1")] == [row[:4] for row in chain]
    (game,) = table("atari_one", "--repeats", "1", "--set", "tasks.max_episode_steps=40")
    assert game[0] == "RoadRunner" and float(game[3]) <= 40 and len(game) == 6
    assert float(game[5]) == pytest.approx(human_normalised("RoadRunner", float(game[1])), abs=1e-4)


def test_resume_if_present_starts_continues_or_leaves_a_finished_run(tmp_path, capfd, monkeypatch):
    """The one command a job controller reruns (deploy/kubernetes/rayjob.yaml): a new run where the
    directory holds none, a resume where it holds one, nothing (exit 0) where it finished; with
    --resume, or without --run-dir, a usage error."""
    import json

    from emcluster_dist import cli as cli_mod
    from emcluster_dist import config as C
    from emcluster_dist.observe.run_dir import prepare

    asked = []
    monkeypatch.setattr(cli_mod, "train", lambda cfg, ts, run_dir, resume, announce=None: asked.append(resume) or
                        {"iterations": 0, "env_steps": 0, "eval_steps": 0, "wall_time_s": 0.0, "mean_return": 0.0,
                         "held_out_mean": 0.0})
    monkeypatch.setattr(cli_mod, "print_clusters", lambda summary: None)
    run = tmp_path / "run"
    for _ in range(2):
        cli_mod.main(["train", str(GRID), "--run-dir", str(run), "--resume-if-present"])
        prepare(run, C.load(GRID), resume=run.exists() and (run / "config.yaml").exists())
    assert asked == [False, True]                # none there: a new run; then the one there continues
    (run / "summary.json").write_text(json.dumps({"iterations": 200}))
    capfd.readouterr()
    assert cli_mod.main(["train", str(GRID), "--run-dir", str(run), "--resume-if-present"]) == 0
    assert f"{run}: the run finished (200 iterations); nothing to resume" in capfd.readouterr().out
    cli_mod.main(["train", str(GRID), "--run-dir", str(run), "--resume-if-present", "--set", "em.iterations=201"])
    assert asked == [False, True, True]          # a finished run extended (em.iterations raised) continues
    for args in (["--run-dir", run, "--resume"], []):
        assert "--resume-if-present needs --run-dir DIR" in one_error_line(
            cli(capfd, "train", GRID, "--resume-if-present", *args))
