"""`emcluster sweep CONFIG --seeds N --strategies em,single,...`: every (strategy, seed) run on Ray,
as many at once as the cluster holds, each in its own run directory, then one table of all their
learning curves (`curves.parquet`, observe.aggregate) and a printed summary.

Concurrency: `parallel` runs at a time (default: one per CPU of the cluster,
at most the number of runs). Each run's actors share an equal slice of the
cluster's CPUs (`runtime.*_cpus` set per run: the slice over the run's actor
count), so any `parallel` runs fit together and none waits on another's
resources. A run that has its `summary.json` already is not run again, so a
sweep that stopped continues where it was; a run that fails is reported and
the others go on (exit code 1).
"""
from __future__ import annotations

import io
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import replace
from pathlib import Path

from emcluster_dist import config as config_mod
from emcluster_dist.driver import build_strategy
from emcluster_dist.em import STRATEGIES
from emcluster_dist.observe.aggregate import collect_curves, mean_ci95, write_table


def _actors(cfg, n_policies: int) -> int:
    from emcluster_dist.runtime.ray_workers import n_replay_actors

    return n_policies + cfg.runtime.evaluators + n_replay_actors(cfg, n_policies) + n_policies * cfg.runtime.collectors


def plan(config: str, overrides: list[str], strategies: list[str], seeds: int) -> list[tuple[str, int, list[str]]]:
    """(strategy, seed, the run's overrides) for every run, checked before anything starts."""
    for s in strategies:
        if s not in STRATEGIES:
            raise config_mod.ConfigError(f"--strategies: unknown strategy {s!r} (known: {', '.join(STRATEGIES)})")
    runs = []
    for strategy in strategies:
        for seed in range(seeds):
            extra = [*overrides, f"em.strategy={strategy}", f"seed={seed}"]
            config_mod.load(config, extra)           # a bad combination is refused here, with its key
            runs.append((strategy, seed, extra))
    return runs


def run(config: str, overrides: list[str], strategies: list[str], seeds: int, out: Path,
        parallel: int | None = None, stream=sys.stdout) -> dict:
    """Run the sweep on the connected Ray cluster; returns {"runs": [...], "failed": [...], "curves": path}."""
    import ray

    from emcluster_dist.cli import load_config, train
    from emcluster_dist.runtime.ray_workers import RayWorkers

    runs = plan(config, overrides, strategies, seeds)
    total = float(ray.cluster_resources().get("CPU", 0.0))
    parallel = max(1, min(len(runs), parallel or int(total) or 1))
    slice_cpus = total / parallel
    out = Path(out)
    print(f"sweep: {len(runs)} runs ({', '.join(strategies)} x {seeds} seeds), {parallel} at a time on "
          f"{total:g} CPUs, into {out}", file=stream, flush=True)
    done, failed = [], []

    def one(strategy: str, seed: int, extra: list[str]) -> dict:
        run_dir = out / f"{strategy}-seed{seed}"
        if (run_dir / "summary.json").exists():
            import json

            return json.loads((run_dir / "summary.json").read_text())
        cfg, task_set = load_config(config, extra)
        n = build_strategy(cfg, len(task_set.names)).n_policies
        share = slice_cpus / _actors(cfg, n)
        cfg = replace(cfg, runtime=replace(cfg.runtime, learner_cpus=share, evaluator_cpus=share,
                                           collector_cpus=share))
        workers = RayWorkers.start(cfg, n)
        try:
            return train(cfg, task_set, run_dir, resume=(run_dir / "config.yaml").exists(), stream=io.StringIO(),
                         workers=workers)
        finally:
            workers.close()

    start = time.perf_counter()
    with ThreadPoolExecutor(max_workers=parallel) as pool:
        futures = {pool.submit(one, s, seed, extra): (s, seed) for s, seed, extra in runs}
        for future in as_completed(futures):
            strategy, seed = futures[future]
            try:
                summary = future.result()
            except Exception as e:  # a failed run is reported; the others go on  # noqa: BLE001
                failed.append((strategy, seed, f"{type(e).__name__}: {e}"))
                why = str(e).splitlines()[0] if str(e) else type(e).__name__
                print(f"  {strategy:<13} seed {seed:<3} FAILED: {why}", file=stream, flush=True)
                continue
            done.append((strategy, seed, summary))
            print(f"  {strategy:<13} seed {seed:<3} mean return {summary['mean_return']:9.3f}  "
                  f"env steps {summary['env_steps']:>11,}  ({len(done) + len(failed)}/{len(runs)}, "
                  f"{time.perf_counter() - start:.0f} s)", file=stream, flush=True)
    dirs = [out / f"{s}-seed{seed}" for s, seed, _ in done]
    curves_path = out / "curves.parquet"
    if dirs:
        write_table(collect_curves(sorted(dirs)), curves_path)
    print(f"\n{'strategy':<13} {'runs':>4} {'final mean return (95% CI)':>28} {'env steps':>12}", file=stream)
    for strategy in strategies:
        rs = [summary for s, _, summary in done if s == strategy]
        if not rs:
            continue
        mean, half = mean_ci95([r["mean_return"] for r in rs])
        steps = sum(r["env_steps"] for r in rs) / len(rs)
        print(f"{strategy:<13} {len(rs):>4} {mean:>14.3f} +- {half:<11.3f} {steps:>12,.0f}", file=stream)
    if dirs:
        print(f"curves: {curves_path}", file=stream)
    return {"runs": [(s, seed) for s, seed, _ in done], "failed": failed, "curves": curves_path}
