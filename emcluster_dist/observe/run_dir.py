"""The run directory: config.yaml, run.json (its id), tb/, metrics/, checkpoints/, summary.json."""
from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path

import yaml

from emcluster_dist.config import Config, ConfigError, from_dict, to_dict
from emcluster_dist.observe.files import write_bytes_atomic, write_json_atomic

# What may differ between a run and its resume: where it runs, what it writes, what it survives, how many
# iterations it runs in all (a resume can extend a finished run), what the held-out score after the last
# E-step plays. Not what an iteration computes.
RESUMABLE_CHANGES = ("runtime.", "observe.", "faults.", "em.iterations", "em.held_out_episodes")
# What may differ between a finished run and the config a sweep would run it with, for the sweep to
# take it as that run (its summary, curves and held-out score): where it ran, what it wrote, what it
# survived (whether its replay was written to disk: a run's summary says whether each resume was exact).
FINISHED_CHANGES = ("runtime.", "observe.", "faults.", "replay.persist", "replay.segment_rows")


def default_run_dir(cfg: Config, root: Path = Path("runs")) -> Path:
    return root / f"{cfg.name}-{time.strftime('%Y%m%d-%H%M%S')}"


def flatten(d: dict, prefix: str = "") -> dict:
    """A nested mapping as one level of dotted keys."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        out.update(flatten(v, key + ".") if isinstance(v, dict) else {key: v})
    return out


LOCK = ".driver.lock"
RUN_ID = "run.json"


def check(run_dir: Path, cfg: Config, resume: bool) -> None:
    """Refuse what `prepare` must not write over, writing nothing: a `run_dir` that is a file; for a
    new run, a directory that already holds a run; for a resume, a directory that holds no run (no
    config.yaml: a mistyped path, or checkpoints whose config is gone) or whose config computes
    something else than `cfg` (naming the first differing field)."""
    saved = run_dir / "config.yaml"
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"--run-dir {run_dir}: is a file, not a directory")
    resolved = yaml.safe_dump(to_dict(cfg), sort_keys=False).encode()
    if resume and not saved.is_file():
        what = "does not exist" if not run_dir.exists() else "holds no run (no config.yaml)"
        raise ConfigError(f"--resume: {run_dir} {what}; check the path, or start a new run without --resume")
    if resume:
        difference = first_difference(run_dir, cfg, RESUMABLE_CHANGES)
        if difference:
            raise ConfigError(f"{difference}; resume with the same config")
    elif run_dir.exists() and not _unstarted(run_dir, resolved):
        raise ConfigError(f"--run-dir {run_dir}: already holds a run; pass --resume to continue it "
                          "or choose another directory")


def first_difference(run_dir: Path, cfg: Config, allowed: tuple[str, ...]) -> str | None:
    """The first field, outside the `allowed` prefixes, in which `cfg` differs from the config saved
    in `run_dir`, said as "KEY: is NEW but the run in RUN_DIR used OLD"; None where they agree.
    runtime.eval_batch sizes the E-step's batches, and so its scores, as does the evaluator count
    under eval_batch pool: they count even where runtime.* is allowed."""
    saved = run_dir / "config.yaml"
    try:
        old = to_dict(from_dict(yaml.safe_load(saved.read_text())))
    except ConfigError as e:
        raise ConfigError(f"{saved}: the saved config is invalid ({e})") from None
    a, b = flatten(old), flatten(to_dict(cfg))
    pool = a.get("runtime.eval_batch") == "pool" or b.get("runtime.eval_batch") == "pool"
    for key in sorted(set(a) | set(b)):
        if key.startswith(allowed) and not (key == "runtime.eval_batch" or (pool and key == "runtime.evaluators")):
            continue
        if a.get(key) != b.get(key):
            return f"{key}: is {b.get(key)!r} but the run in {run_dir} used {a.get(key)!r}"
    return None


def prepare(run_dir: Path, cfg: Config, resume: bool) -> None:
    """Create `run_dir` for a new run, or check that `cfg` matches the run being resumed (`check`), then
    write its config.yaml."""
    check(run_dir, cfg, resume)
    run_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    write_bytes_atomic(run_dir / "config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False).encode())
    run_id(run_dir)


def run_id(run_dir: Path) -> str:
    """The run's id, made once (its directory's name and 6 random hex digits, in run.json) and kept
    across resumes: the `run` tag of its Prometheus metrics, unique among the runs that share a
    cluster (two seeds of one config, a sweep's runs, a rerun in a directory of the same name)."""
    import secrets

    path = run_dir / RUN_ID
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        return str(json.loads(path.read_text())["run_id"])
    made = f"{run_dir.name}-{secrets.token_hex(3)}"
    write_json_atomic(path, {"run_id": made})
    return made


def _unstarted(run_dir: Path, resolved: bytes) -> bool:
    """Empty, or holding only this very config: a run that never started (e.g. Ray was unreachable)."""
    entries = [e for e in run_dir.iterdir() if e.name not in (LOCK, RUN_ID)]
    return not entries or (len(entries) == 1 and entries[0].name == "config.yaml"
                           and entries[0].read_bytes() == resolved)


class RunLocked(ConfigError):
    """Another driver holds the run directory."""


class RunLock:
    """The driver's hold on its run directory (an exclusive flock on `.driver.lock`, which names the
    holder): a second driver on the same directory is refused with one line. The kernel releases it
    when the holder's process ends, however it ends (kill -9 included). Needs a file system with
    working flock (local disks and most network file systems; not every NFS setup)."""

    def __init__(self, run_dir: Path):
        import fcntl
        import os
        import socket

        self.path = run_dir / LOCK
        try:
            run_dir.mkdir(parents=True, exist_ok=True, mode=0o700)      # private to the user: configs, weights, logs
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        except OSError as e:        # a path under a file, a read-only directory, a full disk
            raise ConfigError(f"--run-dir {run_dir}: cannot be made or written there "
                              f"({e.strerror or e}{': ' + e.filename if e.filename else ''})") from None
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(self._fd, 400, 0).decode(errors="replace").strip() or "a process"
            os.close(self._fd)
            raise RunLocked(f"--run-dir {run_dir}: another driver holds this run ({holder}); stop it first, "
                            "or choose another directory") from None
        os.ftruncate(self._fd, 0)
        os.pwrite(self._fd, f"pid {os.getpid()} on {socket.gethostname()}, since "
                            f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode(), 0)

    def release(self) -> None:
        import os

        if self._fd is not None:
            os.close(self._fd)       # closing the descriptor drops the flock
            self._fd = None


def write_summary(run_dir: Path, summary: dict) -> None:
    write_json_atomic(run_dir / "summary.json", summary)


def held_out_means(run_dirs, key: str = "held_out_mean") -> dict[str, float]:
    """Per finished run directory (by name) whose summary has it: the held-out mean return (the final
    assignment on fresh start states, after the last E-step), or the summary's other held-out mean
    `key`: `held_out_<tag>_mean`, the normalised score's (RunObserver.finish, Atari and MinAtar)."""
    out = {}
    for d in map(Path, run_dirs):
        path = d / "summary.json"
        if path.exists():
            held = json.loads(path.read_text()).get(key)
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


@contextlib.contextmanager
def shared_probe(run_dir: Path):
    """A file, new in `run_dir` (made if need be) for as long as the block runs, for workers on other
    nodes to look for (runtime.faults.replays_see): one that does not see it has no view of the run
    directory."""
    import uuid

    Path(run_dir).mkdir(parents=True, exist_ok=True)
    probe = Path(run_dir) / f".shared-{uuid.uuid4().hex}"
    probe.touch()
    try:
        yield probe
    finally:
        probe.unlink(missing_ok=True)
