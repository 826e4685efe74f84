"""Many runs into one table: learning curves per (strategy, variant, seed), and means with 95%
confidence intervals over seeds (`emcluster sweep` writes the table and prints `summary_text`;
`emcluster plot` draws it; docs/results.md reads it).

A run directory is read through its `config.yaml` (strategy, seed, task set)
and `metrics/` tables: at each E-step, the return of the policy each task is
assigned to. A run's *variant* names the config values that set it apart from
the other runs read with it, other than its strategy and seed (for example
`n_policies=3` in a sweep over the number of policies): runs are grouped by
(strategy, variant), and the seeds of a group are its samples. Numpy and
pyarrow only.
"""
from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import yaml

from emcluster_dist.config import SECTIONS
from emcluster_dist.em.racing import t_quantile

CURVES_SCHEMA = pa.schema([("strategy", pa.string()), ("variant", pa.string()), ("seed", pa.int64()),
                           ("run", pa.string()),
                           ("iteration", pa.int32()), ("env_steps", pa.int64()), ("task", pa.string()),
                           ("policy", pa.int32()), ("return", pa.float64())])

def t_critical_95(df: int) -> float:
    """Two-sided 95% critical value of Student's t with `df` degrees of freedom (em.racing.t_quantile:
    exact for integer degrees of freedom)."""
    if df < 1:
        raise ValueError(f"a t interval needs at least 1 degree of freedom, got {df}")
    return t_quantile(0.975, df)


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


def iqm(scores) -> float:
    """The interquartile mean of `scores` (any shape, pooled): the mean of what is left after the lowest
    and the highest quarter are cut (int(n / 4) values each end), as scipy's trim_mean(x, 0.25) and
    rliable's IQM (Agarwal et al. 2021): robust to a single outlying run or task, unlike the mean,
    and using half the values, unlike the median."""
    x = np.sort(np.asarray(scores, dtype=np.float64).ravel())
    cut = len(x) // 4
    return float(x[cut:len(x) - cut].mean())


