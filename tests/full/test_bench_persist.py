"""`emcluster bench persist`: the exact-resume defaults' cost, every setting measured side by side."""

import re

import pytest

from conftest import CONFIGS, emcluster


@pytest.mark.ray
@pytest.mark.slow
def test_bench_persist_measures_each_setting_and_the_bytes_a_step_takes_on_disk():
    """On the pendulum (no collectors: two settings) at a toy budget: a rate per setting and repeat,
    each setting's rate over `off`'s, and the disk's bytes per step: a ring replay's transition of 3
    observation values and 1 action is 4 x (2 x 3 + 1 + 1) + 3 = 35 bytes, plus each segment's Arrow
    framing."""
    out = emcluster("bench", "persist", CONFIGS / "pendulum.yaml", "--steps", "300", "--repeats", "2",
                    "--set", "tasks.lengths=[1.0]", "--set", "algorithm.warmup_steps=200",
                    "--set", "algorithm.batch_size=32", "--set", "tasks.train_max_steps=100",
                    "--set", "tasks.eval_max_steps=50", timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert [line.split(":")[0].strip() for line in lines if line.startswith("  repeat")] == ["repeat 0", "repeat 1"]
    (off,) = [line for line in lines if line.lstrip().startswith("off (")]
    (exact,) = [line for line in lines if line.lstrip().startswith("exact (")]
    assert "1.000 of off" in off and re.search(r"\d+\.\d{3} of off; then \d+\.\d{3} s waiting for the disk", exact)
    (disk,) = [line for line in lines if line.startswith("disk: ")]
    per_step = float(disk.split()[1])
    assert 35 <= per_step < 60, disk
