"""Loading a config and running it: what `emcluster train`, `emcluster sweep` and the benchmarks
share. The CLI parses and prints; this module checks a config, connects to Ray, starts the
workers and runs the loop into a run directory."""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

from emcluster_dist import config as config_mod
from emcluster_dist.algorithms import IncompatibleTasks, make_algorithm
from emcluster_dist.config import Config, ConfigError
from emcluster_dist.config.rules import ONLINE, inexact_resume
from emcluster_dist.driver import Driver
from emcluster_dist.em import rules as em_rules
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import LoopState


def load_config(path: str | None, overrides: list[str], address: str | None = None) -> tuple[Config, object]:
    """Load and check a config and its task set, before anything starts."""
    overrides = list(overrides or [])
    if address is not None:
        overrides.append(f"runtime.address={json.dumps(address)}")
    cfg = config_mod.load(path, overrides)
    task_set = make_task_set(cfg.tasks)
    try:
        make_algorithm(cfg.algorithm, task_set)
    except IncompatibleTasks as e:
        raise ConfigError(f"algorithm.kind: {e} (tasks.kind is {cfg.tasks.kind})") from None
    n_tasks, n = len(task_set.names), cfg.em.n_policies
    if cfg.em.strategy in ("em", "random_fixed") and n not in ("auto", "grow") and n > n_tasks:
        # Policies past the task count can never all hold a task: each that wins none trains on all of
        # them, a copy of the single policy at the cost of a learner (and its replay) per copy. (Under
        # n_policies auto the loop retires such policies itself.)
        raise ConfigError(f"em.n_policies: {n} policies for {n_tasks} tasks; at most {n_tasks} can each hold a "
                          f"task, so use at most {n_tasks} (em.strategy per_task gives one per task)")
    if cfg.observe.wandb.mode != "off" and importlib.util.find_spec("wandb") is None:
        raise ConfigError(f"observe.wandb.mode: {cfg.observe.wandb.mode} needs the wandb package: "
                          "pip install 'emcluster_dist[wandb]' (or observe.wandb.mode=off)")
    return cfg, task_set


def replay_segments_of(cfg: Config, run_dir: Path | None):
    """With replay.persist, where each policy's replay puts its segments (RUN_DIR/replay/policy_NNN), for
    RayWorkers; None without it."""
    if not cfg.replay.persist:
        return None
    if run_dir is None:
        raise ValueError("replay.persist needs a run directory for the replay segments")
    from emcluster_dist.observe.replay_segments import segment_files_in

    return segment_files_in(run_dir)


def start_workers(cfg: Config, task_set, n_policies: int, run_dir: Path | None = None, stream=None):
    """Check the memory, connect to Ray and create the actors: where a run of the CLI starts the runtime."""
    from emcluster_dist.learner import replay_spec
    from emcluster_dist.runtime import cluster, placement
    from emcluster_dist.runtime.ray_workers import RayWorkers

    spec = replay_spec(cfg, task_set)
    if spec is not None and cfg.runtime.address is None:       # a cluster's nodes are judged once joined
        cluster.check_replay_memory(spec.nbytes, n_policies)
    segments = replay_segments_of(cfg, run_dir)
    print(f"starting Ray: {placement.layout(cfg, n_policies, 0.0, 0.0, 0.0).describe()}", file=stream or sys.stdout)
    cluster.connect(cfg.runtime)
    workers = RayWorkers(cfg, placement.plan(cfg, n_policies), replay_segments=segments)
    if cfg.algorithm.kind not in ONLINE:
        print(f"acting: {acting_text(workers.acting())}", file=stream or sys.stdout)
    return workers


def acting_text(by_role: dict[str, list]) -> str:
    """'float32 on 2 evaluators, 4 learners (auto: the CPU has no amx_bf16 or avx512_bf16)': the actors'
    acting precisions (precision.Choice per actor, by role), grouped by choice."""
    groups: dict = {}
    for role, choices in by_role.items():
        for c in choices:
            counts = groups.setdefault(c, {})
            counts[role] = counts.get(role, 0) + 1
    return "; ".join(f"{c.dtype} on " + ", ".join(f"{k} {role}{'s' if k > 1 else ''}" for role, k in counts.items())
                     + f" ({c.why})" for c, counts in groups.items())


def stop_workers(workers, interrupted: bool = False) -> None:
    """Kill the run's actors and leave Ray. After Ctrl-C or SIGTERM the actors are killed inside
    their calls, and what their processes print while dying (at times a native stack trace from
    Ray's force exit) is not shown: the stop was asked for, and Ray's session logs keep it."""
    from emcluster_dist.runtime import cluster

    if interrupted:
        cluster.mute_worker_output()
    if workers is not None:
        workers.close()
    cluster.shutdown()


