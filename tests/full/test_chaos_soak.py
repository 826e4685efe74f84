"""The chaos soak itself (`emcluster soak`): a run hurt by kills and hangs of every actor kind and a
SIGTERM of its driver ends identical to the same run undisturbed. Alone, after the rest of the suite
(make test-rest). Every fault of the shipped soak (13 kills, 4 hangs, the SIGTERM), over 26 of its
40 iterations: 2 quiet ones to start, 22 with the 18 faults, 2 to end (the quiet iterations between
faults prove nothing more: 256 s here against 291 s for all 40)."""

import json
import shutil

import pytest

from conftest import emcluster

ITERATIONS = 26      # the 18 faults drawn over iterations 2 to 23 (emcluster_dist/chaos.py, plan), 2 quiet at each end


@pytest.mark.ray
@pytest.mark.slow
@pytest.mark.timeout(1500)       # about 4 minutes alone; make test-full runs it alone, not beside the rest
def test_the_chaos_soak_survives_every_fault_and_ends_identical_to_the_undisturbed_run(tmp_path):
    out = emcluster("soak", "--set", f"em.iterations={ITERATIONS}", "--out", tmp_path / "soak", timeout=1400)
    assert (tmp_path / "soak" / "report.json").exists(), (out.returncode, out.stdout[-3000:], out.stderr[-3000:])
    report = json.loads((tmp_path / "soak" / "report.json").read_text())
    assert out.returncode == 0, (report["line"], out.stdout[-3000:])
    assert report["identical"] and report["iterations"] == ITERATIONS
    assert sum(report["kills"].values()) >= 12 and all(n >= 3 for n in report["kills"].values())
    assert report["kills_inside_a_call"] >= 6
    assert report["hangs"] == report["hangs_found"] == 4
    assert report["sigterm"]["exit"] == 143 and report["sigterm_clean"] and not report["unplanned_stops"]
    assert report["failures_counted"] >= 17          # every kill and hang counted once (and none missed)
    shutil.rmtree(tmp_path / "soak")
