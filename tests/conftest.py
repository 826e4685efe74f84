from __future__ import annotations

import copy
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from emcluster_dist import config as config_mod
from emcluster_dist.driver import Driver, build_strategy
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"


class RecordingObserver:
    """Keeps what the driver reports, writes nothing."""

    def __init__(self):
        self.e_steps, self.m_steps, self.checkpoints, self.summary = [], [], [], None
        self.saved = {}

    def e_step(self, iteration, loop, returns, assignment, wall_s):
        self.e_steps.append((iteration, loop.env_steps, returns.copy(), assignment.copy()))

    def m_step(self, iteration, loop, results, wall_s):
        self.m_steps.append((iteration, results))

    def checkpoint(self, loop, states):
        self.checkpoints.append(loop.iteration)
        self.saved[loop.iteration] = (copy.deepcopy(loop), copy.deepcopy(states))

    def finish(self, summary):
        self.summary = summary


def run_inline(path, *overrides):
    """A whole run in-process: (summary, observer, task_set, workers)."""
    cfg = config_mod.load(path, list(overrides))
    task_set = make_task_set(cfg.tasks)
    workers = InlineWorkers(cfg, build_strategy(cfg, len(task_set.names)).n_policies)
    observer = RecordingObserver()
    summary = Driver(cfg, task_set.names, workers, observer).run()
    return summary, observer, task_set, workers


def _summary_of(args) -> dict:
    return run_inline(*args)[0]


def run_inline_many(runs: list[tuple]) -> list[dict]:
    """The summaries of several in-process runs, each `(path, *overrides)`, two at a time in fresh
    processes: an in-process run uses one core, and these machines have two."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_summary_of, runs))


def exported_names() -> set[str]:
    """The series names RayMetrics exports, as scraped: Ray's `ray_` prefix, `_total` on counters."""
    import re

    source = (ROOT / "emcluster_dist" / "runtime" / "metrics.py").read_text()
    gauges = re.findall(r'gauge\("(emcluster_[a-z_]+)"', source)
    counters = re.findall(r'counter\("(emcluster_[a-z_]+)"', source)
    assert len(gauges) >= 10 and len(counters) == 2
    return {f"ray_{g}" for g in gauges} | {f"ray_{c}_total" for c in counters}


def optimal(task_set) -> np.ndarray:
    return np.array([task_set.optimal_return(t) for t in range(len(task_set.names))])


def emcluster(*args, timeout=300, cwd=ROOT):
    """Run the CLI as a user does, in a subprocess."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run([sys.executable, "-m", "emcluster_dist", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="session")
def ray_local():
    """One real 2-CPU local Ray instance shared by the in-process Ray tests."""
    import ray

    ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()
