"""Users' own code at the ends of E-steps, M-steps and the run (`observe.callbacks`).

A callback is any object with some of the methods of `Callback`; `observe.callbacks` names each by
its import path, `package.module:Name`, where Name is a class (made with no arguments) or a
function that returns one. They run in the driver, in the order given, after the run's own
records of the step are written (tables, TensorBoard, checkpoint files come first). One that raises
stops the run with one line naming it (exit 1), its last checkpoint intact. docs/architecture.md
has an example.

    class Print:
        def on_e_step(self, record):      # an EStepRecord
            print(record.iteration, record.assigned_returns())
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass

import numpy as np

from emcluster_dist.config import ConfigError
from emcluster_dist.types import RunError, TrainResult


@dataclass(frozen=True)
class EStepRecord:
    """What an E-step found."""

    iteration: int              # the E-step's index (0: before any training)
    env_steps: int              # training env steps of the run so far, all policies
    tasks: tuple[str, ...]
    returns: np.ndarray         # (policies, tasks) greedy mean returns; -inf where a pair was not scored
    assignment: np.ndarray      # (tasks,) the policy each task is assigned to
    wall_s: float

    def assigned_returns(self) -> dict[str, float]:
        """Each task's return under the policy it is assigned to."""
        return {t: float(self.returns[p, i]) for i, (t, p) in enumerate(zip(self.tasks, self.assignment))}


@dataclass(frozen=True)
class MStepRecord:
    """What an M-step trained."""

    iteration: int              # the iteration the M-step belongs to (it trained on that E-step's assignment)
    env_steps: int              # training env steps of the run after it
    results: tuple[TrainResult, ...]   # per trained policy: env steps, episodes, mean episode return, metrics
    wall_s: float


class Callback:
    """The methods a callback may have; each does nothing here."""

    def on_e_step(self, record: EStepRecord) -> None:
        """After each E-step (the first before any training, the last after the last M-step)."""

    def on_m_step(self, record: MStepRecord) -> None:
        """After each M-step."""

    def on_run_end(self, summary: dict) -> None:
        """Once, with what summary.json holds (docs/metrics.md), when the run finishes."""


def load(paths: list[str]) -> list[tuple[str, object]]:
    """(path, callback) for each `package.module:Name` of `observe.callbacks`; a path that does not
    import or does not make a callback is a ConfigError naming it."""
    out = []
    for path in paths:
        module, sep, name = path.partition(":")
        if not sep or not module or not name:
            raise ConfigError(f"observe.callbacks: {path!r} is not package.module:Name")
        try:
            made = getattr(importlib.import_module(module), name)()
        except Exception as e:      # noqa: BLE001 - users' code: any failure to import or make it is theirs
            raise ConfigError(f"observe.callbacks: {path} could not be made ({type(e).__name__}: {e})") from None
        if not any(callable(getattr(made, m, None)) for m in ("on_e_step", "on_m_step", "on_run_end")):
            raise ConfigError(f"observe.callbacks: {path} has none of on_e_step, on_m_step, on_run_end")
        out.append((path, made))
    return out


class CallbackSink:
    """An observer sink (observe.observer.RunObserver) that hands each step's record to the callbacks."""

    def __init__(self, callbacks: list[tuple[str, object]], tasks: tuple[str, ...]):
        self.callbacks, self.tasks = callbacks, tuple(tasks)

    def _call(self, method: str, arg) -> None:
        for path, cb in self.callbacks:
            fn = getattr(cb, method, None)
            if fn is None:
                continue
            try:
                fn(arg)
            except Exception as e:  # noqa: BLE001 - users' code: its failure stops the run in one line
                raise RunError(f"observe.callbacks: {path}.{method} raised {type(e).__name__}: {e}; the run "
                               "stops with its last checkpoint intact (continue with --resume)") from None

    def e_step(self, iteration: int, loop, returns: np.ndarray, assignment: np.ndarray, wall_s: float, cost) -> None:
        self._call("on_e_step", EStepRecord(iteration, int(loop.env_steps), self.tasks, np.array(returns),
                                            np.array(assignment), float(wall_s)))

    def m_step(self, iteration: int, loop, results: list[TrainResult], wall_s: float) -> None:
        self._call("on_m_step", MStepRecord(iteration, int(loop.env_steps), tuple(results), float(wall_s)))

    def finish(self, summary: dict) -> None:
        self._call("on_run_end", dict(summary))

    def close(self) -> None:
        pass
