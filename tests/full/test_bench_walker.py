"""`emcluster bench walker`: both sides (this system's TD3 on Ray and Stable-Baselines3's) to one
picture, and a stopped comparison continues where it was."""

import pytest

from conftest import deadline_s



@pytest.mark.ray
@pytest.mark.slow
def test_bench_walker_runs_both_sides_to_one_picture_and_continues_where_it_stopped(tmp_path):
    """`emcluster bench walker` at a toy budget: this system's TD3 on Ray (a subprocess) and
    Stable-Baselines3's, a curve point per T_M each, one picture; run again, it finds both finished
    and trains nothing more. SB3 writes its logger into the output, not the system's temp directory."""
    import json
    import os
    import subprocess
    import sys

    from conftest import ROOT

    import shutil
    import tempfile
    from pathlib import Path

    out = tmp_path / "walker"
    tmp = Path(tempfile.mkdtemp(prefix="w", dir="/tmp"))       # short: Ray's socket paths live under it
    args = [sys.executable, "-m", "emcluster_dist", "bench", "walker", "walker_stock", "--steps", "1000",
            "--out", str(out), *[x for kv in ("em.steps_per_m_step=1000", "algorithm.warmup_steps=500",
                                             "algorithm.hidden=[32,32]", "em.eval_episodes=1",
                                             "tasks.eval_max_steps=200", "runtime.num_cpus=2")
                                 for x in ("--set", kv)]]
    env = {**os.environ, "TMPDIR": str(tmp), "PYTHONUNBUFFERED": "1"}
    first = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=deadline_s(400))
    assert first.returncode == 0, first.stderr[-3000:]
    curve = json.loads((out / "sb3" / "curve.json").read_text())
    assert [s for s, _ in curve] == [1000]
    assert "at the budget: emcluster_dist" in first.stdout and (out / "walker.png").stat().st_size > 10_000
    assert json.loads((out / "emcluster" / "summary.json").read_text())["env_steps"] >= 1000
    assert not list(tmp.glob("SB3-*"))
    shutil.rmtree(tmp, ignore_errors=True)
    again = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, timeout=deadline_s(200))
    assert again.returncode == 0, again.stderr[-3000:]
    assert "sb3: continuing from 1,000 steps" in again.stdout and " sb3: " not in again.stdout.split("continuing")[1]
