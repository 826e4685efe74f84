"""The command line, run in a subprocess as a user runs it."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import CONFIGS, PENDULUM, ROOT, emcluster, one_error_line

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
def test_bad_input_is_one_line_and_exit_2(args, message):
    assert message in one_error_line(emcluster(*args))


@pytest.mark.parametrize("args,message", [
    (["train"], "train: the following arguments are required: config (see emcluster train --help)"),
    (["frobnicate"], "argument command: invalid choice: 'frobnicate'"),
    (["sweep", "chain", "--seeds", "x"], "sweep: argument --seeds: invalid int value: 'x'"),
    (["bench", "nope"], "bench: argument what: invalid choice: 'nope'"),
    (["train", "chain", "--no-such-flag"], "unrecognized arguments: --no-such-flag"),
])
def test_usage_errors_are_one_line_and_exit_2(args, message):
    assert message in one_error_line(emcluster(*args))


def test_bench_plan_prints_the_cost_models_loop_from_a_rates_file(tmp_path):
    from dataclasses import asdict

    from emcluster_dist.costmodel import Rates
    from emcluster_dist.observe.files import write_json_atomic

    write_json_atomic(tmp_path / "rates.json", asdict(Rates("atari_smoke", 100.0, 1000.0, 50.0, 2.0, 0.1)))
    out = emcluster("bench", "plan", "atari_smoke", "--rates", tmp_path / "rates.json", "--cpus", "2",
                    "--episode-steps", "250")
    assert out.returncode == 0, out.stderr
    # the hand-computed case of tests/test_costmodel.py
    assert "E-step: 1,000 greedy steps, 10.0 s" in out.stdout and "M-step of iteration 1: 170.0 s" in out.stdout
    assert "predicted loop, em.schedule sync: 295.0 s for 2 iterations" in out.stdout
    assert "predicted loop, em.schedule overlap: 290.0 s for 2 iterations" in out.stdout


def test_help_is_still_argparse_help():
    out = emcluster("train", "--help")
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


def test_console_script_is_the_same_program():
    script = shutil.which("emcluster", path=os.path.dirname(sys.executable))
    assert script, "the emcluster console script is not installed next to this Python"
    out = subprocess.run([script, "tasks"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and out.stdout == emcluster("tasks").stdout


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("runs") / "grid"
    out = emcluster("train", GRID, "--set", "em.iterations=6", "--set", "runtime.num_cpus=2",
                    "--run-dir", run_dir)
    assert out.returncode == 0, out.stderr[-3000:]
    return run_dir, out


@pytest.mark.ray
@pytest.mark.slow
def test_train_on_local_ray_writes_the_run_directory(short_run):
    run_dir, out = short_run
    assert f"run directory: {run_dir}" in out.stdout
    assert f"tensorboard --logdir {run_dir / 'tb'}" in out.stdout
    assert "policy 0:" in out.stdout and "iter 6/6" in out.stdout
    summary = json.loads((run_dir / "summary.json").read_text())
    assert len(summary["tasks"]) == 12 and len(summary["assignment"]) == 12 and len(summary["returns"]) == 12
    assert summary["env_steps"] >= 6 * 4 * 500 and summary["eval_steps"] > 0 and summary["wall_time_s"] > 0
    returns = pq.read_table(run_dir / "metrics" / "returns.parquet").to_pydict()
    assert len(returns["iteration"]) == 7 * 4 * 12
    assert set(returns["iteration"]) == set(range(7)) and set(returns["policy"]) == {0, 1, 2, 3}
    assign = pq.read_table(run_dir / "metrics" / "assignments.parquet").to_pydict()
    assert len(assign["iteration"]) == 7 * 12
    final = [p for it, p in zip(assign["iteration"], assign["policy"]) if it == 6]
    assert final == summary["assignment"]
    assert sorted(p.name for p in (run_dir / "checkpoints").iterdir()) == [f"iter_{i:06d}" for i in range(1, 7)]
    assert list((run_dir / "tb").glob("events.out.tfevents.*"))
    assert "em:" in (run_dir / "config.yaml").read_text()


@pytest.mark.ray
@pytest.mark.slow
def test_tensorboard_has_the_documented_tags(short_run):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir, _ = short_run
    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0, "images": 0})
    acc.Reload()
    scalars = set(acc.Tags()["scalars"])
    assert {"eval/mean_return", "eval/task/goal_0_0", "eval/policy_3/goal_6_1", "train/env_steps",
            "perf/env_steps_per_s", "em/clusters"} <= scalars
    assert "em/assignment" in acc.Tags()["images"]
    # emcluster plot's pictures, at the last E-step (observe.plot_every = 100 > 6 iterations)
    assert len(acc.Images("plots/learning_curve")) == 1 and len(acc.Images("plots/assignments")) == 1
    assert len(acc.Scalars("eval/mean_return")) == 7


@pytest.mark.ray
@pytest.mark.slow
def test_eval_prints_the_latest_checkpoints_returns(short_run):
    run_dir, _ = short_run
    out = emcluster("eval", run_dir)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("iter_000006: 6 iterations")
    assert all(f"goal_{x}" in out.stdout for x in ("0_0", "6_1")) and "mean" in out.stdout


@pytest.mark.ray
@pytest.mark.slow
def test_a_run_directory_is_never_overwritten(short_run):
    run_dir, _ = short_run
    before = (run_dir / "summary.json").read_text()
    assert "already holds a run" in one_error_line(emcluster("train", GRID, "--run-dir", run_dir))
    assert (run_dir / "summary.json").read_text() == before


@pytest.mark.ray
@pytest.mark.slow
def test_a_run_that_cannot_fit_the_cluster_is_refused(tmp_path):
    out = emcluster("train", GRID, "--set", "runtime.learner_cpus=4", "--set", "runtime.num_cpus=2",
                    "--run-dir", tmp_path / "r")
    assert "the cluster has 2" in one_error_line(out)


@pytest.mark.slow
def test_more_gpus_than_the_cluster_has_are_refused_with_one_line(tmp_path):
    out = emcluster("train", CONFIGS / "pendulum.yaml", "--set", "runtime.learner_gpus=64",
                    "--set", "runtime.num_cpus=2", "--run-dir", tmp_path / "r")
    assert out.returncode == 2
    assert "runtime.learner_gpus: 4 learners x 64 GPU need 256 GPUs; the cluster has" in one_error_line(out)


def scalar_steps(run_dir, tag):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars(tag)]


# One policy on both pendulums: a learner and its persisted replay, as few actors as this resume needs.
TD3_PERSISTED = [f"--set={kv}" for kv in (*PENDULUM, "em.n_policies=1", "replay.persist=true",
                                            "replay.segment_rows=150", "em.iterations=4", "runtime.num_cpus=2")]


@pytest.mark.ray
@pytest.mark.slow
@pytest.mark.parametrize("config,args,kill_after", [
    (GRID, ["--set", "em.iterations=30", "--set", "runtime.num_cpus=2"], 5),
    (CONFIGS / "pendulum.yaml", TD3_PERSISTED, 2),        # TD3 with its replay on disk resumes exactly too
    # killed while an E-step and an M-step run at once (every iteration after the first overlaps)
    (GRID, ["--set", "em.iterations=15", "--set", "runtime.num_cpus=2", "--set", "em.schedule=overlap"], 5),
], ids=["tabular", "td3-persisted-replay", "tabular-overlap"])
def test_resume_after_kill_9_continues_with_no_duplicate_or_missing_step(tmp_path, config, args, kill_after):
    # The uninterrupted run and the run to be killed start together (each its own local Ray): most of a
    # short run is Ray's start-up, which overlaps.
    straight = tmp_path / "straight"
    whole = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", str(config), *args,
                              "--run-dir", str(straight)], cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True)
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", str(config), *args,
                             "--run-dir", str(run_dir)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline:
        done = list((run_dir / "checkpoints").glob("iter_*")) if (run_dir / "checkpoints").exists() else []
        if len(done) >= kill_after:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert len(done) >= kill_after, f"the run wrote {len(done)} checkpoints in 240 s"
    assert not (run_dir / "summary.json").exists()
    _, err = whole.communicate(timeout=300)
    assert whole.returncode == 0, err[-3000:]
    out = emcluster("train", config, *args, "--run-dir", run_dir, "--resume")
    assert out.returncode == 0, out.stderr[-3000:]
    assert "resuming" in out.stdout

    a = pq.read_table(straight / "metrics" / "assignments.parquet").to_pydict()
    b = pq.read_table(run_dir / "metrics" / "assignments.parquet").to_pydict()
    assert a == b                                   # same seed: same assignments, every iteration once
    ra = pq.read_table(straight / "metrics" / "returns.parquet").to_pydict()
    rb = pq.read_table(run_dir / "metrics" / "returns.parquet").to_pydict()
    assert ra == rb
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (straight, run_dir))
    assert (sa["assignment"], sa["returns"], sa["env_steps"], sa["eval_steps"]) == \
           (sb["assignment"], sb["returns"], sb["env_steps"], sb["eval_steps"])
    steps_a, steps_b = scalar_steps(straight, "eval/mean_return"), scalar_steps(run_dir, "eval/mean_return")
    assert [s for s, _ in steps_b] == [s for s, _ in steps_a]      # no duplicate, none missing
    np.testing.assert_allclose([v for _, v in steps_b], [v for _, v in steps_a])


def test_an_unreachable_cluster_is_refused_in_seconds(tmp_path):
    start = time.time()
    out = emcluster("train", GRID, "--address", "127.0.0.1:1", "--run-dir", tmp_path / "r", timeout=60)
    assert "runtime.address: cannot reach a Ray cluster at 127.0.0.1:1" in one_error_line(out)
    assert time.time() - start < 30


def test_a_replay_capacity_the_node_cannot_hold_is_refused_before_ray_starts(tmp_path):
    start = time.time()
    out = emcluster("train", CONFIGS / "pendulum.yaml", "--set", "algorithm.buffer_capacity=100000000000",
                    "--run-dir", tmp_path / "r", timeout=60)
    line = one_error_line(out)
    assert "algorithm.buffer_capacity: 4 replay buffers need" in line and "GiB; this node has" in line
    assert time.time() - start < 20


@pytest.mark.ray
@pytest.mark.slow
def test_a_replay_that_fits_no_node_is_refused_at_start_with_the_node_sizes(tmp_path):
    # pendulum's replay (1e6 rows, 65 MiB) asked of a local instance that hands out 10 MiB
    out = emcluster("train", CONFIGS / "pendulum.yaml", "--set", "runtime.memory_gib=0.01", "--set", "runtime.num_cpus=2",
                    "--run-dir", tmp_path / "r")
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


def test_a_config_file_that_is_not_utf8_or_too_large_is_one_line(tmp_path):
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("name: caf\xe9\n".encode("latin-1"))
    assert f"{bad}: not UTF-8 text" in one_error_line(emcluster("train", bad, timeout=60))
    big = tmp_path / "big.yaml"
    big.write_text("tasks:\n  kind: pendulum\n  lengths: [" + ", ".join(["1.0"] * 300_000) + "]\n")
    start = time.time()
    assert "a config file is at most 1,048,576" in one_error_line(emcluster("train", big, timeout=60))
    assert time.time() - start < 20


@pytest.mark.ray
def test_an_even_cpu_split_too_thin_for_the_host_is_refused(tmp_path):
    line = one_error_line(emcluster("train", GRID, "--set", "runtime.evaluators=200", "--set", "runtime.num_cpus=2",
                                    "--run-dir", tmp_path / "r", timeout=120))
    assert "runtime: 204 actors (4 learners, 200 evaluators" in line and "below 0.02" in line
    line = one_error_line(emcluster("train", GRID, "--set", "em.n_policies=400", "--run-dir", tmp_path / "r"))
    assert "em.n_policies: 400 policies for 12 tasks" in line
