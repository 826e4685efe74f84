"""A run killed with SIGKILL and resumed, as a user runs it: the gate's case (tabular Q on Ray); the
TD3 and IQN-on-Atari variants with the shipped replay defaults, and the overlapped schedule, are in
tests/full/test_resume_variants.py."""

from conftest import CONFIGS, kill_9_and_resume



def test_resume_after_kill_9_continues_with_no_duplicate_or_missing_step(tmp_path):
    kill_9_and_resume(tmp_path, CONFIGS / "corner_grid.yaml",
                      ["--set", "em.iterations=15", "--set", "runtime.num_cpus=2"], kill_after=5,
                      straight_in_process=True)