def stratified_bootstrap_ci(scores, statistic, reps: int = 2000, seed: int = 0,
                            level: float = 0.95) -> tuple[float, float]:
    """The percentile interval of `statistic` over a (runs, tasks) matrix of scores under the stratified
    bootstrap (rliable's): each resample draws, for every task independently, as many runs with
    replacement from that task's column, so every resample keeps every task. Seeded: the same
    scores give the same interval."""
    x = np.asarray(scores, dtype=np.float64)
    runs, tasks = x.shape
    rng = np.random.default_rng(seed)
    picks = rng.integers(0, runs, size=(reps, runs, tasks))
    values = np.array([statistic(np.take_along_axis(x, pick, axis=0)) for pick in picks])
    lo, hi = np.quantile(values, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def curves_table(strategy: str, seed: int, run: str, returns: dict, assigned: dict, variant: str = "") -> pa.Table:
    """A run's learning curve from its returns and assignments columns (as in metrics/*.parquet): at every
    E-step, each task's assigned policy and its return."""
    score = {(i, t, p): r for i, t, p, r in zip(returns["iteration"], returns["task"], returns["policy"],
                                                returns["return"])}
    n = len(assigned["iteration"])
    rows = {"strategy": [strategy] * n, "variant": [variant] * n, "seed": [int(seed)] * n, "run": [run] * n,
            "iteration": assigned["iteration"], "env_steps": assigned["env_steps"], "task": assigned["task"],
            "policy": assigned["policy"],
            "return": [score.get(key, math.nan) for key in zip(assigned["iteration"], assigned["task"],
                                                                assigned["policy"])]}
    return pa.table(rows, schema=CURVES_SCHEMA)


# Config keys that never make a variant: what a sweep sets per run, and settings of the machinery.
_NOT_VARIANT = ("seed", "name", "em.strategy")
_NOT_VARIANT_SECTIONS = ("runtime.", "observe.")


_NO_DEFAULT = object()
# Keys that only act under another setting: in a run without it they make no variant (so runs
# from before such a key existed, or whose default changed, group with the rest).
_APPLIES_WITH = {"em.racing_": ("em.e_step", ("racing",)), "em.soft_temperature": ("em.assignment", ("soft",)),
                 "em.max_policies": ("em.n_policies", ("auto", "grow")),
                 "em.auto_tolerance": ("em.n_policies", ("auto", "grow")),
                 "em.retire_": ("em.n_policies", ("auto",)), "em.merge_trial": ("em.n_policies", ("auto",)),
                 "em.split_": ("em.n_policies", ("grow",)), "em.grow_warmup": ("em.n_policies", ("grow",))}


def _acts(key: str, flat: dict) -> bool:
    """Whether `key` acts in the run whose flattened config (values as JSON) is `flat`."""
    for prefix, (switch, values) in _APPLIES_WITH.items():
        if key.startswith(prefix):
            return flat.get(switch) in [json.dumps(v) for v in values]
    return True


def _section_default(key: str):
    """The default of a dotted key of a plain config section (em, replay, ...), or _NO_DEFAULT."""
    section, _, leaf = key.partition(".")
    fields = {f.name: f for f in dataclasses.fields(SECTIONS[section])} if section in SECTIONS else {}
    if leaf not in fields or fields[leaf].default is dataclasses.MISSING:
        return _NO_DEFAULT
    return fields[leaf].default


def variants(configs: dict[str, dict]) -> dict[str, str]:
    """Per run, its variant: `leaf=value` for each config key whose value differs among `configs`
    (run name -> its config mapping), strategy, seed, runtime and observe settings left out."""
    from emcluster_dist.observe.run_dir import flatten

    flats = {run: {k: json.dumps(v, sort_keys=True) for k, v in flatten(c).items()} for run, c in configs.items()}
    keys = sorted(set().union(*flats.values())) if flats else []
    for f in flats.values():              # a run from before a key existed ran with its default
        f.update({k: json.dumps(d, sort_keys=True) for k in keys if k not in f
                  and (d := _section_default(k)) is not _NO_DEFAULT})
    flats = {run: {k: v for k, v in f.items() if _acts(k, f)} for run, f in flats.items()}
    differing = [k for k in keys if k not in _NOT_VARIANT and not k.startswith(_NOT_VARIANT_SECTIONS)
                 and len({f[k] for f in flats.values() if k in f}) > 1]
    return {run: ", ".join(f"{k.rsplit('.', 1)[-1]}={json.loads(f[k])}" for k in differing if k in f)
            for run, f in flats.items()}


def label(strategy: str, variant: str) -> str:
    """How a (strategy, variant) group is named in tables and legends."""
    return f"{strategy} {variant}" if variant else strategy


def _natural(text: str) -> list:
    """Sort key that puts n_policies=2 before n_policies=10."""
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", text)]


def normalised_curves(curves: pa.Table, score) -> pa.Table:
    """`curves` with each return replaced by its normalised score, `score(task, return)` (a
    tasks.scores.Normaliser's), and the rows of tasks without a reference score left out."""
    values = [None if math.isnan(r) else score(t, r)
              for t, r in zip(curves["task"].to_pylist(), curves["return"].to_pylist())]
    known = {t for t, v in zip(curves["task"].to_pylist(), values) if v is not None}
    keep = [t in known for t in curves["task"].to_pylist()]
    table = curves.set_column(curves.schema.get_field_index("return"), "return",
                              pa.array([math.nan if v is None else v for v in values], pa.float64()))
    return table.filter(pa.array(keep))


def run_curves(run_dir: Path, variant: str = "") -> pa.Table:
    """One run's learning curve, read from its directory."""
    run_dir = Path(run_dir)
    cfg = yaml.safe_load((run_dir / "config.yaml").read_text())
    return curves_table(cfg["em"]["strategy"], cfg["seed"], run_dir.name,
                        pq.read_table(run_dir / "metrics" / "returns.parquet").to_pydict(),
                        pq.read_table(run_dir / "metrics" / "assignments.parquet").to_pydict(), variant)


def collect_curves(run_dirs) -> pa.Table:
    """The curves of several runs, one table, each run's variant set against the others (runs without
    metrics are an error naming them)."""
    dirs = [Path(d) for d in run_dirs]
    for d in dirs:
        if not (d / "metrics" / "assignments.parquet").exists() or not (d / "config.yaml").exists():
            raise FileNotFoundError(f"{d}: not a run directory (no config.yaml or metrics/assignments.parquet)")
    names = [d.name for d in dirs]
    if len(set(names)) != len(names):
        raise ValueError(f"two run directories have the same name: {sorted(n for n in names if names.count(n) > 1)[0]}")
    var = variants({d.name: yaml.safe_load((d / "config.yaml").read_text()) for d in dirs})
    tables = [run_curves(d, var[d.name]) for d in dirs]
    return pa.concat_tables(tables) if tables else CURVES_SCHEMA.empty_table()


def e_step_curves(run_dirs) -> dict[str, dict[str, np.ndarray]]:
    """Per (strategy, variant) group of the runs that have metrics/e_steps.parquet, by its label, over
    the E-steps every seed reached: the seeds' means of env steps, live policies and evaluation steps
    spent per E-step, and the group's share of evaluation steps saved over all of them (`saved`: 1 - spent
    / the full E-steps of the live policies, what racing saves; the counts of rows from older versions,
    which lack them, are NaN and left out of it). With em.n_policies auto, `policies` is max_policies and
    `saved_against_all` is against scoring all of them every E-step (what retiring saves, with racing's);
    otherwise `policies` is None and the two shares are the same."""
    dirs = [Path(d) for d in run_dirs if (Path(d) / "metrics" / "e_steps.parquet").exists()]
    configs = {d.name: yaml.safe_load((d / "config.yaml").read_text()) for d in dirs}
    var = variants(configs)
    runs = {}
    for d in dirs:
        t = pq.read_table(d / "metrics" / "e_steps.parquet").to_pydict()
        missing = [None] * len(t["iteration"])
        counts = [(math.nan if a is None else a, math.nan if b is None else b)
                  for a, b in zip(t.get("eval_steps_spent", missing), t.get("eval_steps_full", missing))]
        em = configs[d.name]["em"]
        # em.n_policies auto starts with max_policies and retires some: what it saves is against scoring
        # all of them every E-step (the full E-step of the live ones, scaled by all / live)
        every = em.get("max_policies") if em.get("n_policies") == "auto" else None   # grow: against its live ones
        runs[d.name] = {"strategy": em["strategy"], "variant": var[d.name], "seed": configs[d.name]["seed"],
                        "policies": every,
                        "rows": {it: (es, live, c[0], c[1], c[1] * (every or live) / live if live else math.nan)
                                 for it, es, live, c in
                                 zip(t["iteration"], t["env_steps"], t["live_policies"], counts)}}
    out = {}
    for (strategy, variant), members in _groups(runs).items():
        its = sorted(set.intersection(*(set(runs[r]["rows"]) for r in members)))
        if not its:
            continue
        rows = np.array([[runs[r]["rows"][it] for it in its] for r in members], dtype=np.float64)  # run, E-step, 5
        known = ~np.isnan(rows[:, :, 3])
        spent, full, every = (rows[:, :, k][known].sum() for k in (2, 3, 4))
        out[label(strategy, variant)] = {"strategy": strategy, "variant": variant, "seeds": len(members),
                                         "env_steps": rows[:, :, 0].mean(axis=0),
                                         "live_policies": rows[:, :, 1].mean(axis=0),
                                         "eval_steps_spent": rows[:, :, 2].mean(axis=0),
                                         "saved": 1.0 - spent / full if full > 0 else 0.0,
                                         "policies": runs[members[0]]["policies"],
                                         "saved_against_all": 1.0 - spent / every if every > 0 else 0.0}
    return out


def _per_run(curves: pa.Table) -> dict[str, dict]:
    """Per run: strategy, variant, seed, and over its E-steps (in order) the env steps and the mean return
    over tasks."""
    d = curves.to_pydict()
    runs: dict[str, dict] = {}
    for s, v, seed, run, it, es, task, pol, r in zip(d["strategy"], d["variant"], d["seed"], d["run"],
                                                     d["iteration"], d["env_steps"], d["task"], d["policy"],
                                                     d["return"]):
        e = runs.setdefault(run, {"strategy": s, "variant": v, "seed": seed, "steps": {}, "returns": {},
                                  "policies": {}})
        e["steps"][it] = es
        e["returns"].setdefault(it, {})[task] = r
        e["policies"].setdefault(it, {})[task] = pol
    return runs


def clustering(policies: dict[str, int]) -> frozenset[frozenset[str]]:
    """The partition of tasks an assignment makes (task -> policy), whatever the policies' numbers."""
    groups: dict[int, set[str]] = {}
    for task, policy in policies.items():
        groups.setdefault(policy, set()).add(task)
    return frozenset(frozenset(g) for g in groups.values())


def settled_at(partitions: list) -> int:
    """The first E-step index from which every later E-step has the last one's clustering."""
    k = len(partitions) - 1
    while k > 0 and partitions[k - 1] == partitions[-1]:
        k -= 1
    return k


def _groups(runs: dict[str, dict]) -> dict[tuple[str, str], list[str]]:
    """(strategy, variant) -> its runs; strategies in order of appearance, variants in natural order."""
    order = list(dict.fromkeys(e["strategy"] for e in runs.values()))
    groups: dict[tuple[str, str], list[str]] = {}
    for run, e in sorted(runs.items(), key=lambda kv: (order.index(kv[1]["strategy"]), _natural(kv[1]["variant"]),
                                                       kv[1]["seed"])):
        groups.setdefault((e["strategy"], e["variant"]), []).append(run)
    return groups


def mean_return_curves(curves: pa.Table) -> dict[str, dict[str, np.ndarray]]:
    """Per (strategy, variant) group, by its label, over E-steps: env steps (the seeds' mean at that
    E-step), the mean over seeds of the mean return over tasks, and its 95% half-width. Only E-steps
    every seed reached are kept. Each entry also names its "strategy" and "variant"."""
    runs = _per_run(curves)
    out: dict[str, dict] = {}
    for (strategy, variant), members in _groups(runs).items():
        its = sorted(set.intersection(*(set(runs[r]["returns"]) for r in members)))
        mean, half, es = [], [], []
        for it in its:
            m, h = mean_ci95([float(np.mean(list(runs[r]["returns"][it].values()))) for r in members])
            mean.append(m)
            half.append(h)
            es.append(float(np.mean([runs[r]["steps"][it] for r in members])))
        out[label(strategy, variant)] = {"strategy": strategy, "variant": variant, "env_steps": np.array(es),
                                         "mean": np.array(mean), "ci95": np.array(half),
                                         "seeds": np.array([len(members)] * len(its))}
    return out


def task_return_curves(curves: pa.Table) -> dict[str, dict]:
    """Per (strategy, variant) group, by its label, over the E-steps every seed reached: env steps (the
    seeds' mean) and, per task (in the runs' order), the mean over seeds of its assigned policy's return
    (`returns`, E-steps x tasks): mean_return_curves' numbers before the mean over tasks. A group of one
    seed also has the policy each task was assigned to (`policies`, E-steps x tasks; otherwise None)."""
    runs = _per_run(curves)
    out: dict[str, dict] = {}
    for (strategy, variant), members in _groups(runs).items():
        its = sorted(set.intersection(*(set(runs[r]["returns"]) for r in members)))
        tasks = list(runs[members[0]]["returns"][its[0]]) if its else []
        rows = [[float(np.mean([runs[r]["returns"][it][t] for r in members])) for t in tasks] for it in its]
        one = runs[members[0]] if len(members) == 1 else None
        out[label(strategy, variant)] = {
            "tasks": tasks, "seeds": len(members),
            "env_steps": np.array([float(np.mean([runs[r]["steps"][it] for r in members])) for it in its]),
            "returns": np.array(rows).reshape(len(its), len(tasks)),
            "policies": None if one is None else np.array([[one["policies"][it][t] for t in tasks] for it in its],
                                                          dtype=np.int64).reshape(len(its), len(tasks))}
    return out


def run_stats(curves: pa.Table, optimal: dict[str, dict[str, float]] | None = None, fraction: float = 0.95,
              tail: float = 0.1) -> dict[str, dict]:
    """Per run: its final mean return over tasks, the mean of that over the last `tail` of its E-steps (at
    least one), its final env steps and, where `optimal` gives the run's optimal return per task (run ->
    task -> value), the env steps at the first E-step whose mean over tasks of return / optimal reached
    `fraction` (None if it never did)."""
    out = {}
    for run, e in _per_run(curves).items():
        its = sorted(e["returns"])
        means = [float(np.mean(list(e["returns"][it].values()))) for it in its]
        k = max(1, math.ceil(tail * len(its)))
        stats = {"strategy": e["strategy"], "variant": e["variant"], "seed": e["seed"], "final": means[-1],
                 "tail": float(np.mean(means[-k:])), "env_steps": e["steps"][its[-1]], "steps_to": None,
                 "has_optimal": bool(optimal and run in optimal),
                 "settled": its[settled_at([clustering(e["policies"][it]) for it in its])]}
        if stats["has_optimal"]:
            best = optimal[run]
            for it in its:
                frac = np.mean([r / best[t] for t, r in e["returns"][it].items()])
                if frac >= fraction:
                    stats["steps_to"] = e["steps"][it]
                    break
        out[run] = stats
    return out


def diff_ci95(a, b) -> tuple[float, float]:
    """mean(a) - mean(b) and the half-width of its 95% confidence interval (Welch's t: unequal variances;
    fewer than two values on a side gives an infinite width)."""
    x, y = (np.asarray(v, dtype=np.float64) for v in (a, b))
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    if len(x) == 0 or len(y) == 0:
        return math.nan, math.nan
    diff = float(x.mean() - y.mean())
    if len(x) < 2 or len(y) < 2:
        return diff, math.inf
    vx, vy = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    if vx + vy == 0:
        return diff, 0.0
    df = (vx + vy) ** 2 / (vx**2 / (len(x) - 1) + vy**2 / (len(y) - 1))
    return diff, t_critical_95(max(1, int(df))) * math.sqrt(vx + vy)


def return_gaps(stats: dict[str, dict], a: str = "em", b: str = "random_fixed") -> dict[str, tuple]:
    """Per variant that both strategies ran: mean over the last E-steps (run_stats' `tail`) of strategy
    `a` minus that of `b`, with its 95% half-width (diff_ci95), and the two run counts."""
    out = {}
    variants_ = sorted({s["variant"] for s in stats.values()}, key=_natural)
    for v in variants_:
        xa = [s["tail"] for s in stats.values() if s["strategy"] == a and s["variant"] == v]
        xb = [s["tail"] for s in stats.values() if s["strategy"] == b and s["variant"] == v]
        if xa and xb:
            out[v] = (*diff_ci95(xa, xb), len(xa), len(xb))
    return out


def _pm(mean: float, half: float) -> str:
    """`mean +- half`, 26 characters wide."""
    return f"{mean:>14.3f} +- {'inf' if math.isinf(half) else f'{half:.3f}':<8}"


def summary_text(curves: pa.Table, optimal: dict[str, dict[str, float]] | None = None, fraction: float = 0.95,
                 tail: float = 0.1, held_out: dict[str, float] | None = None, quantity: str = "mean return") -> str:
    """The printed summary of runs: per (strategy, variant), the final mean return and its mean over the
    last `tail` of the E-steps (95% CI over seeds), where every run has one the held-out mean return
    (`held_out`: run -> the final assignment on fresh start states), the env steps, and, where every run's
    optimal returns are known, the env steps to `fraction` of optimal (over the runs that reached it); then, for groups
    whose assignment moves, the E-step from which each run's final clustering held; then the return
    gap of EM over fixed random assignment per variant, where both ran. `quantity` names what `curves`
    holds in the header (normalised_curves: "mean score")."""
    stats = run_stats(curves, optimal, fraction, tail)
    groups = _groups(_per_run(curves))
    width = max([len("strategy")] + [len(label(*g)) for g in groups])
    with_optimal = bool(stats) and all(s["has_optimal"] for s in stats.values())
    pct = f"{fraction:.0%}"
    held = held_out or {}
    with_held = bool(stats) and all(r in held for r in stats)
    head = (f"{'strategy':<{width}} {'runs':>4}  {f'final {quantity} (95% CI)':>26}  "
            f"{f'mean of the last {tail:.0%} (CI)':>26}  " + (f"{'held out (95% CI)':>26}  " if with_held else "")
            + f"{'env steps':>11}")
    if with_optimal:
        head += f"  {f'env steps to {pct} of optimal':>30}  reached"
    lines = [head]
    for (strategy, variant), members in groups.items():
        rs = [stats[r] for r in members]
        line = (f"{label(strategy, variant):<{width}} {len(rs):>4}  {_pm(*mean_ci95([r['final'] for r in rs]))}  "
                f"{_pm(*mean_ci95([r['tail'] for r in rs]))}  "
                + (f"{_pm(*mean_ci95([held[r] for r in members]))}  " if with_held else "")
                + f"{np.mean([r['env_steps'] for r in rs]):>11,.0f}")
        if with_optimal:
            reached = [r["steps_to"] for r in rs if r["steps_to"] is not None]
            m, h = mean_ci95(reached)
            cell = "-" if not reached else f"{m:,.0f} +- {'inf' if math.isinf(h) else f'{h:,.0f}'}"
            line += f"  {cell:>30}  {len(reached)}/{len(rs)}"
        lines.append(line)
    moving = [(g, members) for g, members in groups.items() if any(stats[r]["settled"] > 0 for r in members)]
    if moving:
        lines.append("\nE-step from which the final clustering held (per run; strategies whose assignment moves):")
        for g, members in moving:
            held = [stats[r]["settled"] for r in members]
            runs_ = ", ".join(f"{r} {stats[r]['settled']}" for r in members)
            lines.append(f"  {label(*g):<{width - 2}} median {float(np.median(held)):g}, range {min(held)}-{max(held)}: "
                         f"{runs_}")
    gaps = return_gaps(stats)
    if gaps:
        lines.append(f"\nreturn gap, em - random_fixed, mean return over the last {tail:.0%} of E-steps (95% CI, Welch):")
        for v, (gap, half, na, nb) in gaps.items():
            lines.append(f"  {v or '(all)':<{width - 2}} {_pm(gap, half)}  ({na} and {nb} runs)")
    return "\n".join(lines)


def write_table(table: pa.Table, path: Path) -> None:
    from emcluster_dist.observe.files import write_bytes_atomic

    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_bytes_atomic(Path(path), sink.getvalue().to_pybytes())
