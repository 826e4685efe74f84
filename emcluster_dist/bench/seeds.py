"""`emcluster bench seeds`: whole runs on Ray over several seeds and strategies: clustering found,
per-task return against the optimum, env steps, wall time."""

from __future__ import annotations

import io
import time
from pathlib import Path


from emcluster_dist.em import policies_of
from emcluster_dist.em import STRATEGIES
from emcluster_dist.analyse import SEED_HEADER, references, seed_line, seed_row, seed_table
from emcluster_dist.runner import load_config, replay_segments_of
from emcluster_dist.types import UsageError


def seeds(args) -> int:
    from emcluster_dist.runner import train
    from emcluster_dist.observe.files import write_json_atomic
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.ray_workers import RayWorkers

    if args.seeds < 1:
        raise UsageError("--seeds: must be >= 1")
    args.config = args.config or "corner_grid"
    strategies = args.strategies.split(",") if args.strategies else [None]
    for s in strategies:
        if s is not None and s not in STRATEGIES:
            raise UsageError(f"--strategies: unknown strategy {s!r} (known: {', '.join(STRATEGIES)})")
    base, task_set = load_config(args.config, args.set)
    out = Path(args.out) if args.out else Path("runs") / f"bench-seeds-{time.strftime('%Y%m%d-%H%M%S')}"
    optimal, truth = references(task_set)
    cluster.connect(base.runtime)
    rows = []
    try:
        print(f"seeds benchmark: {task_set.kind}, {args.seeds} seeds, runs in {out}")
        print(SEED_HEADER)
        for strategy in strategies:
            extra = [f"em.strategy={strategy}"] if strategy else []
            for seed in range(args.seeds):
                cfg, _ = load_config(args.config, [*args.set, *extra, f"seed={seed}", "observe.tensorboard=false"])
                n = policies_of(cfg.em, len(task_set.names))
                run_dir = out / f"{cfg.em.strategy}-seed{seed}"
                workers = RayWorkers.start(cfg, n, replay_segments=replay_segments_of(cfg, run_dir))
                try:
                    summary = train(cfg, task_set, run_dir, resume=False,
                                    stream=io.StringIO(), workers=workers)
                finally:
                    workers.close()
                row = seed_row(cfg.em.strategy, seed, summary, optimal, truth)
                rows.append(row)
                print(seed_line(row), flush=True)
        print()
        print("\n".join(seed_table(rows, truth)))
        write_json_atomic(out / "bench.json", rows)
        print(f"rows: {out / 'bench.json'}")
    finally:
        cluster.shutdown()
    return 0
