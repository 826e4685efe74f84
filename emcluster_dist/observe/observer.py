"""RunObserver: the driver's Observer, writing the run directory and the console."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from emcluster_dist.config import Config
from emcluster_dist.types import EvalCost, LoopState
from emcluster_dist.observe.checkpoints import CheckpointStore
from emcluster_dist.observe.progress import Progress
from emcluster_dist.observe.run_dir import write_summary
from emcluster_dist.observe.tables import MetricsTables
from emcluster_dist.types import PolicyState, TrainResult


class RunObserver:
    def __init__(self, cfg: Config, run_dir: Path, task_names: tuple[str, ...], n_policies: int,
                 resume_from: LoopState | None, stream=None, sinks: list | None = None):
        self.cfg = cfg
        self.run_dir = Path(run_dir)
        # more receivers of every E-step and M-step (runtime.metrics.RayMetrics: Prometheus)
        self.sinks = list(sinks or [])
        self.task_names = task_names
        resume_iteration = resume_from.iteration if resume_from else None
        self.tables = MetricsTables(self.run_dir / "metrics", task_names,
                                    resume_iteration if resume_iteration is not None else 0)
        self.checkpoints = CheckpointStore(self.run_dir / "checkpoints", cfg.observe.keep_checkpoints)
        self.tb = None
        self.wandb = None
        # normalised scores beside the raw ones, where the task set has reference scores (Atari, MinAtar)
        from emcluster_dist.tasks.scores import normaliser

        self.normalise = normaliser(cfg.tasks.kind)
        writers = []
        if cfg.observe.tensorboard:
            from emcluster_dist.observe.tensorboard import tensorboard_writer

            writers.append(tensorboard_writer(self.run_dir / "tb", resume_from.env_steps if resume_from else None))
        if cfg.observe.wandb.mode != "off":
            from emcluster_dist.config import to_dict
            from emcluster_dist.observe.wandb import WandbWriter

            self.wandb = WandbWriter(cfg.observe.wandb, self.run_dir, to_dict(cfg), resume=resume_from is not None,
                                     stream=stream)
            writers.append(self.wandb)
        if writers:                 # the same scalars and pictures to each (observe/tensorboard.py)
            from emcluster_dist.observe.tensorboard import ScalarSink

            self.tb = ScalarSink(writers, task_names, normalise=self.normalise,
                                 eval_steps=resume_from.eval_steps if resume_from else 0)
        self.progress = Progress(cfg.em.iterations, n_policies, cfg.observe.progress_interval_s,
                                 stream or sys.stdout)
        self._step = resume_from.env_steps if resume_from else 0
        self._previous = resume_from.assignments[-1] if resume_from and resume_from.assignments else None

    def e_step(self, iteration: int, loop: LoopState, returns: np.ndarray, assignment: np.ndarray,
               wall_s: float, cost: EvalCost) -> None:
        self._step = loop.env_steps
        changed = 0 if self._previous is None else int(np.sum(self._previous != assignment))
        self._previous = assignment
        self.tables.add_e_step(iteration, loop.env_steps, returns, assignment, loop.eval_steps, cost)
        if self.tb:
            self.tb.e_step(loop.env_steps, loop.eval_steps, returns, assignment, changed, wall_s, cost)
        for sink in self.sinks:
            sink.e_step(iteration, loop, returns, assignment, wall_s, cost)
        every = self.cfg.observe.plot_every
        if self.tb and every and iteration > 0 and (iteration % every == 0 or iteration == self.cfg.em.iterations):
            self._pictures(loop.env_steps)
        mean = float(np.mean(returns[assignment, np.arange(len(assignment))]))
        self.progress.update(iteration, loop.env_steps, mean, assignment,
                             force=iteration in (0, self.progress.total))

    def record(self, iteration: int, loop: LoopState, key: str, value) -> None:
        """An E-step rule's own metric (em/rules.py): a scalar, or a (n_policies, n_tasks) matrix; to
        TensorBoard under `key` and to the Parquet table of `key` (observe.tables.record_table)."""
        self.tables.add_record(iteration, loop.env_steps, key, value)
        if self.tb:
            self.tb.record(key, value, loop.env_steps)

    def split(self, iteration: int, loop: LoopState, event) -> None:
        """An event of a growing run's tree (em/grow.py): to metrics/splits.parquet, TensorBoard
        (em/policies, the live policies after it) and a console line."""
        self.tables.add_split(iteration, loop.env_steps, event)
        names = self.task_names

        def tasks(ts) -> str:
            return ", ".join(names[t] for t in ts) or "none"

        if event.kind == "split":
            line = (f"split at E-step {iteration}: policy {event.parent} on trial as two copies, policy {event.first} "
                    f"on {tasks(event.first_tasks)} and policy {event.second} on {tasks(event.second_tasks)}")
        else:
            line = (f"split of policy {event.parent} {event.kind} at E-step {iteration} (gain {event.gain:+.1%}): "
                    + (f"policies {event.first} ({tasks(event.first_tasks)}) and {event.second} "
                       f"({tasks(event.second_tasks)}) go on, {event.parent} stops" if event.kind == "kept" else
                       f"policy {event.parent} goes on, {event.first} and {event.second} stop"))
        self.progress.note(line)
        if self.tb:
            self.tb.record(f"em/split_{event.kind}", 1.0, loop.env_steps)

    def _pictures(self, step: int) -> None:
        """`emcluster plot`'s two pictures of this run so far, as TensorBoard images."""
        from emcluster_dist.observe import plots
        from emcluster_dist.observe.aggregate import curves_table

        curves = curves_table(self.cfg.em.strategy, self.cfg.seed, self.run_dir.name,
                              self.tables.returns.columns, self.tables.assignments.columns)
        self.tb.image("plots/learning_curve", plots.as_rgb(plots.learning_curves, curves), step)
        self.tb.image("plots/assignments", plots.as_rgb(plots.assignment_picture, curves, self.run_dir.name), step)

    def m_step(self, iteration: int, loop: LoopState, results: list[TrainResult], wall_s: float) -> None:
        self.tables.add_m_step(iteration, loop.env_steps, results)
        if self.tb:
            self.tb.m_step(self._step, results, wall_s)
        for sink in self.sinks:
            sink.m_step(iteration, loop, results, wall_s)

    def checkpoint(self, loop: LoopState, states: list[PolicyState]) -> None:
        self.checkpoints.save(loop, states)

    def finish(self, summary: dict) -> None:
        n = self.normalise
        if n is not None:       # normalised scores next to the raw ones: the selection's and the held-out
            for prefix, returns in (("", summary["returns"]), ("held_out_", summary["held_out_returns"])):
                scores = {name: n.score(name, r) for name, r in zip(summary["tasks"], returns)}
                scores = {name: v for name, v in scores.items() if v is not None}
                if scores:
                    summary[prefix + n.key] = scores
                    summary[f"{prefix}{n.tag}_mean"] = float(np.mean(list(scores.values())))
                    summary[f"{prefix}{n.tag}_median"] = float(np.median(list(scores.values())))
        write_summary(self.run_dir, summary)
        for sink in self.sinks:
            if hasattr(sink, "finish"):
                sink.finish(summary)
        if self.wandb is not None:
            self.wandb.summary({k: v for k, v in summary.items() if isinstance(v, (int, float, str, bool))})
        self.close()

    def close(self) -> None:
        self.progress.close()
        if self.tb:
            self.tb.close()
            self.tb = None
            self.wandb = None
