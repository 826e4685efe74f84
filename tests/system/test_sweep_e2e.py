"""`emcluster sweep` stopped as a user stops it: Ctrl-C ends every run within seconds, each keeping
its checkpoints (SIGTERM: tests/full/test_sweep_full.py)."""

import signal

import pytest

from conftest import stop_a_sweep



@pytest.mark.slow
def test_ctrl_c_ends_a_sweep_within_seconds_keeping_its_runs_checkpoints(tmp_path):
    stop_a_sweep(tmp_path, signal.SIGINT, 130)
