"""The run directory: config.yaml, tb/, metrics/, checkpoints/, summary.json."""
from __future__ import annotations

import json
import time
from pathlib import Path

import yaml

from emcluster_dist.config import Config, ConfigError, from_dict, to_dict
from emcluster_dist.observe.files import write_bytes_atomic, write_json_atomic

# What may differ between a run and its resume: where it runs, what it writes, what it survives, how many
# iterations it runs in all (a resume can extend a finished run). Not what an iteration computes.
RESUMABLE_CHANGES = ("runtime.", "observe.", "faults.", "em.iterations")


def default_run_dir(cfg: Config, root: Path = Path("runs")) -> Path:
    return root / f"{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"


def flatten(d: dict, prefix: str = "") -> dict:
    """A nested mapping as one level of dotted keys."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(flatten(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


def prepare(run_dir: Path, cfg: Config, resume: bool) -> None:
    """Create `run_dir` for a new run, or check that `cfg` matches the run being resumed.

    A new run refuses a directory that already holds a run, so nothing written
    is overwritten; a resume refuses a config whose computation differs from
    the saved one, naming the first differing field.
    """
    saved = run_dir / "config.yaml"
    resolved = yaml.safe_dump(to_dict(cfg), sort_keys=False).encode()
    if resume and saved.exists():
        try:
            old = to_dict(from_dict(yaml.safe_load(saved.read_text())))
        except ConfigError as e:
            raise ConfigError(f"{saved}: the saved config is invalid ({e})") from None
        a, b = flatten(old), flatten(to_dict(cfg))
        pool = a.get("runtime.eval_batch") == "pool" or b.get("runtime.eval_batch") == "pool"
        for key in sorted(set(a) | set(b)):
            # under runtime.eval_batch pool the evaluator count sizes the E-step's batches, and so its scores
            if key.startswith(RESUMABLE_CHANGES) and not (pool and key in ("runtime.evaluators", "runtime.eval_batch")):
                continue
            if a.get(key) != b.get(key):
                raise ConfigError(f"{key}: is {b.get(key)!r} but the run in {run_dir} used {a.get(key)!r}; "
                                  "resume with the same config")
    elif not resume and run_dir.exists() and not _unstarted(run_dir, resolved):
        raise ConfigError(f"--run-dir {run_dir}: already holds a run; pass --resume to continue it "
                          "or choose another directory")
    run_dir.mkdir(parents=True, exist_ok=True)
    write_bytes_atomic(saved, resolved)


def _unstarted(run_dir: Path, resolved: bytes) -> bool:
    """Empty, or holding only this very config: a run that never started (e.g. Ray was unreachable)."""
    entries = list(run_dir.iterdir())
    return not entries or (len(entries) == 1 and entries[0].name == "config.yaml"
                           and entries[0].read_bytes() == resolved)


def write_summary(run_dir: Path, summary: dict) -> None:
    write_json_atomic(run_dir / "summary.json", summary)


def held_out_means(run_dirs) -> dict[str, float]:
    """Per finished run directory (by name) whose summary has it: the held-out mean return (the final
    assignment on fresh start states, after the last E-step)."""
    out = {}
    for d in map(Path, run_dirs):
        path = d / "summary.json"
        if path.exists():
            held = json.loads(path.read_text()).get("held_out_mean")
            if held is not None:
                out[d.name] = float(held)
    return out


def optimal_returns(run_dirs) -> dict[str, dict[str, float]]:
    """Per run directory (by name) whose task set knows every task's optimal E-step return: task -> that
    return (the tabular task sets; others are left out)."""
    from emcluster_dist.tasks import make_task_set

    out = {}
    for d in map(Path, run_dirs):
        task_set = make_task_set(from_dict(yaml.safe_load((d / "config.yaml").read_text())).tasks)
        best = [task_set.optimal_return(t) for t in range(len(task_set.names))]
        if all(b is not None for b in best):
            out[d.name] = dict(zip(task_set.names, best))
    return out