def train(cfg: Config, task_set, run_dir: Path, resume: bool, stream=None, workers=None, announce=None) -> dict:
    """One run, from config to summary.json. `workers` defaults to Ray actors. `announce()` is called
    once the run directory is held and checked and the workers are placed (the CLI's lines about the
    run: a refusal before it is one line alone)."""
    stream = sys.stdout if stream is None else stream
    from emcluster_dist.observe.run_dir import RunLock, check

    run_dir = Path(run_dir)
    check(run_dir, cfg, resume)                    # before anything is written (the lock creates the directory)
    lock = RunLock(run_dir)
    try:
        return _train_locked(cfg, task_set, run_dir, resume, stream, workers, announce)
    finally:
        lock.release()


def _train_locked(cfg: Config, task_set, run_dir: Path, resume: bool, stream, workers, announce=None) -> dict:
    from emcluster_dist.observe.checkpoints import CheckpointStore
    from emcluster_dist.observe.observer import RunObserver
    from emcluster_dist.observe.run_dir import prepare, run_id

    checkpoint = None
    if resume:
        store = CheckpointStore(run_dir / "checkpoints")
        store.remove_unfinished()
        checkpoint = store.latest(warn=lambda m: print(m, file=sys.stderr))
        if checkpoint is not None and checkpoint.loop.iteration > cfg.em.iterations:
            raise ConfigError(f"em.iterations: {cfg.em.iterations} is fewer than the {checkpoint.loop.iteration} "
                              f"iterations {checkpoint.path.name} of {run_dir} has done; resume with at least "
                              f"em.iterations={checkpoint.loop.iteration}")
    prepare(run_dir, cfg, resume)
    n_policies = em_rules.policies_of(cfg.em, len(task_set.names))
    for line in em_rules.warnings(cfg.em):
        print(f"warning: {line}", file=sys.stderr)
    inexact = inexact_resume(cfg)
    if inexact:
        print(f"warning: a resume of this run will not reproduce it uninterrupted: {'; '.join(inexact)}",
              file=sys.stderr)
    if resume:
        if checkpoint is None:
            print(f"no checkpoint in {run_dir}; starting from iteration 0", file=stream)
        else:
            print(f"resuming {run_dir} from {checkpoint.path.name} "
                  f"(iteration {checkpoint.loop.iteration}, {checkpoint.loop.env_steps:,} env steps)", file=stream)
            # the summary says how the run was made (Driver.summary: exact, resumes)
            checkpoint.loop.resumes.append({"iteration": checkpoint.loop.iteration, "exact": not inexact,
                                            "why": "; ".join(inexact)})
    own_workers = workers is None
    observer = None
    sinks = []
    if cfg.observe.callbacks:       # users' code: made (and refused in one line) before Ray starts
        from emcluster_dist.callbacks import CallbackSink, load

        sinks.append(CallbackSink(load(cfg.observe.callbacks), task_set.names))
    interrupted = False
    try:
        if own_workers:
            workers = start_workers(cfg, task_set, n_policies, run_dir, stream)
        if announce is not None:     # the run is placed: every refusal before this was one line alone
            announce()
        if checkpoint is not None:
            workers.set_states(checkpoint.states)
        # on Ray (this driver's own workers, or a sweep's): Prometheus metrics through ray.util.metrics
        if own_workers or hasattr(workers, "stall_listener"):
            from emcluster_dist.runtime.metrics import RayMetrics

            rid = run_id(run_dir)
            metrics = RayMetrics(rid, task_set.names, config=cfg.name, iterations=cfg.em.iterations)
            sinks.append(metrics)
            print(f"metrics: run={rid} config={cfg.name} (the tags of its Prometheus series)", file=stream)
            workers.budget.listener = metrics.failure
            workers.stall_listener = metrics.stalled
        observer = RunObserver(cfg, run_dir, task_set.names, n_policies,
                               checkpoint.loop if checkpoint else None, stream=stream, sinks=sinks)
        driver = Driver(cfg, task_set.names, workers, observer)
        return driver.run(checkpoint.loop if checkpoint else LoopState())
    except KeyboardInterrupt:              # Ctrl-C, or SIGTERM (stopping.Terminated)
        interrupted = True
        raise
    finally:
        if observer is not None:
            observer.close()
        for sink in sinks:
            sink.close()
        if own_workers:
            stop_workers(workers, interrupted)
