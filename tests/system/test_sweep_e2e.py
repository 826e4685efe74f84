"""`emcluster sweep`: every (strategy, seed) run on Ray, concurrently, into its own run directory,
then one table of curves; a stopped sweep continues; bad input is one line."""

import pytest


@pytest.mark.slow
def test_ctrl_c_or_sigterm_ends_a_sweep_within_seconds_keeping_its_runs_checkpoints(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    from conftest import ROOT

    def as_at_a_terminal():
        # A shell's background job (`make test &`, as a CI script may start the suite) ignores SIGINT, and
        # a Python started with SIGINT ignored installs no KeyboardInterrupt for it: the sweep would not
        # see the Ctrl-C that this test stands for.
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    for sig, code in ((signal.SIGINT, 130), (signal.SIGTERM, 143)):
        out = tmp_path / sig.name
        proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "sweep", "corner_grid", "--seeds", "2",
                                 "--strategies", "em", "--set", "em.iterations=2000", "--set", "runtime.evaluators=1",
                                 "--set", "runtime.num_cpus=2", "--out", str(out)], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=as_at_a_terminal)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not all(list((out / f"em-seed{k}" / "checkpoints").glob("iter_*"))
                                                       for k in (0, 1)):
            time.sleep(0.1)
        sent = time.monotonic()
        proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            # not left running past the test (2,000 iterations): SIGTERM takes its local Ray with it
            proc.send_signal(signal.SIGTERM)
            try:
                _, err = proc.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                _, err = proc.communicate()
            pytest.fail(f"{sig.name}: no exit within 120 s; {err[-2000:]}")
        took = time.monotonic() - sent
        assert proc.returncode == code, err[-2000:]
        # docs/fault-tolerance.md: the runs are ended at once, then at most 30 s for their threads (a
        # loaded 2-core machine has taken 20.3 s)
        assert took < 40, f"{sig.name}: {took:.1f} s to stop"
        assert "interrupted" in err or "SIGTERM" in err
        for k in (0, 1):
            checkpoints = out / f"em-seed{k}" / "checkpoints"
            assert list(checkpoints.glob("iter_*")) and not list(checkpoints.glob(".tmp-*"))
        assert "Traceback" not in err, err[-2000:]
