"""`emcluster analyse`: figures of docs/results.md computed from finished runs (their checkpoints or summaries).

- `racing RUN...`: every policy of each run re-scored from its checkpoints on the full E-step
  (`--episodes` per pair, the E-step's own start states), and the racing rules of em/race_replay.py
  raced on those tables: races decided as the full E-step, episodes played.
- `grid-ties RUN...` (corner grid, tabular Q): at the E-steps that followed the last `--last`
  checkpoints, each task below 95% of optimal and the greedy path of its policy's Q-table: how
  often a path bumps a wall (a move that leaves the cell) and misses its goal within the time limit.
- `scores RUN...`: per task of finished runs, the held-out return, the selection return and the
  normalised score (Atari, MinAtar), with the tasks at `--target` or above.
- `curves RUN...`: the numbers of `emcluster plot`'s learning_curves.png: per group of seeds, at every
  `--every`-th E-step and the last, the env steps and the mean over seeds of the mean return over
  tasks with its 95% half-width.
- `seeds RUN...`: `emcluster bench seeds`' table from finished runs (a sweep's), without training
  again: per run the clustering against the true grouping, the tasks at 95% of optimal and the
  tasks below it; per group of seeds the counts; with `--last N`, the share of each run's last N
  E-steps at which every task was at 95% of optimal or above.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

from emcluster_dist.em import race_replay
from emcluster_dist.em import rules as em_rules
from emcluster_dist.em.clusters import is_exact, is_pure
from emcluster_dist.runner import load_config
from emcluster_dist.types import EvalRequest, UsageError


def _checkpoints(run_dir: Path, every: int, last: int | None):
    from emcluster_dist.observe.checkpoints import CheckpointStore

    if not (run_dir / "config.yaml").is_file():
        raise UsageError(f"{run_dir}: not a run directory (no config.yaml)")
    store = CheckpointStore(run_dir / "checkpoints")
    paths = store.list() if (run_dir / "checkpoints").is_dir() else []
    if not paths:
        raise UsageError(f"{run_dir}: no checkpoint to re-score")
    paths = paths[-last:] if last else paths
    return store, paths[::-1][::every][::-1]            # every `every`-th, counted back from the newest


def rescore(run_dir: Path, episodes: int, every: int = 1, last: int | None = None, stream=None) -> list[np.ndarray]:
    """Per kept checkpoint of `run_dir` (every `every`-th of the `last` newest): the returns of every
    policy the run's rules score at that E-step on every task, (n_policies, n_tasks, episodes), NaN
    rows for policies not scored (em.n_policies auto: retired or suspended). Episode j of task t starts
    where E-step i's did (evaluator.start_seed), i the checkpoint's iteration: the E-step that
    followed it."""
    stream = sys.stdout if stream is None else stream
    from emcluster_dist.runtime.inline import InlineWorkers

    store, paths = _checkpoints(run_dir, every, last)
    cfg, task_set = load_config(str(run_dir / "config.yaml"), [f"em.eval_episodes={episodes}", "em.eval_steps=null"])
    n_tasks = len(task_set.names)
    workers = InlineWorkers(cfg, em_rules.policies_of(cfg.em, n_tasks))
    tables, start = [], time.perf_counter()
    try:
        for k, path in enumerate(paths):
            checkpoint = store.load(path)
            rules = em_rules.build_rules(cfg.em, n_tasks, cfg.seed)
            rules.strategy.restore(checkpoint.loop.assignments, checkpoint.loop.returns)
            workers.set_states(checkpoint.states)
            table = np.full((rules.strategy.n_policies, n_tasks, episodes), np.nan)
            for r in workers.evaluate(checkpoint.loop.iteration, rules.strategy.pairs(), EvalRequest(episodes)):
                table[r.policy, r.task] = r.episode_returns
            tables.append(table)
            done, tty = k + 1, stream.isatty()
            if tty or done % 10 == 0 or done == len(paths):
                print(f"  {run_dir.name}: {done}/{len(paths)} checkpoints re-scored ({time.perf_counter() - start:.0f} s)",
                      file=stream, end="\r" if tty and done < len(paths) else "\n", flush=True)
    finally:
        workers.close()
    return tables


def racing(args) -> int:
    if args.episodes < 2 or args.every < 1 or (args.last is not None and args.last < 1):
        raise UsageError("--episodes must be >= 2, --every and --last >= 1")
    runs = [Path(p) for p in args.runs]
    for run in runs:
        if not (run / "config.yaml").is_file():
            raise UsageError(f"{run}: not a run directory (no config.yaml)")
    cfg, _ = load_config(str(runs[0] / "config.yaml"), [])
    round_episodes, confidence = cfg.em.racing_round, cfg.em.racing_confidence
    print(f"racing rules replayed on re-scored E-steps: {len(runs)} runs, {args.episodes} episodes per pair, "
          f"rounds of {round_episodes}, confidence {confidence:g}")
    tables = [t for run in runs for t in rescore(run, args.episodes, args.every, args.last)]
    tallies = race_replay.replay(tables, round_episodes, confidence)
    races = next(iter(tallies.values())).races
    width = max(len(name) for name in tallies)
    print(f"{len(tables)} E-steps, {races:,} races")
    print(f"{'rule':<{width}}  decided as the full E-step  episodes played")
    for name, t in tallies.items():
        print(f"{name:<{width}}  {f'{t.agreed:,}/{t.races:,}':>26}  {100 * t.played / t.full:14.1f}%")
    return 0


def greedy_path(q: np.ndarray, env) -> tuple[bool, bool]:
    """(bumps a wall, reaches the goal) for the greedy path of Q-table `q` on corner-grid task `env`
    from its start, for its time limit; ties among the best actions go to the lowest (the E-step
    breaks them at random: a tie is where its choice flips)."""
    pos, bumped = env.start, False
    for _ in range(env.max_steps):
        nxt, _, done = env.model(pos, int(np.argmax(q[pos[0] + env.size * pos[1]])))
        bumped |= nxt == pos
        pos = nxt
        if done:
            return bumped, True
    return bumped, False


def assigned_returns(run_dir: Path, names) -> dict[tuple[int, int], tuple[int, float]]:
    """(E-step, task index) -> (the policy the task was assigned to, that policy's return there), from
    the run's metrics (returns.parquet holds every scored pair, assignments.parquet the choice)."""
    from emcluster_dist.observe.aggregate import run_curves

    curve = run_curves(run_dir).to_pydict()
    index = {name: t for t, name in enumerate(names)}
    return {(it, index[task]): (policy, ret) for it, task, policy, ret in
            zip(curve["iteration"], curve["task"], curve["policy"], curve["return"])}


def grid_ties(args) -> int:
    runs = [Path(p) for p in args.runs]
    e_steps = below_steps = bump_steps = below = bumps = 0
    for run in runs:
        store, paths = _checkpoints(run, 1, args.last)
        cfg, task_set = load_config(str(run / "config.yaml"), [])
        if cfg.tasks.kind != "corner_grid":
            raise UsageError(f"{run}: grid-ties needs a corner_grid run, got tasks.kind {cfg.tasks.kind}")
        names = list(task_set.names)
        envs = [task_set.make_env(t, "eval") for t in range(len(names))]
        goals = [0.95 * task_set.optimal_return(t) for t in range(len(names))]
        scored = assigned_returns(run, names)
        for path in paths:
            checkpoint = store.load(path)
            it = checkpoint.loop.iteration
            if (it, 0) not in scored:
                continue                              # the run stopped before the E-step after it
            e_steps += 1
            low = bumped = 0
            for t, env in enumerate(envs):
                policy, ret = scored[it, t]
                if ret >= goals[t]:
                    continue
                low += 1
                bump, reached = greedy_path(checkpoint.states[policy].arrays["q"], env)
                bumped += bump and not reached
            below, bumps = below + low, bumps + bumped
            below_steps, bump_steps = below_steps + (low > 0), bump_steps + (bumped > 0)
    if not e_steps:
        raise UsageError("grid-ties: no checkpoint with a recorded E-step after it")
    which = f"their last {args.last} checkpoints" if args.last else "each of their checkpoints"
    print(f"corner grid, {len(runs)} run{'s' if len(runs) > 1 else ''}: the E-steps after {which} ({e_steps:,} E-steps)")
    print(f"  E-steps with a task below 95% of optimal:                                {100 * below_steps / e_steps:5.1f}%")
    print(f"  E-steps with a task whose greedy path bumps a wall and misses its goal:  {100 * bump_steps / e_steps:5.1f}%")
    print(f"  tasks below 95%: {below:,}; of them, greedy paths that bump a wall and miss: {bumps:,}")
    return 0


def finished_runs(paths, same_tasks: bool = True) -> list[tuple[Path, dict, object, object]]:
    """(run directory, its summary, config, task set) of each finished run of `paths`, all of one task
    list unless not `same_tasks`; a directory without summary.json, or (with `same_tasks`) with other
    tasks than the first's, is a usage error."""
    import json

    runs, tasks = [], None
    for run in map(Path, paths):
        path = run / "summary.json"
        if not path.is_file():
            raise UsageError(f"{run}: not a finished run (no summary.json)")
        summary = json.loads(path.read_text())
        cfg, task_set = load_config(str(run / "config.yaml"), [])
        if same_tasks and tasks not in (None, summary["tasks"]):
            raise UsageError(f"{run}: other tasks than {paths[0]}'s ({', '.join(tasks)})")
        tasks = summary["tasks"]
        runs.append((run, summary, cfg, task_set))
    return runs


def scores(args) -> int:
    """Per finished run, per task: the final assignment's held-out return, the last E-step's (selection)
    return beside it, and the held-out normalised score where the task set has reference scores
    (tasks.scores: Atari, MinAtar); the tasks at `--target` or above, per run. Runs of different task
    lists (PPT run a game at a time) get a table per task list, and a line over them all."""
    from emcluster_dist.tasks.scores import normaliser

    groups: dict[tuple, list] = {}
    norm = None
    for run, summary, cfg, _ in finished_runs(args.runs, same_tasks=False):
        if "held_out_returns" not in summary:
            raise UsageError(f"{run}: its summary has no held-out scores (a run from before they existed)")
        norm = normaliser(cfg.tasks.kind)
        groups.setdefault(tuple(summary["tasks"]), []).append((run.name, summary, how_made(summary, cfg)))
    print("per task, the final assignment's held-out return (the last E-step's selection return)"
          + (f", and its {norm.words}" if norm else ""))
    reached_all, known_all = 0, 0
    for tasks, rows in groups.items():
        table = []
        for name, s, made in rows:
            cells, reached, known = [], 0, 0
            for t, (held, chosen) in enumerate(zip(s["held_out_returns"], s["returns"])):
                text = f"{held:.2f} ({chosen:.2f})"
                score = norm.score(tasks[t], held) if norm else None
                if score is not None:
                    text += f" {score:.2f}"
                    reached, known = reached + (score >= args.target), known + 1
                cells.append(text)
            reached_all, known_all = reached_all + reached, known_all + known
            table.append((name, cells, (f"  {reached} of {known}" if norm else "") + f"  {made}"))
        # each column as wide as its widest cell, two spaces apart
        cell = max(len(text) for _, cells, _ in table for text in [*cells, *tasks]) + 2
        first = max(24, *(len(name) + 2 for name, _, _ in table))
        print(f"{'run':<{first}}" + "".join(f"{t:>{cell}}" for t in tasks)
              + (f"  tasks >= {args.target:g}" if norm else "") + "  made")
        for name, cells, tail in table:
            print(f"{name:<{first}}" + "".join(f"{text:>{cell}}" for text in cells) + tail)
        if norm:
            aggregate_lines(tasks, rows, norm)
    if norm and len(groups) > 1:
        print(f"over the {len(groups)} task lists: {reached_all} of {known_all} (run, task) pairs at >= {args.target:g}")
    print(MADE_LEGEND)
    return 0


def aggregate_lines(tasks, rows, norm) -> None:
    """Per strategy of one task list's runs with at least 4 (run, task) held-out scores: the mean and
    the IQM of the normalised scores with 95% stratified bootstrap intervals (observe/aggregate.py,
    as rliable reports Atari aggregates)."""
    from emcluster_dist.observe.aggregate import iqm, stratified_bootstrap_ci

    by_strategy: dict[str, list] = {}
    for name, s, _ in rows:
        scores = [norm.score(t, held) for t, held in zip(tasks, s["held_out_returns"])]
        if None not in scores:
            by_strategy.setdefault(name.rsplit("-seed", 1)[0], []).append(scores)
    shown = {k: np.array(v) for k, v in by_strategy.items() if np.array(v).size >= 4}
    if not shown:
        return
    print(f"held out, {norm.words} over runs and tasks: mean and IQM (the mean of the middle half), 95% "
          "stratified bootstrap intervals (2,000 resamples of the runs, task by task)")
    width = max(len(k) for k in shown) + 2
    for group, x in shown.items():
        lo, hi = stratified_bootstrap_ci(x, np.mean)
        qlo, qhi = stratified_bootstrap_ci(x, iqm)
        print(f"  {group:<{width}} {x.shape[0]} run{'s' if x.shape[0] != 1 else ''} x {x.shape[1]} tasks   "
              f"mean {x.mean():.3f} [{lo:.3f}, {hi:.3f}]   IQM {iqm(x):.3f} [{qlo:.3f}, {qhi:.3f}]")


def curves(args) -> int:
    """Per (strategy, variant) group of the runs: at every `--every`-th E-step (and the last) that every
    seed reached, the env steps (the seeds' mean), the mean over seeds of the mean return over tasks (each
    task by its assigned policy) and its 95% half-width, as learning_curves.png draws them."""
    from emcluster_dist.observe.aggregate import collect_curves, mean_return_curves

    if args.every < 1:
        raise UsageError("--every: must be >= 1")
    try:
        table = collect_curves(args.runs)
    except (FileNotFoundError, ValueError) as e:
        raise UsageError(str(e)) from None
    if args.by_task:
        return task_curves(table, args.every)
    groups = mean_return_curves(table)
    print("mean over seeds of the mean return over tasks (each task by its assigned policy) at each E-step, "
          "with its 95% half-width (learning_curves.png)")
    for name, g in groups.items():
        n = len(g["mean"])
        print(f"{name} ({g['seeds'][0] if n else 0} seeds)\n{'E-step':>8} {'env steps':>11} {'return':>10} {'95% CI':>10}")
        for i in shown_e_steps(n, args.every):
            print(f"{i:>8} {g['env_steps'][i]:>11,.0f} {g['mean'][i]:>10.2f} {'+- ' + format(g['ci95'][i], '.2f'):>10}")
    return 0


def shown_e_steps(n: int, every: int) -> list[int]:
    """The E-step indices `curves` prints of n: every `every`-th, and the last."""
    return sorted(set(range(0, n, every)) | ({n - 1} if n else set()))


def task_curves(table, every: int) -> int:
    """`curves --by-task`: per group, a row per task, at every `every`-th E-step (and the last) the mean
    over seeds of the task's assigned policy's return; with one seed, the policy it was assigned to."""
    from emcluster_dist.observe.aggregate import task_return_curves

    print("per task, the mean over seeds of its assigned policy's return at each E-step (one seed: "
          "and that policy)")
    for name, g in task_return_curves(table).items():
        n = len(g["env_steps"])
        cols = shown_e_steps(n, every)
        first = max([9] + [len(t) for t in g["tasks"]]) + 2
        print(f"{name} ({g['seeds']} seeds)\n{'E-step':<{first}}" + "".join(f"{i:>13}" for i in cols))
        print(f"{'env steps':<{first}}" + "".join(f"{g['env_steps'][i]:>13,.0f}" for i in cols))
        for k, task in enumerate(g["tasks"]):
            cells = [f"{g['returns'][i, k]:.1f}" + ("" if g["policies"] is None else f" p{g['policies'][i, k]}")
                     for i in cols]
            print(f"{task:<{first}}" + "".join(f"{c:>13}" for c in cells))
    return 0


# ---- the seeds table: emcluster bench seeds (runs it trains) and emcluster analyse seeds (finished runs)

SEED_HEADER = (f"{'strategy':<13} {'seed':>4} {'exact':>5} {'pure':>5} {'>=95% tasks':>11} {'min frac':>8} "
               f"{'mean ret':>8} {'held out':>8} {'env steps':>10} {'wall s':>7} {'made':>8}  assignment")

MADE_LEGEND = ("made: whole, run uninterrupted; resumed, every resume exact (the replay restored, collectors in "
               "fixed order); INEXACT, a resume or an emptied replay changed the run (summary.json: resumes, "
               "warmed_again); config, a run from before these records whose config made any resume exact; ?, one "
               "from before them whose config did not (it may have been resumed inexactly)")


def how_made(summary: dict, cfg) -> str:
    """How a finished run was made, in a word (MADE_LEGEND): its summary's record of resumes, or for a
    run from before that record, what its config would have made of one."""
    from emcluster_dist.config.rules import inexact_resume

    if "exact" not in summary:
        return "?" if inexact_resume(cfg) else "config"
    if not summary["exact"]:
        return "INEXACT"
    return "resumed" if summary["resumes"] else "whole"


def references(task_set) -> tuple[np.ndarray | None, object]:
    """The task set's optimal return per task (None where one is not known, as on the pendulum) and
    its true grouping (None where it has none): what the seeds table judges runs against."""
    known = [task_set.optimal_return(t) for t in range(len(task_set.names))]
    return (None if any(v is None for v in known) else np.array(known)), task_set.true_clusters()


def seed_row(group: str, seed: int, summary: dict, optimal, truth, made: str = "?") -> dict:
    """One run of the seeds table from its summary: the clustering against the true grouping (None
    where the task set has none), the final E-step's return per task as a fraction of the optimum
    (NaN where the task set has no known optimum, as the pendulum), the held-out mean."""
    returns = np.array(summary["returns"])
    frac = returns / optimal if optimal is not None else np.full(len(returns), np.nan)
    return dict(strategy=group, seed=seed,
                exact=None if truth is None else is_exact(summary["assignment"], truth),
                pure=None if truth is None else is_pure(summary["assignment"], truth),
                near=float((frac >= 0.95).mean()) if optimal is not None else float("nan"), min_frac=float(frac.min()),
                mean_return=summary["mean_return"], held_out=summary.get("held_out_mean", float("nan")),
                env_steps=summary["env_steps"], wall_s=summary["wall_time_s"],
                eval_steps=summary.get("eval_steps", float("nan")), saved=summary.get("eval_saved_share", float("nan")),
                assignment=summary["assignment"], frac=frac.tolist(), made=made)


def seed_line(row: dict) -> str:
    def known(x) -> str:                 # "-" where there is nothing to judge against (no true grouping)
        return "-" if x is None else str(x)
    near = "-" if np.isnan(row["near"]) else f"{row['near']:.2f}"   # "-": no known optimum (the pendulum)
    return (f"{row['strategy']:<13} {row['seed']:>4} {known(row['exact']):>5} {known(row['pure']):>5} "
            f"{near:>11} {row['min_frac']:>8.3f} {row['mean_return']:>8.3f} {row['held_out']:>8.3f} "
            f"{row['env_steps']:>10,} {row['wall_s']:>7.1f} {row['made']:>8}  {row['assignment']}")


def seed_table(rows: list[dict], truth) -> list[str]:
    """Per group of rows: exact and pure clusterings, seeds with every task at 95% of optimal, the
    share of (seed, task) pairs there, the mean fraction of optimal, mean and held-out return, and per
    run the env steps, wall time, evaluation steps (the held-out scoring not counted) and the share of
    the full E-step's evaluation steps not played (a racing E-step's; 0 for the full one)."""
    lines = [f"{'strategy':<13} {'exact':>6} {'pure':>6} {'all>=95%':>8} {'(seed,task)>=95%':>16} "
             f"{'mean frac':>9} {'mean ret':>8} {'held out':>8} {'env steps':>10} {'wall s':>7} "
             f"{'eval steps':>11} {'saved':>6}"]
    for group in dict.fromkeys(r["strategy"] for r in rows):
        rs = [r for r in rows if r["strategy"] == group]
        per_task_mean = np.mean([r["frac"] for r in rs], axis=0)
        exact = f"{sum(bool(r['exact']) for r in rs):>3}/{len(rs):<2}" if truth is not None else f"{'-':>6}"
        pure = f"{sum(bool(r['pure']) for r in rs):>3}/{len(rs):<2}" if truth is not None else f"{'-':>6}"
        near = [r["near"] for r in rs]
        judged = (f"{sum(n == 1.0 for n in near):>5}/{len(rs):<2} {np.mean(near):>16.2f}" if not np.isnan(near).any()
                  else f"{'-':>8} {'-':>16}")
        lines.append(f"{group:<13} {exact} {pure} {judged} "
                     f"{per_task_mean.mean():>9.3f} {np.mean([r['mean_return'] for r in rs]):>8.3f} "
                     f"{np.mean([r['held_out'] for r in rs]):>8.3f} "
                     f"{int(np.mean([r['env_steps'] for r in rs])):>10,} {np.mean([r['wall_s'] for r in rs]):>7.1f} "
                     f"{_mean_or_dash([r['eval_steps'] for r in rs], '{:,.0f}'):>11} "
                     f"{_mean_or_dash([100 * r['saved'] for r in rs], '{:.1f}%'):>6}")
    return lines


def _mean_or_dash(xs, spec: str) -> str:
    """The mean of `xs` formatted by `spec`, or "-" where a run has no value (runs from before the field)."""
    return "-" if np.isnan(xs).any() else spec.format(np.mean(xs))


def seeds(args) -> int:
    import re

    if args.last is not None and args.last < 1:
        raise UsageError("--last: must be >= 1")
    finished = finished_runs(args.runs)
    runs, rows, below, streaks = [run for run, *_ in finished], [], [], []
    tasks = finished[0][1]["tasks"]
    optimal, truth = references(finished[0][3])
    for run, summary, cfg, _ in finished:
        group = re.sub(r"-seed\d+$", "", run.name)
        row = seed_row(group, cfg.seed, summary, optimal, truth, how_made(summary, cfg))
        rows.append(row)
        below.append([f"{tasks[t]} {f:.2f}" for t, f in enumerate(row["frac"]) if f < 0.95])
        if args.last and optimal is not None:
            scored = assigned_returns(run, tasks)
            by_step: dict[int, np.ndarray] = {}
            for (it, t), (_, ret) in scored.items():
                by_step.setdefault(it, np.full(len(tasks), -np.inf))[t] = ret
            last = [by_step[it] for it in sorted(by_step)[-args.last:]]
            streaks.append(float(np.mean([(r / optimal >= 0.95).all() for r in last])))
    print(f"{len(rows)} finished run{'s' if len(rows) > 1 else ''}, {len(tasks)} tasks; the final E-step's returns "
          f"as fractions of the optimal return{'' if optimal is not None else ' (not known for this task set: NaN)'}")
    print(SEED_HEADER)
    for row in rows:
        print(seed_line(row))
    print(MADE_LEGEND)
    print()
    print("\n".join(seed_table(rows, truth)))
    if optimal is not None:
        print()
        print("tasks below 95% of optimal at the final E-step (fraction of optimal)"
              + (f"; share of the last {args.last} E-steps with every task at >= 95%" if args.last else ""))
        for k, (row, low) in enumerate(zip(rows, below)):
            share = f"  [{100 * streaks[k]:.0f}% of the last {args.last}]" if args.last else ""
            print(f"  {runs[k].name:<24} {', '.join(low) if low else '-'}{share}")
    return 0
