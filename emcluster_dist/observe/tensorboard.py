"""The run's scalars and pictures with namespaced tags (glossary: docs/metrics.md), written to
TensorBoard's events under tb/ and, where observe.wandb is on, to Weights & Biases (observe/wandb.py).

The x axis is env_steps: training steps summed over all policies. Every event
of iteration k is written at the env_steps count when that iteration began,
so on resume `purge_step` hides exactly the TensorBoard events of the
iterations the checkpoint does not cover.
"""
from __future__ import annotations

import io
import time
from pathlib import Path

import numpy as np

from emcluster_dist.em.e_step import live_policies

from emcluster_dist.types import EvalCost, TrainResult


def assignment_image(returns: np.ndarray, assignment: np.ndarray, cell: int = 12) -> np.ndarray:
    """An RGB picture (HWC, uint8): a row per task, a column per policy.

    Grey level is the policy's return on the task, scaled within the row; the
    assigned policy's cell is green. Unevaluated pairs are dark red.
    """
    n_policies, n_tasks = returns.shape
    img = np.zeros((n_tasks, n_policies, 3))
    for t in range(n_tasks):
        col = returns[:, t]
        ok = ~np.isnan(col)
        lo, hi = (col[ok].min(), col[ok].max()) if ok.any() else (0.0, 0.0)
        level = np.where(ok, (col - lo) / (hi - lo) if hi > lo else 1.0, 0.0)
        img[t, :, :] = (0.15 + 0.6 * level)[:, None]
        img[t, ~ok] = (0.3, 0.0, 0.0)
        img[t, assignment[t]] = (0.1, 0.4 + 0.6 * level[assignment[t]], 0.1)
    img = np.kron(img, np.ones((cell, cell, 1)))
    return (img * 255).astype(np.uint8)


def tensorboard_writer(logdir: Path, purge_step: int | None) -> EventWriter:
    return EventWriter(logdir, purge_step=purge_step, flush_secs=10)


class EventWriter:
    """TensorBoard's event file, written with the tensorboard package alone: the events that
    torch.utils.tensorboard.SummaryWriter writes for add_scalar and add_image (HWC uint8), and its
    purge_step start, without importing torch (about 2 s of CPU in a tabular run's driver, which
    otherwise never loads it)."""

    def __init__(self, logdir: Path, purge_step: int | None = None, flush_secs: int = 10):
        from tensorboard.compat.proto.event_pb2 import Event, SessionLog
        from tensorboard.summary.writer.event_file_writer import EventFileWriter

        self._event = Event
        self._writer = EventFileWriter(str(logdir), max_queue_size=10, flush_secs=flush_secs)
        if purge_step is not None:
            # as SummaryWriter does: TensorBoard drops the events at and after this step that earlier
            # files hold (a resume's iterations the checkpoint does not cover)
            self._add(Event(file_version="brain.Event:2"), purge_step)
            self._add(Event(session_log=SessionLog(status=SessionLog.START)), purge_step)

    def _add(self, event, step: int) -> None:
        event.wall_time = time.time()
        event.step = int(step)
        self._writer.add_event(event)

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        from tensorboard.compat.proto.summary_pb2 import Summary

        self._add(self._event(summary=Summary(value=[Summary.Value(tag=tag, simple_value=float(value))])), step)

    def add_image(self, tag: str, rgb: np.ndarray, step: int, dataformats: str = "HWC") -> None:
        from PIL import Image
        from tensorboard.compat.proto.summary_pb2 import Summary

        if dataformats != "HWC" or rgb.dtype != np.uint8 or rgb.ndim != 3:
            raise ValueError(f"an image is HWC uint8 here, got {dataformats} {rgb.dtype} of shape {rgb.shape}")
        png = io.BytesIO()
        Image.fromarray(rgb).save(png, format="PNG")
        image = Summary.Image(height=rgb.shape[0], width=rgb.shape[1], colorspace=rgb.shape[2],
                              encoded_image_string=png.getvalue())
        self._add(self._event(summary=Summary(value=[Summary.Value(tag=tag, image=image)])), step)

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class Writers:
    """SummaryWriter's add_scalar and add_image, fanned out to every writer (TensorBoard's, W&B's);
    `flush` ends one E-step's or M-step's writing (W&B logs it as one row)."""

    def __init__(self, writers: list):
        self.writers = writers

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        for w in self.writers:
            w.add_scalar(tag, value, step)

    def add_image(self, tag: str, rgb: np.ndarray, step: int, dataformats: str = "HWC") -> None:
        for w in self.writers:
            w.add_image(tag, rgb, step, dataformats=dataformats)

    def flush(self) -> None:
        for w in self.writers:
            w.flush()

    def close(self) -> None:
        for w in self.writers:
            w.close()


