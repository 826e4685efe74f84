import json

import time

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from emcluster_dist.types import EvalCost, LoopState
from emcluster_dist.observe.checkpoints import CheckpointError, CheckpointStore
from emcluster_dist.observe.tables import MetricsTables
from emcluster_dist.observe.tensorboard import assignment_image
from emcluster_dist.types import PolicyState



def loop_at(iteration, n_policies=2, n_tasks=3):
    rng = np.random.default_rng(iteration)
    return LoopState(iteration=iteration, env_steps=100 * iteration, eval_steps=7 * iteration,
                     eval_steps_full=9 * iteration, wall_time_s=1.5,
                     returns=[rng.random((n_policies, n_tasks)) for _ in range(iteration)],
                     assignments=[rng.integers(0, n_policies, n_tasks) for _ in range(iteration)])


def states(value, n=2):
    return [PolicyState({"q": np.full((4, 2), value + i)}, {"steps": 10 * i}) for i in range(n)]


def test_checkpoint_round_trip(tmp_path):
    store = CheckpointStore(tmp_path)
    loop = loop_at(3)
    path = store.save(loop, states(1.0))
    assert path.name == "iter_000003" and (path / "MANIFEST.json").exists()
    ck = store.latest()
    assert ck.loop.iteration == 3 and ck.loop.env_steps == 300 and ck.loop.eval_steps == 21
    assert ck.loop.eval_steps_full == 27
    np.testing.assert_array_equal(np.stack(ck.loop.returns), np.stack(loop.returns))
    np.testing.assert_array_equal(np.stack(ck.loop.assignments), np.stack(loop.assignments))
    assert ck.states[1].counters == {"steps": 10} and (ck.states[1].arrays["q"] == 2.0).all()
    assert not list(tmp_path.glob(".tmp-*"))


@pytest.mark.parametrize("damage", ["truncate", "flip", "no_manifest", "missing_file"])
def test_a_damaged_checkpoint_is_skipped_for_the_previous_one(tmp_path, damage):
    store = CheckpointStore(tmp_path)
    store.save(loop_at(1), states(1.0))
    newest = store.save(loop_at(2), states(2.0))
    target = newest / "policy_001.npz"
    if damage == "truncate":
        target.write_bytes(target.read_bytes()[:20])
    elif damage == "flip":
        data = bytearray(target.read_bytes())
        data[len(data) // 2] ^= 0xFF
        target.write_bytes(bytes(data))
    elif damage == "no_manifest":
        (newest / "MANIFEST.json").unlink()
    else:
        target.unlink()
    warnings = []
    ck = store.latest(warn=warnings.append)
    assert ck.loop.iteration == 1 and (ck.states[0].arrays["q"] == 1.0).all()
    assert len(warnings) == 1 and "iter_000002" in warnings[0]
    with pytest.raises(CheckpointError):
        store.load(newest)


def test_stale_temporary_directory_is_ignored_and_pruning_keeps_the_newest(tmp_path):
    (tmp_path / ".tmp-iter_000009").mkdir()
    store = CheckpointStore(tmp_path, keep=2)
    for i in range(1, 5):
        store.save(loop_at(i), states(float(i)))
    assert [p.name for p in store.list()] == ["iter_000003", "iter_000004"]
    assert store.latest().loop.iteration == 4


def test_pruning_never_removes_the_newest_valid_checkpoint_for_a_damaged_newer_one(tmp_path):
    # a run resumed from iter 2 past a damaged iter 4: each new checkpoint must survive its own pruning
    store = CheckpointStore(tmp_path, keep=1)
    for i in (1, 2):
        store.save(loop_at(i), states(float(i)))
    damaged = store.root / "iter_000004"
    damaged.mkdir()
    (damaged / "policy_000.npz").write_bytes(b"cut short")
    store.save(loop_at(3), states(3.0))
    assert [p.name for p in store.list()] == ["iter_000003", "iter_000004"]
    assert store.latest(warn=lambda m: None).loop.iteration == 3
    store.save(loop_at(4), states(4.0))                 # the run gets there again: written anew
    assert [p.name for p in store.list()] == ["iter_000004"] and store.latest().loop.iteration == 4


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt, SystemExit])
def test_an_interrupted_checkpoint_write_leaves_no_temporary_directory(tmp_path, monkeypatch, interrupt):
    store = CheckpointStore(tmp_path)
    store.save(loop_at(1), states(1.0))
    import emcluster_dist.observe.checkpoints as ck_mod

    def stop(*a, **k):
        raise interrupt()

    monkeypatch.setattr(ck_mod.os, "fsync", stop)
    with pytest.raises(interrupt):
        store.save(loop_at(2), states(2.0))
    monkeypatch.undo()
    assert not list(tmp_path.glob(".tmp-*")) and store.latest().loop.iteration == 1
    (tmp_path / ".tmp-iter_000007").mkdir()              # one a kill -9 left: removed on the next start
    store.remove_unfinished()
    assert not list(tmp_path.glob(".tmp-*"))


