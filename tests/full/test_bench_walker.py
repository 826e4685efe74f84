"""`emcluster bench walker`: this system's TD3 on Ray and Stable-Baselines3's to one picture, one side
at a time on machines whose runs/ does not survive (each side's record kept as it finishes and
restored on the next), and a finished comparison run again trains nothing."""

import pytest

from conftest import deadline_s



@pytest.mark.ray
@pytest.mark.slow
def test_bench_walker_runs_each_side_apart_keeps_their_records_and_joins_them_on_another_machine(tmp_path):
    """At a toy budget: this system's side alone (a subprocess on Ray) keeps its record and says it
    waits for the other; on a second output directory (another machine: the first one's runs are
    gone), the SB3 side restores that record, trains, and prints the table, how each side was made and
    the picture; run again, it finds both finished and trains nothing. SB3 writes its logger into the
    output, not the system's temp directory."""
    import json
    import os
    import shutil
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    from conftest import ROOT

    records = tmp_path / "records"
    tmp = Path(tempfile.mkdtemp(prefix="w", dir="/tmp"))       # short: Ray's socket paths live under it
    sets = [x for kv in ("em.steps_per_m_step=1000", "algorithm.warmup_steps=500", "algorithm.hidden=[32,32]",
                         "em.eval_episodes=1", "tasks.eval_max_steps=200", "runtime.num_cpus=2")
            for x in ("--set", kv)]
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}

    def bench(out, side, timeout=400):
        got = subprocess.run([sys.executable, "-m", "emcluster_dist", "bench", "walker", "walker_stock", "--steps",
                              "1000", "--out", str(tmp_path / out), "--records", str(records), "--side", side,
                              "--paired-starts", "2", *sets],
                             cwd=ROOT, env=env, capture_output=True, text=True, timeout=deadline_s(timeout))
        assert got.returncode == 0, got.stderr[-3000:]
        return got.stdout

    ours = bench("first", "emcluster")
    assert "the sb3 side is not finished yet (--side sb3 runs it)" in ours and "at the budget" not in ours
    assert json.loads((records / "emcluster" / "summary.json").read_text())["env_steps"] >= 1000
    assert not (tmp_path / "first" / "sb3").exists() and not (records / "sb3").exists()

    theirs = bench("second", "sb3")
    assert "restored the finished emcluster side" in theirs and not (tmp_path / "second" / "emcluster.log").exists()
    curve = json.loads((records / "sb3" / "curve.json").read_text())
    assert [s for s, _ in curve] == [1000] and curve == json.loads((tmp_path / "second" / "sb3" / "curve.json").read_text())
    assert json.loads((records / "sb3" / "made.json").read_text())["continued_at"] == []
    assert "at the budget: emcluster_dist" in theirs and (tmp_path / "second" / "walker.png").stat().st_size > 10_000
    assert "how each was made: emcluster_dist uninterrupted; Stable-Baselines3 uninterrupted" in theirs
    # both sides scored on the same 2 fixed start states at the budget (a third of 1,000 rounds to it)
    assert "both sides on the same 2 fixed start states, greedy, float32:" in theirs
    for side in ("emcluster", "sb3"):
        paired = json.loads((records / side / "paired.json").read_text())
        assert list(paired) == ["1000"] and len(paired["1000"]["returns"]) == 2
    assert not list(tmp.glob("SB3-*"))
    shutil.rmtree(tmp, ignore_errors=True)

    again = bench("second", "both", timeout=200)
    assert "sb3: finished at 1,000 steps" in again and "mean return" not in again
    assert "at the budget: emcluster_dist" in again and "both sides on the same 2 fixed start states" in again
