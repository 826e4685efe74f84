"""emcluster records: finished runs' records kept in the repository and restored into a runs directory."""

import io
from pathlib import Path

from emcluster_dist import config as C
from emcluster_dist.runner import train
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set

from conftest import CONFIGS, emcluster, one_error_line



def _run(run_dir: Path, seed: int, iterations: int = 3) -> None:
    cfg = C.load(CONFIGS / "chain.yaml", [f"em.iterations={iterations}", f"seed={seed}"])
    train(cfg, make_task_set(cfg.tasks), run_dir, resume=False, stream=io.StringIO(), workers=InlineWorkers(cfg, 2))


def _files(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_records_keep_finished_runs_only_and_restore_what_analyse_and_a_sweep_read(tmp_path):
    runs, kept = tmp_path / "runs", tmp_path / "repo" / "records"
    for seed in (0, 1):
        _run(runs / "chain" / f"em-seed{seed}", seed)
    _run(runs / "chain" / "em-seed2", 2)
    (runs / "chain" / "em-seed2" / "summary.json").unlink()           # unfinished: no summary yet
    seeds_before = emcluster("analyse", "seeds", *sorted((runs / "chain").glob("em-seed[01]")))
    assert seeds_before.returncode == 0, seeds_before.stderr

    saved = emcluster("records", "save", runs, kept)
    assert saved.returncode == 0, saved.stderr
    assert "2 finished runs under" in saved.stdout and "(2 new or changed)" in saved.stdout
    record = kept / "chain" / "em-seed0"
    assert sorted(_files(record)) == ["config.yaml", "metrics/assignments.parquet", "metrics/e_steps.parquet",
                                      "metrics/m_steps.parquet", "metrics/returns.parquet", "summary.json"]
    assert not (kept / "chain" / "em-seed2").exists()
    for name, data in _files(record).items():                      # byte for byte the run's own files
        assert (runs / "chain" / "em-seed0" / name).read_bytes() == data
    assert "(0 new or changed)" in emcluster("records", "save", runs, kept).stdout

    # a new session: runs/ is gone but for a run under way there, which is left as it is
    fresh = tmp_path / "fresh"
    (fresh / "chain" / "em-seed1").mkdir(parents=True)
    (fresh / "chain" / "em-seed1" / "config.yaml").write_text("under way\n")
    restored = emcluster("records", "restore", kept, fresh)
    assert restored.returncode == 0, restored.stderr
    assert "1 finished run restored" in restored.stdout and "em-seed1 is there unfinished" in restored.stdout
    assert (fresh / "chain" / "em-seed1" / "config.yaml").read_text() == "under way\n"
    assert _files(fresh / "chain" / "em-seed0") == _files(record)

    (fresh / "chain" / "em-seed1" / "config.yaml").unlink()
    (fresh / "chain" / "em-seed1").rmdir()
    assert "1 finished run restored" in emcluster("records", "restore", kept, fresh).stdout
    assert "0 finished runs restored" in emcluster("records", "restore", kept, fresh).stdout
    seeds_after = emcluster("analyse", "seeds", *sorted((fresh / "chain").glob("em-seed[01]")))
    assert seeds_after.returncode == 0, seeds_after.stderr
    assert seeds_after.stdout == seeds_before.stdout


def test_records_usage_errors_are_one_line_with_exit_code_2(tmp_path):
    for args in (("save", tmp_path / "missing", tmp_path / "kept"), ("restore", tmp_path / "missing", tmp_path),
                 ("keep", tmp_path, tmp_path)):
        result = emcluster("records", *args)
        assert result.returncode == 2, args
        one_error_line(result)
    assert not (tmp_path / "kept").exists()
