"""Custom Prometheus metrics through `ray.util.metrics` (glossary: docs/metrics.md).

The driver records them; the metrics agent of the driver's node exports them
on its metrics port (`ray start --metrics-export-port`), where Prometheus
scrapes them (deploy/prometheus/prometheus.yml). Ray prefixes custom metric
names with `ray_` on export and adds `_total` to counters, so
`emcluster_env_steps` is scraped as `ray_emcluster_env_steps`. Every metric
carries a `run` tag, the run's id (observe/run_dir.run_id: the run directory's
name and a random suffix, kept across resumes), so that runs sharing a cluster
stay apart, two seeds of one config and the runs of a sweep included; and a
`config` tag, the config's name, to select a config's runs together.
"""
from __future__ import annotations

import re
import threading

import numpy as np
from ray.util import metrics

from emcluster_dist.em.e_step import live_policies
from emcluster_dist.types import EvalCost, TrainResult

_NAME = re.compile(r"^[a-zA-Z_:][a-zA-Z0-9_:]*$")    # what Prometheus accepts (Ray drops others)


def _checked(name: str) -> str:
    if not _NAME.match(name):
        raise ValueError(f"not a valid Prometheus metric name: {name!r}")
    return name


class _HeldGauge:
    """A gauge whose values are set again every `RayMetrics.refresh_s` until the run ends. Ray 2.61's
    metrics agent drops a gauge value not re-reported within two export intervals (a few seconds):
    measured with a real Prometheus, every gauge of a run vanished from the scrape a few seconds after
    its last E-step or M-step, so an Atari job's panels would be empty for most of each iteration."""

    def __init__(self, gauge: metrics.Gauge, held: dict, lock: threading.Lock):
        self.gauge, self._held, self._lock = gauge, held, lock

    def set(self, value: float, tags: dict | None = None) -> None:
        key = (id(self), tuple(sorted((tags or {}).items())))
        with self._lock:
            self._held[key] = (self.gauge, value, tags)
            self.gauge.set(value, tags=tags)


class RayMetrics:
    """An observer sink (observe.observer.RunObserver's `sinks`) and the failure budget's listener."""

    refresh_s = 2.0

    def __init__(self, run: str, task_names: tuple[str, ...], *, config: str, iterations: int):
        self.task_names = task_names
        self._steps: dict[int, int] = {}
        self._held: dict = {}
        self._lock = threading.Lock()
        self._closed = threading.Event()
        threading.Thread(target=self._refresh, daemon=True, name="metrics-refresh").start()

        def gauge(name: str, doc: str, *tags: str) -> _HeldGauge:
            g = metrics.Gauge(_checked(name), doc, tag_keys=("run", "config", *tags))
            g.set_default_tags({"run": run, "config": config})
            return _HeldGauge(g, self._held, self._lock)

        def counter(name: str, doc: str, *tags: str) -> metrics.Counter:
            c = metrics.Counter(_checked(name), doc, tag_keys=("run", "config", *tags))
            c.set_default_tags({"run": run, "config": config})
            return c

        self.iteration = gauge("emcluster_iteration", "EM iterations completed")
        # what the run's last iteration will be: a run whose series vanish short of it did not finish
        # (the EmclusterRunVanished alert)
        self.planned = gauge("emcluster_planned_iterations", "EM iterations the run is to complete (em.iterations)")
        self.planned.set(iterations)
        self.env_steps = gauge("emcluster_env_steps", "training env steps of a policy so far (this driver)", "policy")
        self.env_steps_per_s = gauge("emcluster_env_steps_per_second",
                                     "env steps per second of a policy's last M-step", "policy")
        self.updates_per_s = gauge("emcluster_updates_per_second",
                                   "gradient (or table) updates per second of a policy's last M-step", "policy")
        self.replay_size = gauge("emcluster_replay_size", "transitions (frames for Atari) a policy's replay holds",
                                 "policy")
        self.e_step_s = gauge("emcluster_e_step_seconds", "wall time of the last E-step")
        self.m_step_s = gauge("emcluster_m_step_seconds", "wall time of the last M-step")
        self.task_return = gauge("emcluster_task_return",
                                 "greedy return of the policy a task is assigned to, at the last E-step", "task")
        self.task_policy = gauge("emcluster_task_policy", "the policy a task is assigned to, at the last E-step",
                                 "task")
        self.clusters = gauge("emcluster_clusters", "policies holding at least one task, at the last E-step")
        self.eval_saved = gauge("emcluster_eval_saved_share",
                                "share of the full E-step's evaluation steps the last E-step did not play (em.e_step racing)")
        self.live = gauge("emcluster_live_policies", "policies scored at the last E-step (em.n_policies auto: not retired)")
        self.stalled_s = gauge("emcluster_learner_stalled_seconds",
                               "seconds a learner's running M-step has gone without progress (0 between M-steps)",
                               "policy")
        self.failures = counter("emcluster_actor_failures", "actor failures (deaths, hangs)", "actor")
        self.restarts = counter("emcluster_actor_restarts", "actors replaced after a failure", "actor")

    def e_step(self, iteration: int, loop, returns: np.ndarray, assignment: np.ndarray, wall_s: float,
               cost: EvalCost) -> None:
        self.iteration.set(iteration)
        self.e_step_s.set(wall_s)
        self.eval_saved.set(cost.saved)
        assigned = returns[assignment, np.arange(len(assignment))]
        for t, name in enumerate(self.task_names):
            if np.isfinite(assigned[t]):
                self.task_return.set(float(assigned[t]), tags={"task": name})
            self.task_policy.set(int(assignment[t]), tags={"task": name})
        self.clusters.set(len(set(assignment.tolist())))
        self.live.set(live_policies(returns))

    def m_step(self, iteration: int, loop, results: list[TrainResult], wall_s: float) -> None:
        self.m_step_s.set(wall_s)
        for r in results:
            tags = {"policy": str(r.policy)}
            self._steps[r.policy] = self._steps.get(r.policy, 0) + r.env_steps
            self.env_steps.set(self._steps[r.policy], tags=tags)
            if r.wall_s > 0:
                self.env_steps_per_s.set(r.env_steps / r.wall_s, tags=tags)
                self.updates_per_s.set(r.metrics.get("updates", 0.0) / r.wall_s, tags=tags)
            if "replay_size" in r.metrics:
                self.replay_size.set(r.metrics["replay_size"], tags=tags)

    def stalled(self, policy: int, seconds: float) -> None:
        """The M-step watch's poll (runtime.faults.StallWatch): seconds without progress."""
        self.stalled_s.set(seconds, tags={"policy": str(policy)})

    def _refresh(self) -> None:
        while not self._closed.wait(self.refresh_s):
            with self._lock:
                for gauge, value, tags in self._held.values():
                    gauge.set(value, tags=tags)

    def close(self) -> None:
        """The run ended: its gauges are no longer re-reported (they leave the scrape shortly after)."""
        self._closed.set()

    def failure(self, actor: str, recovered: bool) -> None:
        self.failures.inc(1, tags={"actor": actor})
        if recovered:
            self.restarts.inc(1, tags={"actor": actor})
