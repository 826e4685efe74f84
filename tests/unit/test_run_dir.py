"""One run, one driver: the run directory's lock and the resume edges, refused before anything is
written (in-process; two real drivers: tests/system/test_run_lock_e2e.py)."""

import numpy as np

from emcluster_dist import config as C
from emcluster_dist.observe.checkpoints import CheckpointStore
from emcluster_dist.observe.run_dir import RunLock, prepare
from emcluster_dist.types import LoopState, PolicyState

from conftest import cli, CONFIGS, one_error_line


GRID = CONFIGS / "corner_grid.yaml"


def test_a_second_driver_on_a_locked_run_is_refused_naming_the_holder(tmp_path, capfd):
    run = tmp_path / "run"
    prepare(run, C.load(GRID), resume=False)
    lock = RunLock(run)                                  # this process is the driver holding it
    try:
        before = (run / "config.yaml").read_bytes()
        line = one_error_line(cli(capfd, "train", GRID, "--run-dir", run, "--resume"))
        assert f"--run-dir {run}: another driver holds this run (pid " in line and "stop it first" in line
        assert (run / "config.yaml").read_bytes() == before
    finally:
        lock.release()
    again = RunLock(run)                                 # released: the next driver gets it
    again.release()


def test_resume_on_a_path_that_does_not_exist_is_refused_and_creates_nothing(tmp_path, capfd):
    missing = tmp_path / "typo"
    line = one_error_line(cli(capfd, "train", GRID, "--run-dir", missing, "--resume"))
    assert f"--resume: {missing} does not exist" in line and not missing.exists()


def checkpointed_run(run, iteration, iterations=10):
    """A run directory as a run leaves it after `iteration` iterations (its config and a checkpoint)."""
    cfg = C.load(GRID, [f"em.iterations={iterations}"])
    prepare(run, cfg, resume=False)
    rng = np.random.default_rng(0)
    loop = LoopState(iteration=iteration, env_steps=iteration * 2000, eval_steps=0, eval_steps_full=0,
                     wall_time_s=1.0, returns=[rng.random((4, 12)) for _ in range(iteration)],
                     assignments=[rng.integers(0, 4, 12) for _ in range(iteration)])
    CheckpointStore(run / "checkpoints").save(loop, [PolicyState({"q": np.zeros((49, 4))}, {"steps": 0})] * 4)


def test_resume_with_checkpoints_but_no_config_is_refused_and_writes_no_config(tmp_path, capfd):
    run = tmp_path / "run"
    checkpointed_run(run, 5)
    (run / "config.yaml").unlink()
    line = one_error_line(cli(capfd, "train", GRID, "--run-dir", run, "--resume"))
    assert f"--resume: {run} holds no run (no config.yaml)" in line
    assert not (run / "config.yaml").exists()


def test_resume_with_fewer_iterations_than_the_checkpoint_has_done_is_refused(tmp_path, capfd):
    run = tmp_path / "run"
    checkpointed_run(run, 5)
    before = (run / "config.yaml").read_bytes()
    line = one_error_line(cli(capfd, "train", GRID, "--run-dir", run, "--resume", "--set", "em.iterations=3",
                                    ))
    assert "em.iterations: 3 is fewer than the 5 iterations iter_000005" in line
    assert (run / "config.yaml").read_bytes() == before and not (run / "metrics").exists()


def test_a_run_dir_that_is_a_file_is_refused(tmp_path, capfd):
    path = tmp_path / "a_file"
    path.write_text("not a run")
    for extra in ([], ["--resume"]):
        line = one_error_line(cli(capfd, "train", GRID, "--run-dir", path, *extra))
        assert f"--run-dir {path}: is a file, not a directory" in line
    assert path.read_text() == "not a run"


def test_a_new_run_directory_and_its_lock_are_private_to_the_user(tmp_path):
    run = tmp_path / "run"
    prepare(run, C.load(GRID), resume=False)
    lock = RunLock(run)
    try:
        assert run.stat().st_mode & 0o777 == 0o700
        assert (run / ".driver.lock").stat().st_mode & 0o777 == 0o600
    finally:
        lock.release()


def test_a_run_id_is_made_once_per_run_directory_kept_across_resumes_and_unique(tmp_path):
    """run.json's id (the `run` tag of the run's Prometheus series): the directory's name and a random
    suffix, written by prepare, read back on a resume; two directories of one name differ; a directory
    holding only its config and id is still a run that never started."""
    from emcluster_dist.observe.run_dir import run_id

    cfg = C.load(GRID)
    prepare(tmp_path / "a" / "em-seed0", cfg, resume=False)
    first = run_id(tmp_path / "a" / "em-seed0")
    assert first.startswith("em-seed0-") and len(first) == len("em-seed0-") + 6
    prepare(tmp_path / "a" / "em-seed0", cfg, resume=True)
    assert run_id(tmp_path / "a" / "em-seed0") == first
    prepare(tmp_path / "b" / "em-seed0", cfg, resume=False)
    assert run_id(tmp_path / "b" / "em-seed0") != first
    prepare(tmp_path / "a" / "em-seed0", cfg, resume=False)     # unstarted: config.yaml and run.json only
    assert run_id(tmp_path / "a" / "em-seed0") == first


def test_a_run_directory_that_cannot_be_made_is_refused_in_one_line_and_says_nothing_else(tmp_path, capfd):
    """A --run-dir under a file (or in a directory the user cannot write) is one line, exit 2: not a
    traceback, and not the run's own lines (its directory, its sizes) before the refusal."""
    blocker = tmp_path / "file"
    blocker.write_text("kept")
    line = one_error_line(cli(capfd, "train", GRID, "--run-dir", blocker / "run"))
    assert line == (f"emcluster: error: --run-dir {blocker / 'run'}: cannot be made or written there "
                    f"(Not a directory: {blocker / 'run'})")
    assert blocker.read_text() == "kept"


def test_a_resume_may_change_where_it_runs_and_the_held_out_score_but_not_what_an_iteration_computes(tmp_path):
    from emcluster_dist.config import ConfigError
    from emcluster_dist.observe.run_dir import FINISHED_CHANGES, RESUMABLE_CHANGES, check, first_difference

    run = tmp_path / "run"
    prepare(run, C.load(GRID), resume=False)
    check(run, C.load(GRID, ["em.held_out_episodes=10", "runtime.evaluators=3", "em.iterations=300"]), resume=True)
    try:
        check(run, C.load(GRID, ["em.eval_episodes=5"]), resume=True)
    except ConfigError as e:
        assert str(e) == f"em.eval_episodes: is 5 but the run in {run} used 3; resume with the same config"
    else:
        raise AssertionError("a changed E-step budget resumed")
    # a finished run stands for its config only: its held-out score and its iterations count there
    assert first_difference(run, C.load(GRID, ["runtime.evaluators=3"]), FINISHED_CHANGES) is None
    assert first_difference(run, C.load(GRID, ["em.held_out_episodes=10"]), FINISHED_CHANGES).startswith(
        "em.held_out_episodes: is 10 but")
    assert first_difference(run, C.load(GRID, ["em.held_out_episodes=10"]), RESUMABLE_CHANGES) is None
