"""`emcluster sweep CONFIG --seeds N --strategies em,single,... [--vary KEY=V1,V2,...]`: every
(strategy, varied value, seed) run on Ray, as many at once as the cluster holds, each in its own run
directory, then one table of all their learning curves (`curves.parquet`, observe.aggregate) and a
printed summary (observe.aggregate.summary_text).

`--vary em.n_policies=1,2,3` runs every strategy and seed once per value (several
`--vary` give every combination); the runs are named `<strategy>-<key><value>-seed<k>`
and grouped by value in the table, the summary and the pictures (the ablations
of docs/results.md). Each finished run's strategy, varied values and seed are
written into its TensorBoard directory as HParams, with its final and held-out
returns as metrics: `tensorboard --logdir SWEEP_DIR`'s HParams view compares the
runs.

Concurrency: `parallel` runs at a time (default: one per CPU of the cluster,
at most the number of runs). Each run's actors share an equal slice of the
cluster's CPUs (`runtime.*_cpus` set per run: the slice over the run's actor
count), so any `parallel` runs fit together and none waits on another's
resources. A run that has its `summary.json` already is not run again, so a
sweep that stopped continues where it was; a run that fails is reported and
the others go on (exit code 1). Each run's progress lines go to
`OUT/logs/<run>.log`. `--run-timeout S` bounds each run's wall time in one
invocation: past it the run is ended (its last checkpoint kept, so the next
invocation continues it) and reported failed. Ctrl-C or SIGTERM ends the
running runs the same way at once.
"""
from __future__ import annotations

import queue
import sys
import threading
import time
from dataclasses import replace
from itertools import product
from pathlib import Path

from emcluster_dist import config as config_mod
from emcluster_dist.em import policies_of
from emcluster_dist.em import STRATEGIES
from emcluster_dist.observe import records as observe_records
from emcluster_dist.observe import run_dir as run_dir_mod
from emcluster_dist.observe.progress import duration
from emcluster_dist.observe.aggregate import collect_curves, summary_text, write_table
from emcluster_dist.observe.files import append_log
from emcluster_dist.observe.run_dir import held_out_means, optimal_returns
from emcluster_dist.types import UsageError


def split_values(text: str) -> list[str]:
    """`1,2,[3,4]` -> ['1', '2', '[3,4]']: commas inside brackets or braces belong to the value."""
    out, depth, cur = [], 0, ""
    for ch in text:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    out.append(cur.strip())
    return out


def parse_vary(items: list[str]) -> list[tuple[str, list[str]]]:
    """`--vary KEY=V1,V2,...` arguments as (key, values), refused with the argument when malformed."""
    out = []
    for item in items:
        key, eq, values = item.partition("=")
        vals = split_values(values) if eq else []
        if not key.strip() or not vals or any(not v for v in vals):
            raise config_mod.ConfigError(f"--vary {item}: expected KEY=V1,V2,... (e.g. em.n_policies=1,2,3)")
        if key.strip() in ("seed", "em.strategy"):
            raise config_mod.ConfigError(f"--vary {item}: use --seeds and --strategies for {key.strip()}")
        out.append((key.strip(), vals))
    return out