def test_checkpoint_write_failure_leaves_the_previous_intact(tmp_path, monkeypatch):
    store = CheckpointStore(tmp_path)
    store.save(loop_at(1), states(1.0))
    import emcluster_dist.observe.checkpoints as ck_mod

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(ck_mod.os, "fsync", full)
    with pytest.raises(CheckpointError, match="No space left on device.*the previous checkpoint iter_000001 is intact"):
        store.save(loop_at(2), states(2.0))
    monkeypatch.undo()
    assert [p.name for p in store.list()] == ["iter_000001"] and store.latest().loop.iteration == 1
    assert not list(tmp_path.glob(".tmp-*"))


def test_checkpoints_hold_no_pickles(tmp_path):
    path = CheckpointStore(tmp_path).save(loop_at(2), states(1.0))
    for f in path.glob("*.npz"):
        with np.load(f, allow_pickle=False) as z:
            assert all(z[k].dtype != object for k in z.files)
    json.loads((path / "loop.json").read_text())


def test_tables_rows_and_resume_truncation(tmp_path):
    names = ("a", "b", "c")
    t = MetricsTables(tmp_path, names, resume_iteration=0)
    for it in range(3):
        r = np.array([[1.0 + it, 2.0, np.nan], [0.5, 3.0, 4.0]])
        t.add_e_step(it, 100 * it, r, np.array([0, 1, 1]))
    returns = pq.read_table(tmp_path / "returns.parquet").to_pydict()
    assert returns.keys() == {"iteration", "env_steps", "task", "policy", "return"}
    assert len(returns["iteration"]) == 3 * 5    # the NaN pair is not a row
    assign = pq.read_table(tmp_path / "assignments.parquet").to_pydict()
    assert assign["task"][:3] == ["a", "b", "c"] and assign["policy"][:3] == [0, 1, 1]
    resumed = MetricsTables(tmp_path, names, resume_iteration=2)
    resumed.add_e_step(2, 200, np.zeros((2, 3)), np.array([0, 0, 0]))
    again = pq.read_table(tmp_path / "assignments.parquet").to_pydict()
    assert again["iteration"] == [0] * 3 + [1] * 3 + [2] * 3 and again["policy"][-3:] == [0, 0, 0]


def test_m_steps_table_holds_each_learners_report_and_resumes_with_the_m_steps_the_checkpoint_holds(tmp_path):
    from emcluster_dist.types import TrainResult

    def report(it, p):
        return TrainResult(p, 50 + p, 3, -1.5 * it - p, 0.25, {"updates": 40.0}, warmed_again=7 * (it == 1))

    t = MetricsTables(tmp_path, ("a",), resume_iteration=None)
    for it in range(3):
        t.add_m_step(it, 100 * (it + 1), [report(it, 0), report(it, 1)])
    table = pq.read_table(tmp_path / "m_steps.parquet").to_pydict()
    assert table["iteration"] == [0, 0, 1, 1, 2, 2] and table["policy"] == [0, 1] * 3
    assert table["env_steps"] == [100, 100, 200, 200, 300, 300] and table["steps"][:2] == [50, 51]
    assert table["episode_return"][2:4] == [-1.5, -2.5] and table["episodes"] == [3] * 6
    assert table["updates"] == [40.0] * 6 and table["warmed_again"] == [0, 0, 7, 7, 0, 0]
    assert "wall_s" not in table                       # a function of config and seed: no seconds
    # a checkpoint at iteration 2 holds M-steps 0 and 1: M-step 2 is trained again and written once
    resumed = MetricsTables(tmp_path, ("a",), resume_iteration=2)
    resumed.add_m_step(2, 300, [report(2, 0), report(2, 1)])
    assert pq.read_table(tmp_path / "m_steps.parquet").to_pydict() == table