class ScalarSink:
    def __init__(self, writers: list, task_names: tuple[str, ...], normalise=None, eval_steps: int = 0):
        self.task_names = task_names
        self.normalise = normalise        # tasks.scores.Normaliser (Atari, MinAtar) or None
        self._eval_steps = eval_steps
        self.writer = Writers(writers)

    def record(self, key: str, value, step: int) -> None:
        """A scalar at `key`, or a (n_policies, n_tasks) matrix as `key`/policy_P/TASK scalars."""
        value = np.asarray(value, dtype=float)
        if value.ndim == 0:
            self.writer.add_scalar(key, float(value), step)
        else:
            for p in range(value.shape[0]):
                for t, name in enumerate(self.task_names):
                    self.writer.add_scalar(f"{key}/policy_{p}/{name}", float(value[p, t]), step)
        self.writer.flush()

    def e_step(self, step: int, eval_steps: int, returns: np.ndarray, assignment: np.ndarray,
               changed: int, wall_s: float, cost: EvalCost) -> None:
        w = self.writer
        assigned = returns[assignment, np.arange(len(assignment))]
        w.add_scalar("eval/mean_return", float(np.mean(assigned)), step)
        for t, name in enumerate(self.task_names):
            w.add_scalar(f"eval/task/{name}", float(assigned[t]), step)
        for p in range(returns.shape[0]):
            for t, name in enumerate(self.task_names):
                if not np.isnan(returns[p, t]):
                    w.add_scalar(f"eval/policy_{p}/{name}", float(returns[p, t]), step)
        w.add_image("em/assignment", assignment_image(returns, assignment), step, dataformats="HWC")
        w.add_scalar("em/clusters", len(set(assignment.tolist())), step)
        w.add_scalar("em/live_policies", live_policies(returns), step)
        w.add_scalar("em/reassigned_tasks", changed, step)
        w.add_scalar("train/eval_steps", eval_steps, step)
        w.add_scalar("em/eval_steps_spent", cost.spent, step)
        w.add_scalar("em/eval_saved_share", cost.saved, step)
        w.add_scalar("perf/e_step_s", wall_s, step)
        w.add_scalar("perf/eval_steps_per_s", (eval_steps - self._eval_steps) / wall_s if wall_s > 0 else 0.0, step)
        self._eval_steps = eval_steps
        n = self.normalise
        if n is not None:
            scores = {name: n.score(name, float(assigned[t])) for t, name in enumerate(self.task_names)}
            scores = {name: v for name, v in scores.items() if v is not None}
            for name, value in scores.items():
                w.add_scalar(f"eval/{n.tag}/{name}", value, step)
            if scores:
                w.add_scalar(f"eval/{n.tag}_mean", float(np.mean(list(scores.values()))), step)
                w.add_scalar(f"eval/{n.tag}_median", float(np.median(list(scores.values()))), step)
        w.flush()

    def m_step(self, step: int, results: list[TrainResult], wall_s: float) -> None:
        w = self.writer
        steps = sum(r.env_steps for r in results)
        w.add_scalar("train/env_steps", step + steps, step)
        w.add_scalar("perf/m_step_s", wall_s, step)
        w.add_scalar("perf/env_steps_per_s", steps / wall_s if wall_s > 0 else 0.0, step)
        updates = sum(r.metrics.get("updates", 0.0) for r in results)
        w.add_scalar("perf/updates_per_s", updates / wall_s if wall_s > 0 else 0.0, step)
        for r in results:
            w.add_scalar(f"train/policy_{r.policy}/episode_return", r.mean_episode_return, step)
            w.add_scalar(f"train/policy_{r.policy}/episodes", r.episodes, step)
            for k, v in r.metrics.items():
                w.add_scalar(f"train/policy_{r.policy}/{k}", v, step)
        w.flush()

    def image(self, tag: str, rgb: np.ndarray, step: int) -> None:
        self.writer.add_image(tag, rgb, step, dataformats="HWC")
        self.writer.flush()

    def close(self) -> None:
        self.writer.flush()
        self.writer.close()


def write_hparams(logdir: Path, hparams: dict, metrics: dict[str, float], step: int,
                  domains: dict[str, list] | None = None) -> None:
    """A run's hyperparameters (a sweep's strategy, varied values and seed) and its results as
    TensorBoard HParams, in the run's own event directory, so that the HParams view of a sweep's
    directory compares its runs. `metrics` are also written as scalars at `step` (the view reads
    them from there); `domains` lists each discrete hyperparameter's values across the sweep."""
    from torch.utils.tensorboard import SummaryWriter
    from torch.utils.tensorboard.summary import hparams as hparams_summary

    writer = SummaryWriter(str(logdir))
    try:
        for summary in hparams_summary(hparams, metrics, hparam_domain_discrete=domains):
            writer.file_writer.add_summary(summary)
        for key, value in metrics.items():
            writer.add_scalar(key, value, step)
    finally:
        writer.flush()
        writer.close()
