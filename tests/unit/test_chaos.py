"""The chaos soak's parts in-process (emcluster_dist/chaos.py, `emcluster soak`): its seeded plan, its
verdict, and its refusals. The soak itself: tests/full/test_chaos_soak.py."""

import json

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from emcluster_dist import chaos

from conftest import cli



def test_the_plan_is_drawn_from_the_seed_covers_every_kind_and_gives_each_fault_its_own_iteration():
    a, again, other = chaos.plan(0, 40, 13), chaos.plan(0, 40, 13), chaos.plan(1, 40, 13)
    assert [(f.at, f.what, f.kind) for f in a] == [(f.at, f.what, f.kind) for f in again]
    assert [(f.at, f.what, f.kind) for f in a] != [(f.at, f.what, f.kind) for f in other]
    kills = [f.kind for f in a if f.what == "kill"]
    assert len(kills) == 13 and all(kills.count(k) >= 3 for k in chaos.KINDS)
    assert sorted(f.kind for f in a if f.what == "hang") == sorted(chaos.KINDS)
    assert [f.what for f in a].count("sigterm") == 1
    ats = [f.at for f in a]
    assert ats == sorted(ats) and len(set(ats)) == len(ats) and 2 <= ats[0] and ats[-1] < 38
    with pytest.raises(ValueError, match="the soak needs at least 22 iterations for 18 faults, the config has 20"):
        chaos.plan(0, 20, 13)


def _fake_run(root, returns):
    (root / "metrics").mkdir(parents=True)
    (root / "summary.json").write_text(json.dumps({"mean_return": sum(returns), "iterations": 3,
                                                   "wall_time_s": len(str(root))}))
    pq.write_table(pa.table({"return": returns}), root / "metrics" / "returns.parquet")


def test_the_verdict_ignores_wall_time_and_names_any_table_or_summary_field_that_differs(tmp_path):
    soak = chaos.Soak("chaos_soak", tmp_path)
    (tmp_path / "disturbed.log").write_text("warning: x; recovering (failure 1 of 100 survivable)\n")
    _fake_run(tmp_path / "a", [1.0, 2.0])
    _fake_run(tmp_path / "same", [1.0, 2.0])
    _fake_run(tmp_path / "b", [1.0, 2.5])
    same = soak._compare(tmp_path / "a", tmp_path / "same")
    assert same["identical"] and same["failures_counted"] == 1 and "identical to the undisturbed" in same["line"]
    assert not same["passed"]          # no fault was injected: no hang found, no clean SIGTERM
    different = soak._compare(tmp_path / "a", tmp_path / "b")
    assert not different["identical"] and different["differs"] == ["mean_return", "metrics/returns.parquet"]
    assert "DIFFERENT from the undisturbed run's (mean_return, metrics/returns.parquet)" in different["line"]


def test_the_soak_refuses_a_used_directory_and_too_few_kills(tmp_path, capfd):
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / "f").write_text("")
    out = cli(capfd, "soak", "--out", tmp_path / "x")
    assert out.returncode == 2 and "exists and is not empty" in out.stderr and "Traceback" not in out.stderr
    out = cli(capfd, "soak", "--kills", "3", "--out", tmp_path / "y")
    assert out.returncode == 2 and "--kills: at least 4" in out.stderr
    out = cli(capfd, "soak", "--set", "em.iterations=10", "--out", tmp_path / "y")
    assert out.returncode == 2 and "the soak needs at least 22 iterations" in out.stderr
    out = cli(capfd, "soak", "corner_grid", "--out", tmp_path / "y")      # no replay, no collectors
    assert out.returncode == 2 and ("corner_grid: the soak needs replay.persist: true, runtime.collectors >= 1 "
                                    "(every actor kind") in out.stderr, out.stderr
    out = cli(capfd, "soak", "--set", "runtime.collector_order=arrival", "--out", tmp_path / "y")
    assert out.returncode == 2 and "the soak needs runtime.collector_order: fixed (" in out.stderr, out.stderr