def _value(text: str):
    """A varied value as TensorBoard's HParams holds it: a number where it reads as one, else the text."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _slug(key: str, value: str) -> str:
    return key.rsplit(".", 1)[-1] + "".join(c if c.isalnum() or c in "._" else "_" for c in value)


def plan(config: str, overrides: list[str], strategies: list[str], seeds: int,
         vary: list[str] = ()) -> list[tuple[str, int, str, list[str]]]:
    """(strategy, seed, run directory name, the run's overrides) for every run, checked before anything starts."""
    for s in strategies:
        if s not in STRATEGIES:
            raise config_mod.ConfigError(f"--strategies: unknown strategy {s!r} (known: {', '.join(STRATEGIES)})")
    axes = parse_vary(list(vary))
    runs = []
    for strategy in strategies:
        for combo in product(*[[(k, v) for v in vals] for k, vals in axes]):
            for seed in range(seeds):
                extra = [*overrides, *(f"{k}={v}" for k, v in combo), f"em.strategy={strategy}", f"seed={seed}"]
                config_mod.load(config, extra)       # a bad combination is refused here, with its key
                name = "-".join([strategy, *(_slug(k, v) for k, v in combo), f"seed{seed}"])
                runs.append((strategy, seed, name, extra))
    return runs


def run(config: str, overrides: list[str], strategies: list[str], seeds: int, out: Path,
        parallel: int | None = None, stream=None, vary: list[str] = (),
        run_timeout_s: float | None = None, records: Path | None = None) -> dict:
    """Run the sweep on the connected Ray cluster; returns {"runs": [run directory names],
    "failed": [(name, why)], "curves": path}.

    Each run trains in a thread of its own (a daemon: an interrupted sweep never waits on one to
    end by itself). A run still going `run_timeout_s` after it started has its workers closed, which
    ends it with its last checkpoint kept, and is reported failed; on Ctrl-C or SIGTERM every running
    run is ended the same way at once."""
    stream = sys.stdout if stream is None else stream
    from emcluster_dist.runner import load_config, replay_segments_of, train
    from emcluster_dist.runtime import placement
    from emcluster_dist.runtime.ray_workers import RayWorkers

    runs = plan(config, overrides, strategies, seeds, vary)
    total = placement.total_cpus()
    parallel = max(1, min(len(runs), parallel or int(total) or 1))
    slice_cpus = total / parallel
    out = Path(out)
    varied = "".join(f" x {k.rsplit('.', 1)[-1]} {','.join(v)}" for k, v in parse_vary(list(vary)))
    print(f"sweep: {len(runs)} runs ({', '.join(strategies)}{varied} x {seeds} seeds), {parallel} at a time on "
          f"{total:g} CPUs, into {out}" + (f", each bounded to {run_timeout_s:g} s" if run_timeout_s else ""),
          file=stream, flush=True)
    if records is not None:
        records = Path(records)
        restored, left = observe_records.restore(records, out) if records.is_dir() else (0, [])
        print(f"sweep: {restored} finished run{'s' if restored != 1 else ''} restored from {records}; each run's "
              f"record is kept there when it finishes", file=stream, flush=True)
        for run_dir in left:
            print(f"sweep: {run_dir} is there unfinished and continues (its kept record is not restored)",
                  file=stream, flush=True)
    # a finished run (restored from a record or left by an earlier sweep) counts as this sweep's run
    # only where it was made with what this sweep would run: a changed config would otherwise put
    # another setting's scores in the sweep's tables under this one's name
    for _, _, name, extra in runs:
        if (out / name / "summary.json").is_file():
            difference = run_dir_mod.first_difference(out / name, load_config(config, extra)[0],
                                                      run_dir_mod.FINISHED_CHANGES)
            if difference:
                where = f" (restored from {records / name})" if records is not None and (records / name).is_dir() else ""
                raise UsageError(f"sweep: {name} is finished{where} but was made with another config: {difference}; "
                                 "move it away to run it again, or sweep with the config it was made with")
    done, failed = [], []
    stopping = threading.Event()
    live: dict[str, tuple[RayWorkers, float]] = {}          # running run -> (its workers, when it started)
    timed_out: set[str] = set()
    lock = threading.Lock()
    finished: queue.Queue = queue.Queue()

    axes = parse_vary(list(vary))
    domains = {"strategy": list(strategies), "seed": list(range(seeds)),
               **{key: [_value(v) for v in values] for key, values in axes}}
    described = {name: {"strategy": strategy, "seed": seed,
                        **{key: _value(e.split("=", 1)[1]) for key, _ in axes for e in extra
                           if e.startswith(f"{key}=")}}
                 for strategy, seed, name, extra in runs}

    already: set[str] = set()               # runs finished before this sweep (not timed for the ETA)

    def one(name: str, extra: list[str]) -> dict:
        run_dir = out / name
        if (run_dir / "summary.json").exists():
            import json

            already.add(name)

            return json.loads((run_dir / "summary.json").read_text())
        cfg, task_set = load_config(config, extra)
        n = policies_of(cfg.em, len(task_set.names))
        share = placement.floor_share(slice_cpus / placement.actor_count(cfg, n))
        cfg = replace(cfg, runtime=replace(cfg.runtime, learner_cpus=share, evaluator_cpus=share,
                                           collector_cpus=share))
        workers = RayWorkers.start(cfg, n, replay_segments=replay_segments_of(cfg, run_dir))
        with lock:
            live[name] = (workers, time.monotonic())
        try:
            if stopping.is_set():
                raise RuntimeError("the sweep was interrupted")
            with append_log(out / "logs" / f"{name}.log") as log:     # `tail -f` it to follow the run
                summary = train(cfg, task_set, run_dir, resume=(run_dir / "config.yaml").exists(), stream=log,
                                workers=workers)
            if cfg.observe.tensorboard:     # the HParams view of the sweep's directory compares its runs
                from emcluster_dist.observe.tensorboard import write_hparams

                write_hparams(run_dir / "tb", described[name],
                              {"hparams/final_return": summary["mean_return"],
                               "hparams/held_out_return": summary["held_out_mean"]},
                              summary["env_steps"], domains)
            return summary
        finally:
            with lock:
                live.pop(name, None)
            workers.close()

    def thread(name: str, extra: list[str]) -> None:
        try:
            finished.put((name, one(name, extra), None))
        except BaseException as e:  # reported by the main thread  # noqa: BLE001
            finished.put((name, None, e))

    def end(names, wait: bool = True) -> None:
        """Close the workers of the running runs `names`: each ends at once, its last checkpoint kept;
        with `wait`, until Ray has their resources back for the runs to come."""
        with lock:
            chosen = [live[name][0] for name in names if name in live]
        for workers in chosen:
            workers.close(wait)

    start = time.perf_counter()
    width = max(len(name) for _, _, name, _ in runs)
    todo = [(name, extra) for _, _, name, extra in runs]
    threads: list[threading.Thread] = []
    try:
        while todo or any(t.is_alive() for t in threads) or not finished.empty():
            while todo and sum(t.is_alive() for t in threads) < parallel and not stopping.is_set():
                t = threading.Thread(target=thread, args=todo.pop(0), daemon=True)
                t.start()
                threads.append(t)
            try:
                name, summary, error = finished.get(timeout=0.5)
            except queue.Empty:
                if run_timeout_s:
                    now = time.monotonic()
                    with lock:
                        late = [n for n, (_, began) in live.items() if now - began > run_timeout_s and n not in timed_out]
                    timed_out.update(late)
                    end(late)
                continue
            if error is not None:
                why = (f"ran past --run-timeout {run_timeout_s:g} s; its last checkpoint is kept" if name in timed_out
                       else (str(error).splitlines()[0] if str(error) else type(error).__name__))
                failed.append((name, why if name in timed_out else f"{type(error).__name__}: {error}"))
                print(f"  {name:<{width}} FAILED: {why}", file=stream, flush=True)
                continue
            done.append(name)
            if records is not None:
                observe_records.keep(out / name, records / name)
            elapsed, ended = time.perf_counter() - start, len(done) + len(failed)
            trained = ended - len(already & set(done))
            left = len(runs) - ended
            # the runs left at the mean time a run of this sweep has taken so far, `parallel` at a time
            eta = ("" if not left else ", ETA -" if not trained else
                   f", ETA {duration(elapsed / trained * left)}")
            print(f"  {name:<{width}} mean return {summary['mean_return']:9.3f}  "
                  f"env steps {summary['env_steps']:>11,}  ({ended}/{len(runs)}, {elapsed:.0f} s{eta})",
                  file=stream, flush=True)
    except KeyboardInterrupt:
        stopping.set()
        # Runs not started are dropped; the running ones are ended now (their workers closed) and resume
        # from their last checkpoint when the same sweep is run again.
        with lock:
            running = list(live)
        end(running, wait=False)           # no run starts after this one: nothing waits for the resources
        deadline = time.monotonic() + 30
        for t in threads:
            t.join(timeout=max(0.0, deadline - time.monotonic()))
        print(f"sweep: interrupted after {len(done)} of {len(runs)} runs; finished runs are kept, run the same "
              "command again to continue", file=stream, flush=True)
        raise
    dirs = sorted(out / name for name in done)
    curves_path = out / "curves.parquet"
    if dirs:
        curves = collect_curves(dirs)
        write_table(curves, curves_path)
        print("\n" + summary_text(curves, optimal_returns(dirs), held_out=held_out_means(dirs)), file=stream)
        print(f"curves: {curves_path}", file=stream)
    return {"runs": sorted(done), "failed": failed, "curves": curves_path}
