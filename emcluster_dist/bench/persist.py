"""`emcluster bench persist`: what the exact-resume defaults cost (docs/scaling.md). One policy on
the config's first task, its learner and replay actor (and collector, where the config has them) on
Ray, M-steps of --steps env steps timed side by side in three settings, interleaved:

- `off`: no replay on disk, collectors (if any) in arrival order: a resume is not exact;
- `fixed`: collectors in fixed order, no replay on disk (the order's own cost; same as `off`
  without collectors);
- `exact`: both, the shipped defaults.

Printed per setting: env steps/s of whole M-steps as the driver runs them (the persist before each
included), the seconds the driver then waits for the rest of a replay to reach the disk (what a
checkpoint waits), and the bytes on disk per env step; and each setting's env steps/s over `off`'s."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError

SETTINGS = {"off": ["replay.persist=false"], "fixed": ["replay.persist=false"], "exact": ["replay.persist=true"]}


def _bytes(root: Path) -> int:
    return sum(p.stat().st_size for p in root.rglob("*.arrow")) if root.exists() else 0


def persist(args) -> int:
    from emcluster_dist.observe.replay_segments import segment_files_in
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.ray_workers import RayWorkers

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    base, _ = load_config(args.config or "walker_stock", ["em.n_policies=1", "em.strategy=em", *args.set])
    if base.algorithm.kind == "tabular_q":
        raise UsageError("bench persist: needs an algorithm with a replay (td3 or iqn), not tabular_q")
    collectors = min(base.runtime.collectors, 1)
    first = (f"tasks.games=[{base.tasks.games[0]}]" if base.tasks.kind in ("atari", "minatar") else
             f"tasks.envs=[{base.tasks.envs[0]}]" if base.tasks.kind == "gym" else None)
    warm = base.algorithm.warmup_steps if hasattr(base.algorithm, "warmup_steps") else base.algorithm.min_replay
    common = [*([first] if first else []), "em.n_policies=1", "em.strategy=em", "runtime.evaluators=1",
              f"runtime.collectors={collectors}", "runtime.learner_gpus=0", "runtime.collector_gpus=0",
              # every setting's actors alive at once, interleaved: small logical CPU shares that all fit
              "runtime.learner_cpus=0.1", "runtime.evaluator_cpus=0.1", "runtime.collector_cpus=0.1",
              *args.set, f"em.steps_per_m_step={args.steps}"]
    settings = dict(SETTINGS)
    if collectors:
        settings["off"] = [*settings["off"], "runtime.collector_order=arrival"]
    else:
        del settings["fixed"]                   # no collectors: nothing to order
    configs = {k: load_config(args.config or "walker_stock", [*common, *v])[0] for k, v in settings.items()}
    cfg = configs["exact"]
    print(f"persist benchmark: {cfg.name}, {cfg.algorithm.kind} on {first or 'its task'}, "
          f"{collectors} collector{'s' if collectors != 1 else ''}, M-steps of {args.steps:,} env steps after a "
          f"warm-up of {warm:,}, {args.repeats} repeats, the settings interleaved")
    rates: dict[str, list[float]] = {k: [] for k in configs}
    waits: dict[str, list[float]] = {k: [] for k in configs}
    per_step: list[float] = []
    plan = np.zeros(1, dtype=np.int64)
    cluster.connect(cfg.runtime)
    temporary = tempfile.TemporaryDirectory(prefix="emcluster-bench-persist-")
    root = Path(temporary.name)
    try:
        workers = {}
        for name, c in configs.items():       # the replay actor makes its directory (observe.replay_segments)
            workers[name] = RayWorkers.start(c, 1, replay_segments=segment_files_in(root / name)
                                             if c.replay.persist else None)
        try:
            it = 0
            while any(ws.states[0].counters["env_steps"] <= warm for ws in workers.values()):
                for ws in workers.values():     # the warm-up, in every setting: the timed M-steps update
                    ws.train(it, plan)
                it += 1
            for repeat in range(args.repeats):
                for name, ws in workers.items():
                    before = _bytes(root / name)
                    start = time.perf_counter()
                    steps = ws.train(it, plan)[0].env_steps
                    rates[name].append(steps / (time.perf_counter() - start))
                    start = time.perf_counter()
                    if ws.cfg.replay.persist:
                        ws.get_states()          # the rest of the M-step's rows to disk, as a checkpoint
                        per_step.append((_bytes(root / name) - before) / steps)
                    waits[name].append(time.perf_counter() - start)
                it += 1
                print(f"  repeat {repeat}: " + "  ".join(f"{k} {v[-1]:.0f}" for k, v in rates.items()), flush=True)
        finally:
            for ws in workers.values():
                ws.close()
    finally:
        cluster.shutdown()
        temporary.cleanup()
    med = {k: statistics.median(v) for k, v in rates.items()}
    words = {"off": "no replay on disk" + (", collectors in arrival order" if collectors else ""),
             "fixed": "no replay on disk, collectors in fixed order",
             "exact": "the defaults: replay on disk" + (", collectors in fixed order" if collectors else "")}
    for name in configs:
        print(f"{name:>6} ({words[name]}): {med[name]:8.1f} env steps/s, {med[name] / med['off']:.3f} of off; "
              f"then {statistics.median(waits[name]):.3f} s waiting for the disk")
    print(f"disk: {statistics.median(per_step):.1f} bytes per env step (the median over the timed M-steps)")
    return 0
