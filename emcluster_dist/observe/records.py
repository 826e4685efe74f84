"""Run records: what docs/results.md's tables and pictures are printed from, kept in the repository.

A finished run's record is its resolved config, its summary and its metrics tables (config.yaml,
summary.json, metrics/*.parquet): everything `emcluster analyse`, `emcluster plot` and a sweep's
table read, and a few hundred kB at most. Checkpoints, replays and TensorBoard files stay in the run
directory. A results run can span sessions whose `runs/` does not survive (each machine's processes
and files end with it), so `make results-*` sweeps (`--records`) restore the kept records into
`runs/results` first (a sweep does not run again a run that has its summary.json) and keep each run's
record as soon as it finishes. By hand:

    emcluster records save runs/results docs/records      # finished runs' records, new or changed
    emcluster records restore docs/records runs/results   # records whose run directory is not there
"""
from __future__ import annotations

from pathlib import Path

from emcluster_dist.observe.files import write_bytes_atomic
from emcluster_dist.types import UsageError

RECORD_FILES = ("config.yaml", "summary.json")


def record_files(run_dir: Path) -> list[Path]:
    """The files of a finished run's record, relative to its directory (config, summary, metrics tables)."""
    metrics = sorted(p.relative_to(run_dir) for p in (run_dir / "metrics").glob("*.parquet"))
    return [Path(name) for name in RECORD_FILES] + metrics


def finished_runs(root: Path) -> list[Path]:
    """Every finished run directory under `root` (one with summary.json and config.yaml), sorted."""
    return sorted(p.parent for p in Path(root).rglob("summary.json") if (p.parent / "config.yaml").is_file())


def keep(src_run: Path, dst_run: Path) -> bool:
    """Copy finished run `src_run`'s record into `dst_run`; True when a file changed. summary.json goes
    last, so a copy stopped half-way leaves no summary behind and is not taken for a finished run."""
    files = record_files(src_run)
    changed = False
    for rel in sorted(files, key=lambda p: p.name == "summary.json"):
        data, dst = (src_run / rel).read_bytes(), dst_run / rel
        if not dst.is_file() or dst.read_bytes() != data:
            write_bytes_atomic(dst, data)
            changed = True
    return changed


def save(runs_root: Path, records_root: Path) -> tuple[int, int]:
    """Keep the record of every finished run under `runs_root` in `records_root`, at the same relative
    path; (records kept, of them new or changed). An unfinished run is left out."""
    runs_root, records_root = Path(runs_root), Path(records_root)
    if not runs_root.is_dir():
        raise UsageError(f"{runs_root}: no such directory")
    runs = finished_runs(runs_root)
    changed = sum(keep(run, records_root / run.relative_to(runs_root)) for run in runs)
    return len(runs), changed


def restore(records_root: Path, runs_root: Path) -> tuple[int, list[Path]]:
    """Copy each kept record whose run directory is missing from `runs_root`; (restored, the run
    directories left as they were because they exist unfinished: a run under way there is its own)."""
    records_root, runs_root = Path(records_root), Path(runs_root)
    if not records_root.is_dir():
        raise UsageError(f"{records_root}: no such directory")
    restored, left = 0, []
    for record in finished_runs(records_root):
        dst = runs_root / record.relative_to(records_root)
        if (dst / "summary.json").is_file():
            continue
        if dst.exists() and any(dst.iterdir()):
            left.append(dst)
            continue
        keep(record, dst)
        restored += 1
    return restored, left
