"""`emcluster train` as a user runs it: the run directory, TensorBoard's documented tags, `eval` of the
latest checkpoint, and a run directory never overwritten."""

import json

import pyarrow.parquet as pq
import pytest

from conftest import CONFIGS, emcluster, one_error_line


GRID = CONFIGS / "corner_grid.yaml"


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
