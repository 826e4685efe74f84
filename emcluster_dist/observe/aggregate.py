"""Many runs into one table: learning curves per (strategy, seed), and means with 95% confidence
intervals over seeds (`emcluster sweep` writes the table; docs/results.md reads it).

A run directory is read through its `config.yaml` (strategy, seed, task set)
and `metrics/` tables: at each E-step, the return of the policy each task is
assigned to. Numpy and pyarrow only.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

CURVES_SCHEMA = pa.schema([("strategy", pa.string()), ("seed", pa.int64()), ("run", pa.string()),
                           ("iteration", pa.int32()), ("env_steps", pa.int64()), ("task", pa.string()),
                           ("policy", pa.int32()), ("return", pa.float64())])

# Two-sided 95% critical values of Student's t for 1 ... 30 degrees of freedom.
_T975 = [12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145,
         2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048,
         2.045, 2.042]


def t_critical_95(df: int) -> float:
    """Two-sided 95% critical value of Student's t with `df` degrees of freedom (a table to 30, then the
    Cornish-Fisher expansion around 1.96, within 1e-3 of the exact value)."""
    if df < 1:
        raise ValueError(f"a t interval needs at least 1 degree of freedom, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)


def mean_ci95(values) -> tuple[float, float]:
    """Mean and the half-width of its 95% confidence interval (Student's t over the values; NaNs
    dropped; a single value has an infinitely wide interval, no value gives NaN)."""
    x = np.asarray(values, dtype=np.float64)
    x = x[~np.isnan(x)]
    if len(x) == 0:
        return math.nan, math.nan
    if len(x) == 1:
        return float(x[0]), math.inf
    return float(x.mean()), t_critical_95(len(x) - 1) * float(x.std(ddof=1)) / math.sqrt(len(x))


def curves_table(strategy: str, seed: int, run: str, returns: dict, assigned: dict) -> pa.Table:
    """A run's learning curve from its returns and assignments columns (as in metrics/*.parquet): at every
    E-step, each task's assigned policy and its return."""
    score = {(i, t, p): r for i, t, p, r in zip(returns["iteration"], returns["task"], returns["policy"],
                                                returns["return"])}
    n = len(assigned["iteration"])
    rows = {"strategy": [strategy] * n, "seed": [int(seed)] * n, "run": [run] * n,
            "iteration": assigned["iteration"], "env_steps": assigned["env_steps"], "task": assigned["task"],
            "policy": assigned["policy"],
            "return": [score.get(key, math.nan) for key in zip(assigned["iteration"], assigned["task"],
                                                                assigned["policy"])]}
    return pa.table(rows, schema=CURVES_SCHEMA)


def run_curves(run_dir: Path) -> pa.Table:
    """One run's learning curve, read from its directory."""
    run_dir = Path(run_dir)
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    return curves_table(cfg["em"]["strategy"], cfg["seed"], run_dir.name,
                        pq.read_table(run_dir / "metrics" / "returns.parquet").to_pydict(),
                        pq.read_table(run_dir / "metrics" / "assignments.parquet").to_pydict())


def collect_curves(run_dirs) -> pa.Table:
    """The curves of several runs, one table (runs without metrics are an error naming them)."""
    tables = []
    for d in run_dirs:
        d = Path(d)
        if not (d / "metrics" / "assignments.parquet").exists() or not (d / "config.yaml").exists():
            raise FileNotFoundError(f"{d}: not a run directory (no config.yaml or metrics/assignments.parquet)")
        tables.append(run_curves(d))
    return pa.concat_tables(tables) if tables else CURVES_SCHEMA.empty_table()


def mean_return_curves(curves: pa.Table) -> dict[str, dict[str, np.ndarray]]:
    """Per strategy, over E-steps: env steps (the seeds' mean at that E-step), the mean over seeds of
    the mean return over tasks, and its 95% half-width. Only E-steps every seed reached are kept."""
    d = curves.to_pydict()
    per: dict[tuple[str, int, int], list[float]] = {}
    steps: dict[tuple[str, int, int], int] = {}
    for s, seed, it, es, r in zip(d["strategy"], d["seed"], d["iteration"], d["env_steps"], d["return"]):
        per.setdefault((s, seed, it), []).append(r)
        steps[(s, seed, it)] = es
    out: dict[str, dict[str, np.ndarray]] = {}
    for strategy in dict.fromkeys(d["strategy"]):
        seeds = sorted({k[1] for k in per if k[0] == strategy})
        its = sorted(set.intersection(*({k[2] for k in per if k[0] == strategy and k[1] == s} for s in seeds)))
        mean, half, es = [], [], []
        for it in its:
            m, h = mean_ci95([float(np.mean(per[(strategy, s, it)])) for s in seeds])
            mean.append(m)
            half.append(h)
            es.append(float(np.mean([steps[(strategy, s, it)] for s in seeds])))
        out[strategy] = {"env_steps": np.array(es), "mean": np.array(mean), "ci95": np.array(half),
                         "seeds": np.array([len(seeds)] * len(its))}
    return out


def write_table(table: pa.Table, path: Path) -> None:
    from emcluster_dist.observe.files import write_bytes_atomic

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_bytes_atomic(Path(path), sink.getvalue().to_pybytes())