def test_soft_weights_table_and_tensorboard_tags(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from emcluster_dist import config as C
    from emcluster_dist.observe.observer import RunObserver

    from conftest import CONFIGS

    cfg = C.load(CONFIGS / "chain.yaml", ["em.assignment=soft", "observe.progress_interval_s=1000"])
    names = ("a", "b", "c")
    observer = RunObserver(cfg, tmp_path, names, 2, None)
    w = np.array([[0.7, 0.5, 0.1], [0.3, 0.5, 0.9]])
    for it in range(2):
        observer.record(it, LoopState(env_steps=10 * it), "em/weight", w)
    observer.close()
    table = pq.read_table(tmp_path / "metrics" / "soft_weights.parquet").to_pydict()
    assert table["iteration"] == [0] * 6 + [1] * 6 and table["task"][:3] == ["a", "b", "c"]
    assert table["policy"][:6] == [0, 0, 0, 1, 1, 1] and table["weight"][:6] == [0.7, 0.5, 0.1, 0.3, 0.5, 0.9]
    tb = EventAccumulator(str(tmp_path / "tb"))
    tb.Reload()
    assert [e.value for e in tb.Scalars("em/weight/policy_1/c")] == pytest.approx([0.9, 0.9])
    resumed = MetricsTables(tmp_path / "metrics", names, resume_iteration=1)
    resumed.add_record(1, 10, "em/weight", w)
    assert pq.read_table(tmp_path / "metrics" / "soft_weights.parquet").to_pydict()["iteration"] == [0] * 6 + [1] * 6


def test_e_steps_table_and_tensorboard_count_the_evaluation_steps_spent_and_saved(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from emcluster_dist import config as C
    from emcluster_dist.observe.observer import RunObserver
    from emcluster_dist.types import EvalCost

    from conftest import CONFIGS

    cfg = C.load(CONFIGS / "chain.yaml", ["em.e_step=racing", "observe.progress_interval_s=1000"])
    names = ("a", "b")
    observer = RunObserver(cfg, tmp_path, names, 2, None)
    returns = np.array([[1.0, 0.0], [0.0, 2.0]])
    for it, cost in enumerate([EvalCost(40, 40), EvalCost(10, 40)]):
        observer.e_step(it, LoopState(env_steps=10 * it, eval_steps=40 + 10 * it), returns, np.array([0, 1]), 0.1, cost)
    observer.close()
    table = pq.read_table(tmp_path / "metrics" / "e_steps.parquet").to_pydict()
    assert table["eval_steps"] == [40, 50] and table["eval_steps_spent"] == [40, 10]
    assert table["eval_steps_full"] == [40, 40] and table["eval_saved_share"] == [0.0, 0.75]
    tb = EventAccumulator(str(tmp_path / "tb"))
    tb.Reload()
    assert [e.value for e in tb.Scalars("em/eval_saved_share")] == pytest.approx([0.0, 0.75])
    assert [e.value for e in tb.Scalars("em/eval_steps_spent")] == [40, 10]
    # an older table without the new columns resumes with nulls in them
    pq.write_table(pa.table({"iteration": [0, 1], "env_steps": [0, 10], "eval_steps": [40, 80],
                             "live_policies": [2, 2]}), tmp_path / "metrics" / "e_steps.parquet")
    resumed = MetricsTables(tmp_path / "metrics", names, resume_iteration=1)
    resumed.add_e_step(1, 10, returns, np.array([0, 1]), 50, EvalCost(10, 40))
    table = pq.read_table(tmp_path / "metrics" / "e_steps.parquet").to_pydict()
    assert table["eval_steps"] == [40, 50] and table["eval_saved_share"] == [None, 0.75]


def test_assignment_image_marks_the_assigned_cells():
    img = assignment_image(np.array([[1.0, 0.0], [0.0, 2.0]]), np.array([0, 1]), cell=2)
    assert img.shape == (4, 4, 3) and img.dtype == np.uint8
    assert img[0, 0, 1] > img[0, 0, 0] and img[2, 2, 1] > img[2, 2, 0]    # green where assigned
    assert img[0, 2, 0] == img[0, 2, 1]                                   # grey elsewhere


def test_the_event_writer_writes_what_torchs_summary_writer_writes_and_purges_the_same_steps(tmp_path):
    """observe/tensorboard.EventWriter (no torch import) against torch.utils.tensorboard.SummaryWriter:
    the same scalars and pictures read back, and a second writer with purge_step hides the same
    events (a resume's uncovered iterations)."""
    import subprocess
    import sys

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    from torch.utils.tensorboard import SummaryWriter

    from emcluster_dist.observe.tensorboard import EventWriter

    picture = assignment_image(np.array([[1.0, np.nan], [0.5, 2.0]]), np.array([0, 1]))

    def write(make, logdir):
        first = make(logdir, None)
        for step in range(0, 100, 10):
            first.add_scalar("eval/mean_return", step / 3, step)
            first.add_image("em/assignment", picture, step, dataformats="HWC")
        first.flush()
        first.close()
        # a resume starts in a later second than its run's files: TensorBoard orders a directory's files
        # by name (the second, then a per-process counter, whose 9 -> 10 sorts wrongly within one second)
        time.sleep(1.05)
        again = make(logdir, 50)            # a resume from the checkpoint at step 50
        for step in (50, 60):
            again.add_scalar("eval/mean_return", -step, step)
        again.close()
        acc = EventAccumulator(str(logdir), size_guidance={"scalars": 0, "images": 0})
        acc.Reload()
        return ([(e.step, e.value) for e in acc.Scalars("eval/mean_return")],
                [(e.step, e.width, e.height, e.encoded_image_string) for e in acc.Images("em/assignment")])

    ours = write(lambda d, purge: EventWriter(d, purge_step=purge), tmp_path / "ours")
    torchs = write(lambda d, purge: SummaryWriter(str(d), purge_step=purge), tmp_path / "torch")
    assert ours == torchs
    assert [s for s, _ in ours[0]] == [0, 10, 20, 30, 40, 50, 60] and len(ours[1]) == 5
    code = "import sys; from emcluster_dist.observe.tensorboard import EventWriter; print('torch' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], capture_output=True, text=True).stdout.strip() == "False"


def test_run_dir_is_refused_when_it_holds_anything_but_an_unstarted_run(tmp_path):
    from emcluster_dist import config as C
    from emcluster_dist.config import ConfigError
    from emcluster_dist.observe.run_dir import prepare

    cfg = C.load(None)
    run = tmp_path / "run"
    prepare(run, cfg, resume=False)
    prepare(run, cfg, resume=False)                   # only our own config.yaml: never started, reusable
    with pytest.raises(ConfigError, match="already holds a run"):
        prepare(run, C.load(None, ["seed=1"]), resume=False)
    (run / "metrics").mkdir()
    with pytest.raises(ConfigError, match="already holds a run"):
        prepare(run, cfg, resume=False)
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(ConfigError, match="already holds a run"):
        prepare(mine, cfg, resume=False)
    assert (mine / "notes.txt").read_text() == "keep me"
    with pytest.raises(ConfigError, match="seed: is 1 but the run .* used 0"):
        prepare(run, C.load(None, ["seed=1"]), resume=True)
    prepare(run, C.load(None, ["runtime.evaluators=1", "em.iterations=500"]), resume=True)  # may change
    with pytest.raises(ConfigError, match="em.steps_per_m_step"):
        prepare(run, C.load(None, ["em.steps_per_m_step=10"]), resume=True)


def test_the_console_line_shows_the_rate_since_the_line_before(monkeypatch):
    import io

    from emcluster_dist.observe import progress

    clock = iter([0.0, 100.0, 110.0])
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    out = io.StringIO()
    line = progress.Progress(3, 1, 0.0, out)
    for env_steps in (0, 1000, 2000):              # 10 steps/s over the first 100 s, then 100 steps/s
        line.update(0, env_steps, 0.0, np.zeros(1, np.int64), force=True)
    assert [ln.split("  ")[2] for ln in out.getvalue().splitlines()] == ["0 steps/s", "10 steps/s", "100 steps/s"]


def test_the_console_line_says_the_time_left_from_this_sessions_iterations(monkeypatch):
    import io

    from emcluster_dist.observe import progress

    clock = iter([0.0, 0.0, 60.0, 600.0, 4000.0])
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    out = io.StringIO()
    line = progress.Progress(10, 1, 0.0, out)          # a run resumed at iteration 4 of 10
    for iteration in (4, 4, 5, 6, 10):
        line.update(iteration, 0, 0.0, np.zeros(1, np.int64), force=True)
    # 60 s an iteration (5 left: 5m 00s), then 300 s an iteration (4 left: 20m 00s), then done
    assert [ln.split("  ")[3] for ln in out.getvalue().splitlines()] == ["ETA -", "ETA -", "ETA 5m 00s",
                                                                         "ETA 20m 00s", "ETA 0s"]
    assert [progress.duration(s) for s in (45, 3725, 183_600)] == ["45s", "1h 02m", "2d 03h"]


def test_a_full_disk_while_writing_the_tables_is_one_error_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    import emcluster_dist.observe.files as files
    from emcluster_dist.observe.files import WriteError

    names = ("a", "b", "c")
    t = MetricsTables(tmp_path, names, resume_iteration=0)
    t.add_e_step(0, 0, np.zeros((2, 3)), np.array([0, 1, 0]), 0, EvalCost(0, 0))
    before = (tmp_path / "returns.parquet").read_bytes()

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "fsync", full)
    with pytest.raises(WriteError, match=r"could not write .*returns.parquet \(No space left on device\); the file "
                                         "as it was before is intact"):
        t.add_e_step(1, 10, np.ones((2, 3)), np.array([1, 1, 0]), 0, EvalCost(0, 0))
    monkeypatch.undo()
    assert not list(tmp_path.glob(".*.tmp")) and (tmp_path / "returns.parquet").read_bytes() == before
