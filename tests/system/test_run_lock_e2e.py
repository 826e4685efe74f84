"""One run, one driver: the run directory's lock and the resume edges, refused before anything is written."""

import subprocess
import sys
import time

import pytest

from conftest import CONFIGS, ROOT, deadline_s, emcluster, one_error_line


GRID = CONFIGS / "corner_grid.yaml"


@pytest.mark.ray
@pytest.mark.slow
def test_resuming_a_live_run_from_a_second_driver_is_refused_and_the_first_goes_on(tmp_path):
    run = tmp_path / "run"
    first = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", str(GRID), "--run-dir", str(run),
                              "--set", "em.iterations=15", "--set", "runtime.num_cpus=2"], cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + deadline_s(180)
        while time.time() < deadline and not list((run / "checkpoints").glob("iter_*")):
            time.sleep(0.1)
        assert list((run / "checkpoints").glob("iter_*")), "the first driver wrote no checkpoint in 180 s"
        line = one_error_line(emcluster("train", GRID, "--run-dir", run, "--resume", "--set", "em.iterations=15",
                                        "--set", "runtime.num_cpus=2", timeout=60))
        assert "another driver holds this run (pid " + str(first.pid) in line
        _, err = first.communicate(timeout=deadline_s(300))
        assert first.returncode == 0, err[-2000:]
    finally:
        first.kill()
    assert len(list((run / "tb").glob("events.*"))) == 1             # one driver wrote the events
    assert (run / "summary.json").exists()
