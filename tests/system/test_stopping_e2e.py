"""SIGTERM (docker stop, a pod's deletion, a spot node's notice) stops a run as cleanly as Ctrl-C:
exit 143, one resume line, no temporary files and no Ray left, and the run resumes."""

import time

import pytest

from emcluster_dist import procs

from conftest import CONFIGS, deadline_s, driver, emcluster, read_until, session_left, sigterm


GRID = CONFIGS / "corner_grid.yaml"


@pytest.mark.ray
@pytest.mark.slow
def test_sigterm_stops_a_run_with_143_one_resume_line_no_temporary_files_and_no_ray_left(tmp_path):
    run = tmp_path / "run"
    with driver("train", GRID, "--run-dir", run, "--set", "em.iterations=300", "--set", "runtime.num_cpus=2") as proc:
        deadline = time.time() + deadline_s(180)
        while time.time() < deadline and len(list((run / "checkpoints").glob("iter_*"))) < 3:
            time.sleep(0.05)
        assert len(list((run / "checkpoints").glob("iter_*"))) >= 3, "no 3 checkpoints in 180 s"
        assert len(procs.in_session(proc.pid)) > 3                       # the driver and its local Ray
        err, took = sigterm(proc, 90)
    assert proc.returncode == 143, err[-3000:]
    assert took < deadline_s(60)
    assert "Traceback" not in err and "Aborted" not in err, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert last.startswith("stopped by SIGTERM; continue with: emcluster train ") and last.endswith("--resume"), last
    assert not list((run / "checkpoints").glob(".tmp-*"))
    assert session_left(proc) == [], "Ray processes of the run outlived it"
    done = max(int(p.name.split("_")[1]) for p in (run / "checkpoints").glob("iter_*"))
    again = emcluster("train", GRID, "--run-dir", run, "--resume", "--set", f"em.iterations={done + 1}",
                      "--set", "runtime.num_cpus=2")
    assert again.returncode == 0 and "resuming" in again.stdout, again.stderr[-2000:]


@pytest.mark.ray
@pytest.mark.parametrize("after_s", [0.3, 2.0])
def test_sigterm_while_ray_starts_is_the_same_one_line_and_143_with_no_ray_left(tmp_path, after_s):
    """SIGTERM while `ray.init` runs (a pod deleted as it starts): before Ray's own handler is in place
    and after it (which would exit 15 with nothing said), the stop is the one line and exit 143 within
    seconds, and none of the half-started local Ray is left."""
    run = tmp_path / "run"
    with driver("train", GRID, "--run-dir", run, "--set", "runtime.num_cpus=2") as proc:
        read_until(proc, "starting Ray: ", 60)
        time.sleep(after_s)              # inside ray.init: a local start takes a few seconds here
        err, took = sigterm(proc, 60)
    assert proc.returncode == 143, (proc.returncode, err[-3000:])
    assert took < deadline_s(20)
    assert "Traceback" not in err and "Aborted" not in err, err[-3000:]
    lines = [x for x in err.splitlines() if x.strip() and not x.startswith(("[", "(raylet)", "20"))]
    assert lines and lines[-1].startswith("stopped by SIGTERM; continue with: emcluster train "), err[-3000:]
    assert session_left(proc) == [], "processes of the half-started Ray outlived the driver"
