"""Columnar metrics: metrics/returns.parquet, assignments.parquet, e_steps.parquet, m_steps.parquet (and a
table per E-step rule record, such as soft_weights.parquet).

Rows are held in memory and each table is rewritten atomically after every
E-step (a Parquet file has its metadata in a footer, so appending in place
would leave a truncated, unreadable file after a crash). On resume the rows
of iterations the checkpoint does not cover are dropped, so that the tables
continue with no duplicate and no missing iteration.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from emcluster_dist.em.e_step import live_policies
from emcluster_dist.observe.files import write_bytes_atomic
from emcluster_dist.types import EvalCost

RETURNS_SCHEMA = pa.schema([("iteration", pa.int32()), ("env_steps", pa.int64()), ("task", pa.string()),
                            ("policy", pa.int32()), ("return", pa.float64())])
ASSIGNMENTS_SCHEMA = pa.schema([("iteration", pa.int32()), ("env_steps", pa.int64()), ("task", pa.string()),
                                ("policy", pa.int32())])
E_STEPS_SCHEMA = pa.schema([("iteration", pa.int32()), ("env_steps", pa.int64()), ("eval_steps", pa.int64()),
                            ("live_policies", pa.int32()), ("eval_steps_spent", pa.int64()),
                            ("eval_steps_full", pa.int64()), ("eval_saved_share", pa.float64())])

# Per M-step and policy, what its learner reported: the training episodes' mean return (with exploration:
# the protocol of Dopamine's and the MinAtar paper's published curves), their count, the env steps and
# updates of that M-step; env_steps is the run's total after the M-step (the next E-step's x). No wall
# time: a metrics table is a function of the config and seed (a chaos soak's tables equal an undisturbed
# run's; the M-step's seconds are TensorBoard's perf/m_step_s).
M_STEPS_SCHEMA = pa.schema([("iteration", pa.int32()), ("env_steps", pa.int64()), ("policy", pa.int32()),
                            ("steps", pa.int64()), ("episodes", pa.int64()), ("episode_return", pa.float64()),
                            ("updates", pa.float64()), ("warmed_again", pa.int64())])

# em.n_policies grow's tree (em/grow.py): a row per event, a split started ("split") or judged ("kept",
# "undone"): the parent and its two children, the cluster's tasks and each child's, each policy's
# returns on the cluster at that E-step (`tasks` order) and the children's gain over the parent.
_TASKS = pa.list_(pa.string())
_RETURNS = pa.list_(pa.float64())
SPLITS_SCHEMA = pa.schema([("iteration", pa.int32()), ("env_steps", pa.int64()), ("event", pa.string()),
                           ("parent", pa.int32()), ("first", pa.int32()), ("second", pa.int32()), ("tasks", _TASKS),
                           ("first_tasks", _TASKS), ("second_tasks", _TASKS), ("parent_returns", _RETURNS),
                           ("first_returns", _RETURNS), ("second_returns", _RETURNS), ("gain", pa.float64())])

# An E-step rule's records (em/rules.py) go to a table of their own, named after the key; these keep the
# names they had before records were generic.
RECORD_TABLES = {"em/weight": ("soft_weights", "weight")}


def record_table(key: str) -> tuple[str, str]:
    """(table name under metrics/, value column) of record `key`: em/foo -> ("em_foo", "value")."""
    return RECORD_TABLES.get(key, (key.replace("/", "_"), "value"))


def _record_schema(column: str, matrix: bool) -> pa.Schema:
    pair = [("task", pa.string()), ("policy", pa.int32())] if matrix else []
    return pa.schema([("iteration", pa.int32()), ("env_steps", pa.int64()), *pair, (column, pa.float64())])


class Table:
    """One Parquet table, rewritten whole and atomically on `flush`."""

    def __init__(self, path: Path, schema: pa.Schema, keep_before_iteration: int | None = None):
        self.path, self.schema = Path(path), schema
        self.columns: dict[str, list] = {name: [] for name in schema.names}
        if keep_before_iteration is not None and self.path.exists():
            old = pq.read_table(self.path).to_pydict()
            keep = [i for i, it in enumerate(old["iteration"]) if it < keep_before_iteration]
            for name in schema.names:      # a column an older version did not write: null in its rows
                self.columns[name] = [old[name][i] for i in keep] if name in old else [None] * len(keep)

    def add(self, **columns: list) -> None:
        for name in self.schema.names:
            self.columns[name].extend(columns[name])

    def flush(self) -> None:
        sink = pa.BufferOutputStream()
        pq.write_table(pa.table(self.columns, schema=self.schema), sink)
        write_bytes_atomic(self.path, sink.getvalue().to_pybytes())


class MetricsTables:
    def __init__(self, root: Path, task_names: tuple[str, ...], resume_iteration: int | None):
        root.mkdir(parents=True, exist_ok=True)
        self.task_names = task_names
        self.returns = Table(root / "returns.parquet", RETURNS_SCHEMA, resume_iteration)
        self.assignments = Table(root / "assignments.parquet", ASSIGNMENTS_SCHEMA, resume_iteration)
        self.e_steps = Table(root / "e_steps.parquet", E_STEPS_SCHEMA, resume_iteration)
        # M-step i follows E-step i; a checkpoint at iteration k holds M-steps 0 .. k-1, as E-steps 0 .. k-1
        self.m_steps = Table(root / "m_steps.parquet", M_STEPS_SCHEMA, resume_iteration)
        self.root, self.resume_iteration = root, resume_iteration
        self.splits: Table | None = None        # made at the first event: only growing runs have the table
        self.records: dict[str, Table] = {}     # em/rules.py records, a table each (soft_weights.parquet, ...)

    def add_record(self, iteration: int, env_steps: int, key: str, value) -> None:
        """A rule's record: a scalar (one row), or a (n_policies, n_tasks) matrix (a row per pair)."""
        value = np.asarray(value, dtype=float)
        name, column = record_table(key)
        if key not in self.records:
            self.records[key] = Table(self.root / f"{name}.parquet", _record_schema(column, value.ndim == 2),
                                      self.resume_iteration)
        table = self.records[key]
        if value.ndim == 0:
            table.add(iteration=[iteration], env_steps=[env_steps], **{column: [float(value)]})
        else:
            policies, tasks = np.indices(value.shape)
            policies, tasks = policies.ravel(), tasks.ravel()
            n = len(tasks)
            table.add(iteration=[iteration] * n, env_steps=[env_steps] * n,
                      task=[self.task_names[t] for t in tasks], policy=policies.tolist(),
                      **{column: value[policies, tasks].tolist()})
        table.flush()

    def add_split(self, iteration: int, env_steps: int, event) -> None:
        """One event of a growing run's tree (em/grow.py `Split`)."""
        if self.splits is None:
            self.splits = Table(self.root / "splits.parquet", SPLITS_SCHEMA, self.resume_iteration)

        def named(tasks) -> list[list[str]]:
            return [[self.task_names[t] for t in tasks]]

        self.splits.add(iteration=[iteration], env_steps=[env_steps], event=[event.kind], parent=[event.parent],
                        first=[event.first], second=[event.second], tasks=named(event.tasks),
                        first_tasks=named(event.first_tasks), second_tasks=named(event.second_tasks),
                        parent_returns=[list(event.parent_returns)], first_returns=[list(event.first_returns)],
                        second_returns=[list(event.second_returns)], gain=[float(event.gain)])
        self.splits.flush()

    def add_m_step(self, iteration: int, env_steps: int, results) -> None:
        """One row per learner's report (types.TrainResult) of M-step `iteration`."""
        n = len(results)
        self.m_steps.add(iteration=[iteration] * n, env_steps=[env_steps] * n, policy=[r.policy for r in results],
                         steps=[r.env_steps for r in results], episodes=[r.episodes for r in results],
                         episode_return=[float(r.mean_episode_return) for r in results],
                         updates=[r.metrics.get("updates") for r in results], warmed_again=[r.warmed_again for r in results])
        self.m_steps.flush()

    def add_e_step(self, iteration: int, env_steps: int, returns: np.ndarray, assignment: np.ndarray,
                   eval_steps: int = 0, cost: EvalCost | None = None) -> None:
        policies, tasks = np.nonzero(~np.isnan(returns))
        n = len(tasks)
        self.returns.add(iteration=[iteration] * n, env_steps=[env_steps] * n,
                         task=[self.task_names[t] for t in tasks], policy=policies.tolist(),
                         **{"return": returns[policies, tasks].tolist()})
        m = len(assignment)
        self.assignments.add(iteration=[iteration] * m, env_steps=[env_steps] * m,
                             task=list(self.task_names), policy=[int(p) for p in assignment])
        cost = cost or EvalCost(0, 0)
        self.e_steps.add(iteration=[iteration], env_steps=[env_steps], eval_steps=[eval_steps],
                         live_policies=[live_policies(returns)], eval_steps_spent=[cost.spent],
                         eval_steps_full=[cost.full], eval_saved_share=[cost.saved])
        self.returns.flush()
        self.assignments.flush()
        self.e_steps.flush()
