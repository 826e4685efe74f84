"""`emcluster sweep` on the shared local Ray: every (strategy, seed) run concurrently into its own run
directory, then one table of curves; a run past --run-timeout is ended, reported and continued by
the next sweep."""

import io

import pyarrow.parquet as pq
import pytest

from conftest import CONFIGS, deadline_s


CHAIN = ["em.iterations=3", "runtime.evaluators=1", "observe.tensorboard=false"]


@pytest.mark.slow
def test_a_sweep_runs_every_combination_concurrently_and_writes_one_table(ray_local, tmp_path, monkeypatch):
    import json
    import threading

    from emcluster_dist import sweep
    from emcluster_dist.runtime import metrics

    exported, lock, made = [], threading.Lock(), metrics.RayMetrics.__init__

    def spy(self, run, task_names, *, config, iterations):
        with lock:
            exported.append((run, config, iterations))
        made(self, run, task_names, config=config, iterations=iterations)

    monkeypatch.setattr(metrics.RayMetrics, "__init__", spy)
    out, kept = io.StringIO(), tmp_path / "kept"
    result = sweep.run(str(CONFIGS / "chain.yaml"), CHAIN, ["em", "single"], 2, tmp_path, parallel=2, stream=out,
                       records=kept)
    assert result["runs"] == ["em-seed0", "em-seed1", "single-seed0", "single-seed1"] and not result["failed"]
    # each run exports its Prometheus metrics, tagged with its own run id (run.json) and the config's name
    ids = {json.loads((tmp_path / n / "run.json").read_text())["run_id"] for n in result["runs"]}
    assert sorted(exported) == sorted((rid, "chain", 3) for rid in ids) and len(ids) == 4
    text = out.getvalue()
    assert "4 runs (em, single x 2 seeds), 2 at a time" in text and "final mean return (95% CI)" in text
    import re

    # each finished run's line says how many are done, the time so far and the time left
    ends = re.findall(r"\((\d)/4, \d+ s(, ETA [^)]+)?\)", text)
    assert [n for n, _ in ends] == ["1", "2", "3", "4"] and all(eta for _, eta in ends[:3]) and not ends[3][1]
    em_row = next(line for line in text.splitlines() if line.startswith("em "))
    assert em_row.split()[1] == "2" and em_row.endswith("/2")    # 2 seeds; steps to 95% of the chain's optima
    for name in ("em-seed0", "em-seed1", "single-seed0", "single-seed1"):
        assert (tmp_path / name / "summary.json").exists()
        log = (tmp_path / "logs" / f"{name}.log").read_text()     # the run's progress lines, to follow it
        assert "iter 0/3 " in log and "iter 3/3 " in log, log
    table = pq.read_table(result["curves"])
    assert table.num_rows == 4 * 4 * 10 and set(table.column("strategy").to_pylist()) == {"em", "single"}
    # the same sweep again: every run is finished, nothing runs twice, the table is the same
    again = sweep.run(str(CONFIGS / "chain.yaml"), CHAIN, ["em", "single"], 2, tmp_path, parallel=2,
                      stream=io.StringIO())
    assert pq.read_table(again["curves"]).equals(table)
    # a new session without the runs: their kept records are restored and nothing runs (no checkpoints)
    assert sorted(p.name for p in kept.iterdir()) == ["em-seed0", "em-seed1", "single-seed0", "single-seed1"]
    log = io.StringIO()
    fresh = sweep.run(str(CONFIGS / "chain.yaml"), CHAIN, ["em", "single"], 2, tmp_path / "fresh", parallel=2,
                      stream=log, records=kept)
    assert "4 finished runs restored from" in log.getvalue()
    assert not list((tmp_path / "fresh").glob("*/checkpoints")) and not list((tmp_path / "fresh").glob("*/tb"))
    assert pq.read_table(fresh["curves"]).equals(table)
    # records made with another config are not taken as this sweep's runs: refused in one line, before
    # any run starts, nothing written over (where it ran may differ: runtime.*, observe.*, faults.*)
    from emcluster_dist.types import UsageError

    with pytest.raises(UsageError, match=r"^sweep: em-seed0 is finished \(restored from .*kept/em-seed0\) but "
                       r"was made with another config: em\.held_out_episodes: is 5 but the run in .* used None; move it"):
        sweep.run(str(CONFIGS / "chain.yaml"), [*CHAIN, "em.held_out_episodes=5"], ["em", "single"], 2,
                  tmp_path / "other", parallel=2, stream=io.StringIO(), records=kept)
    assert not list((tmp_path / "other").glob("*/checkpoints"))
    moved = sweep.run(str(CONFIGS / "chain.yaml"), [*CHAIN, "runtime.evaluators=2"], ["em", "single"], 2,
                      tmp_path / "fresh", parallel=2, stream=io.StringIO(), records=kept)
    assert pq.read_table(moved["curves"]).equals(table)


@pytest.mark.slow
def test_a_run_past_run_timeout_is_ended_reported_and_continued_by_the_next_sweep(ray_local, tmp_path):
    import json
    import time

    from emcluster_dist import sweep

    grid = ["em.iterations=60", "runtime.evaluators=1", "observe.tensorboard=false"]
    out = io.StringIO()
    start = time.monotonic()
    result = sweep.run(str(CONFIGS / "corner_grid.yaml"), grid, ["em"], 1, tmp_path, stream=out, run_timeout_s=4)
    assert time.monotonic() - start < deadline_s(60)
    assert result["runs"] == [] and [name for name, _ in result["failed"]] == ["em-seed0"]
    assert "em-seed0 FAILED: ran past --run-timeout 4 s; its last checkpoint is kept" in out.getvalue()
    run_dir = tmp_path / "em-seed0"
    assert not (run_dir / "summary.json").exists() and list((run_dir / "checkpoints").glob("iter_*"))
    assert not list((run_dir / "checkpoints").glob(".tmp-*"))
    # the same sweep again, unbounded: the run continues from its checkpoint and finishes
    again = sweep.run(str(CONFIGS / "corner_grid.yaml"), grid, ["em"], 1, tmp_path, stream=io.StringIO())
    assert again["runs"] == ["em-seed0"] and json.loads((run_dir / "summary.json").read_text())["iterations"] == 60


