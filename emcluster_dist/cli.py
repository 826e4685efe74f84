"""`emcluster`: train, sweep, list task sets, evaluate a run, benchmark.

    emcluster train CONFIG [--set K=V ...] [--run-dir DIR] [--address ADDR] [--resume | --resume-if-present]
    emcluster sweep CONFIG [--seeds N] [--strategies em,single,...] [--vary K=V1,V2,...] [--set K=V ...]
                    [--out DIR] [--parallel K] [--run-timeout SECONDS] [--records DIR]
    emcluster plot RUN_DIR... [--out DIR] [--assignments all|none|RUN,...]
    emcluster soak [CONFIG] [--seed S] [--kills N] [--set K=V ...] [--out DIR]
    emcluster tasks [CONFIG] [--set K=V ...]
    emcluster eval RUN_DIR [--episodes N]
    emcluster bench estep [CONFIG] [--set K=V ...] [--repeats N]
    emcluster bench seeds [CONFIG] [--set K=V ...] [--seeds N] [--strategies em,single,...]
    emcluster bench learner [CONFIG] [--set K=V ...] [--steps N] [--repeats N]
    emcluster bench atari | envs | minatar [CONFIG] [--set K=V ...] [--steps N] [--repeats N]
    emcluster bench walker [CONFIG] [--set K=V ...] [--steps N] [--side both|emcluster|sb3] [--records DIR]
                           [--paired-starts N] [--out DIR]
    emcluster bench persist [CONFIG] [--set K=V ...] [--steps N] [--repeats N]
    emcluster bench random [CONFIG] [--set K=V ...] [--repeats N]
    emcluster analyse racing RUN_DIR... [--episodes N] [--every K] [--last N]
    emcluster analyse grid-ties RUN_DIR... [--last N]
    emcluster analyse seeds RUN_DIR... [--last N]
    emcluster analyse curves RUN_DIR... [--every K] [--by-task]
    emcluster analyse walker SEED_DIR... [--out DIR]
    emcluster records save RUNS_DIR RECORDS_DIR | restore RECORDS_DIR RUNS_DIR

Usage and config errors print one line and exit with status 2.
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from emcluster_dist import config as config_mod
from emcluster_dist import stopping
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.config import ConfigError
from emcluster_dist.em import rules as em_rules
from emcluster_dist.runner import load_config, train
from emcluster_dist.tasks import TASK_SETS
from emcluster_dist.types import RunError, UsageError

EXIT_USAGE = 2


def fail(message: str, code: int = EXIT_USAGE) -> int:
    print(f"emcluster: error: {message}", file=sys.stderr)
    return code


# ------------------------------------------------------------------ train


def print_clusters(summary: dict, stream=None) -> None:
    stream = sys.stdout if stream is None else stream
    names = summary["tasks"]
    for p, tasks in enumerate(summary["clusters"]):
        returns = [summary["returns"][names.index(t)] for t in tasks]
        shown = ", ".join(f"{t} ({r:.2f})" for t, r in zip(tasks, returns)) or "(no task)"
        print(f"  policy {p}: {shown}", file=stream)


def agent_parameters(cfg, task_set, algorithm) -> tuple[int, int] | None:
    """(policies, trainable parameters summed over them) for an algorithm with per-game heads: a
    per-task policy trains its own game's head, any other policy every head; None without heads."""
    count = getattr(algorithm, "trainable_parameters", None)
    if count is None:
        return None
    n_tasks = len(task_set.names)
    n = em_rules.policies_of(cfg.em, n_tasks)
    return n, sum(count(em_rules.trainable_tasks(cfg.em, n_tasks, p)) for p in range(n))


def print_size(cfg, task_set, stream=None) -> None:
    stream = sys.stdout if stream is None else stream
    algorithm = make_algorithm(cfg.algorithm, task_set)
    size = getattr(algorithm, "size", None)
    if size:
        print(f"algorithm: {cfg.algorithm.kind}, {size} per policy", file=stream)
    agent = agent_parameters(cfg, task_set, algorithm)
    if agent:
        print(f"agent: {agent[0]} {'policy' if agent[0] == 1 else 'policies'} ({cfg.em.strategy}), "
              f"{agent[1]:,} trainable parameters in all "
              "(each policy's body and the heads of the games it can train; paper A.4 matches this across "
              "strategies)", file=stream)
    from emcluster_dist.runtime.placement import replay_bytes

    memory = replay_bytes(cfg, task_set)
    if memory:
        holder = "replay actor" if cfg.replay.actor else "learner (it holds the replay, replay.actor false)"
        print(f"replay: each policy's {holder} asks Ray for {memory / 2**30:.3g} GiB"
              + (", on its learner's node" if cfg.replay.actor else ""), file=stream)


def cmd_train(args) -> int:
    cfg, task_set = load_config(args.config, args.set, args.address)
    from emcluster_dist.observe.run_dir import default_run_dir

    run_dir = Path(args.run_dir) if args.run_dir else default_run_dir(cfg)
    if args.resume and not args.run_dir:
        raise UsageError("--resume needs --run-dir DIR, the run to continue")
    if args.resume_if_present:
        if args.resume or not args.run_dir:
            raise UsageError("--resume-if-present needs --run-dir DIR, and takes the place of --resume")
        if (run_dir / "summary.json").is_file() and (run_dir / "config.yaml").is_file():
            summary = json.loads((run_dir / "summary.json").read_text())
            if summary.get("iterations", 0) >= cfg.em.iterations:
                print(f"{run_dir}: the run finished ({summary['iterations']} iterations); nothing to resume")
                return 0
        args.resume = (run_dir / "config.yaml").is_file()

    def announce() -> None:          # once the run is held, checked and placed: a refusal is one line alone
        print(f"run directory: {run_dir}")
        print_size(cfg, task_set)

    try:
        summary = train(cfg, task_set, run_dir, args.resume, announce=announce)
    except KeyboardInterrupt as e:          # Ctrl-C, or SIGTERM (stopping.Terminated)
        print(f"\n{stopping.what(e)}; continue with: emcluster train {shlex.quote(args.config)} "
              f"--run-dir {shlex.quote(str(run_dir))} --resume", file=sys.stderr)
        return stopping.exit_code(e)
    print(f"done: {summary['iterations']} iterations, {summary['env_steps']:,} env steps "
          f"(+{summary['eval_steps']:,} evaluation steps), {summary['wall_time_s']:.1f} s")
    print(f"mean return over tasks: {summary['mean_return']:.3f} (the last E-step's), "
          f"{summary['held_out_mean']:.3f} held out (fresh start states)")
    from emcluster_dist.tasks.scores import normaliser

    n = normaliser(cfg.tasks.kind)
    if n is not None and n.key in summary:
        print(f"{n.words} over {len(summary[n.key])} games: "
              f"mean {summary[f'{n.tag}_mean']:.3f}, median {summary[f'{n.tag}_median']:.3f}")
    print("clusters found (assigned policy's greedy return):")
    print_clusters(summary)
    print(f"run directory: {run_dir}")
    print(f"TensorBoard:   tensorboard --logdir {shlex.quote(str(run_dir / 'tb'))}   "
          "(then open http://localhost:6006)")
    return 0


def cmd_sweep(args) -> int:
    from emcluster_dist import sweep
    from emcluster_dist.runtime import cluster

    if args.seeds < 1:
        raise UsageError("--seeds: must be >= 1")
    if args.parallel is not None and args.parallel < 1:
        raise UsageError("--parallel: must be >= 1")
    if args.run_timeout is not None and not args.run_timeout > 0:
        raise UsageError("--run-timeout: must be > 0 (seconds)")
    strategies = [s for s in args.strategies.split(",") if s]
    overrides = list(args.set or [])
    if args.address is not None:
        overrides.append(f"runtime.address={json.dumps(args.address)}")
    vary = list(args.vary or [])
    if args.records is not None and Path(args.records).exists() and not Path(args.records).is_dir():
        raise UsageError(f"--records {args.records}: not a directory")
    sweep.plan(args.config, overrides, strategies, args.seeds, vary)    # every run's config checked first
    base, _ = load_config(args.config, overrides)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{base.name}-{time.strftime('%Y%m%d-%H%M%S')}"
    cluster.connect(base.runtime)
    try:
        result = sweep.run(args.config, overrides, strategies, args.seeds, out, args.parallel, vary=vary,
                           run_timeout_s=args.run_timeout, records=args.records)
    finally:
        cluster.shutdown()
    if result["failed"]:
        print(f"{len(result['failed'])} of {len(result['failed']) + len(result['runs'])} runs failed; run the same "
              "command again to retry them (finished runs are kept)", file=sys.stderr)
        return 1
    return 0


def cmd_soak(args) -> int:
    from emcluster_dist import chaos

    if args.kills < len(chaos.KINDS):
        raise UsageError(f"--kills: at least {len(chaos.KINDS)} (one of each kind: {', '.join(chaos.KINDS)})")
    out = Path(args.out) if args.out else Path("runs") / f"soak-{time.strftime('%Y%m%d-%H%M%S')}"
    if out.exists() and any(out.iterdir()):
        raise UsageError(f"--out {out}: exists and is not empty; the soak writes into a new directory")
    try:
        soak = chaos.Soak(args.config, out, seed=args.seed, kills=args.kills, overrides=args.set)
    except ValueError as e:
        raise UsageError(str(e)) from None
    try:
        report = soak.run()
    except (TimeoutError, RuntimeError) as e:     # the harness's own: a run failed, or the soak ran too long
        return fail(f"soak: {e} (both runs' logs are in {out})", 1)
    print(f"report: {out / 'report.json'}")
    return 0 if report["passed"] else 1


def cmd_plot(args) -> int:
    from emcluster_dist.observe.plots import plot

    paths = [Path(p) for p in args.run_dirs]
    for p in paths:
        if not p.is_dir():
            raise UsageError(f"{p}: no such directory")
    out = Path(args.out) if args.out else (paths[0] / "plots" if len(paths) == 1 else Path("plots"))
    try:
        which = None if args.assignments == "all" else [n for n in args.assignments.split(",") if n not in ("", "none")]
        written = plot(paths, out, assignments=which, stream=sys.stdout)
    except (FileNotFoundError, ValueError) as e:
        raise UsageError(str(e)) from None
    for path in written:
        print(path)
    return 0


# ------------------------------------------------------------------ tasks, eval


def cmd_tasks(args) -> int:
    if args.config or args.set:
        cfg, task_set = load_config(args.config, args.set)
        sets = [task_set]
    else:
        sets = [cls(config_mod.TASK_CONFIGS[kind]()) for kind, cls in TASK_SETS.items()]
    for ts in sets:
        print(f"{ts.kind}: {len(ts.names)} tasks")
        for i, name in enumerate(ts.names):
            best = ts.optimal_return(i)
            print(f"  {i:3d}  {name:<18} {ts.describe(i)}" + ("" if best is None else f"; optimal return {best:.3f}"))
    if args.config or args.set:
        print_size(cfg, task_set)
    else:
        print(f"shipped configs (emcluster train NAME, from any directory): {', '.join(config_mod.builtin_configs())}")
    return 0


def cmd_eval(args) -> int:
    from emcluster_dist.observe.checkpoints import CheckpointStore
    from emcluster_dist.runtime.inline import InlineWorkers

    run_dir = Path(args.run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise UsageError(f"{run_dir}: not a run directory (no config.yaml)")
    overrides = [f"em.eval_episodes={args.episodes}"] if args.episodes else []
    cfg, task_set = load_config(str(run_dir / "config.yaml"), overrides)
    checkpoint = CheckpointStore(run_dir / "checkpoints").latest(warn=lambda m: print(m, file=sys.stderr))
    if checkpoint is None:
        raise UsageError(f"{run_dir}: no valid checkpoint to evaluate")
    n_tasks = len(task_set.names)
    # the run's own rules, in the state its E-steps so far left them (em.n_policies auto: retired
    # policies are neither scored nor assigned), as the run's final E-step scores
    rules = em_rules.build_rules(cfg.em, n_tasks, cfg.seed)
    strategy = rules.strategy
    strategy.restore(checkpoint.loop.assignments, checkpoint.loop.returns)
    workers = InlineWorkers(cfg, strategy.n_policies)
    workers.set_states(checkpoint.states)
    scores = rules.scoring.score(strategy.pairs(), strategy.n_policies, n_tasks,
                                 lambda pairs, request: workers.evaluate(checkpoint.loop.iteration, pairs, request))
    returns = scores.returns
    assignment = strategy.assign(scores.candidates)
    print(f"{checkpoint.path.name}: {checkpoint.loop.iteration} iterations, {checkpoint.loop.env_steps:,} env steps; "
          f"greedy return over {cfg.em.eval_episodes} episodes")
    header = f"{'task':<18} {'policy':>6} {'return':>9} {'optimal':>9}  " + " ".join(
        f"{'p' + str(p):>8}" for p in range(strategy.n_policies))
    print(header)
    for t, name in enumerate(task_set.names):
        row = " ".join("       -" if np.isnan(v) else f"{v:8.3f}" for v in returns[:, t])
        best = task_set.optimal_return(t)
        print(f"{name:<18} {assignment[t]:>6} {returns[assignment[t], t]:9.3f} "
              f"{'-' if best is None else format(best, '.3f'):>9}  {row}")
    assigned = returns[assignment, np.arange(len(task_set.names))]
    print(f"{'mean':<18} {'':>6} {assigned.mean():9.3f}")
    return 0


# ------------------------------------------------------------------ bench


# bench atari's defaults keep it within 10 minutes on 2 cores with atari12's full-size IQN (emulated
# bfloat16 acting is measured too, at about 50 agent steps/s on CPUs without native bfloat16)
BENCH_DEFAULTS = {"atari": (1, 250)}


def cmd_bench(args) -> int:
    from emcluster_dist import bench

    repeats, steps = BENCH_DEFAULTS.get(args.what, (5, 3000))
    args.repeats = repeats if args.repeats is None else args.repeats
    args.steps = steps if args.steps is None else args.steps
    return {"estep": bench.estep, "seeds": bench.seeds, "learner": bench.learner, "atari": bench.atari,
            "envs": bench.envs, "plan": bench.plan, "minatar": bench.minatar, "colocation": bench.colocation,
            "walker": bench.walker, "persist": bench.persist, "random": bench.random_play}[args.what](args)


def cmd_analyse(args) -> int:
    from emcluster_dist import analyse
    from emcluster_dist.bench.walker import join as bench_walker_join

    return {"racing": analyse.racing, "grid-ties": analyse.grid_ties, "scores": analyse.scores,
            "seeds": analyse.seeds, "curves": analyse.curves, "walker": bench_walker_join}[args.what](args)


def cmd_records(args) -> int:
    from emcluster_dist.observe import records

    src, dst = Path(args.source), Path(args.dest)
    if args.what == "save":
        kept, changed = records.save(src, dst)
        print(f"records: {kept} finished run{'s' if kept != 1 else ''} under {src} kept in {dst} ({changed} new or changed)")
    else:
        restored, left = records.restore(src, dst)
        print(f"records: {restored} finished run{'s' if restored != 1 else ''} restored from {src} into {dst}")
        for run in left:
            print(f"records: {run} is there unfinished and is left as it is (its kept record is not restored)")
    return 0


# ------------------------------------------------------------------ main


class _Parser(argparse.ArgumentParser):
    """argparse with usage errors as one line (and exit status 2); --help is unchanged."""

    def error(self, message: str):
        command = self.prog.removeprefix("emcluster").strip()
        self.exit(EXIT_USAGE, f"emcluster: error: {command + ': ' if command else ''}{message} "
                              f"(see {self.prog} --help)\n")


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="emcluster", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    def add_set(sp):
        sp.add_argument("--set", action="append", default=[], metavar="K=V",
                        help="override a config field, e.g. --set em.n_policies=4 (value parsed as YAML)")

    t = sub.add_parser("train", help="run the E/M loop on Ray")
    t.add_argument("config", help="a YAML config file, or the name of a shipped config (corner_grid, atari12, ...: emcluster tasks lists them)")
    add_set(t)
    t.add_argument("--run-dir", help="run directory (default runs/<name>-<timestamp>)")
    t.add_argument("--address", help="join this Ray cluster instead of starting a local instance")
    t.add_argument("--resume", action="store_true", help="continue the run in --run-dir from its last checkpoint")
    t.add_argument("--resume-if-present", action="store_true",
                   help="continue the run in --run-dir if it holds one, else start it there; a finished run "
                        "is left as it is (exit 0): the one command a job controller reruns")
    t.set_defaults(func=cmd_train)

    sw = sub.add_parser("sweep", help="every (strategy, varied value, seed) run on Ray, concurrently, then one "
                                      "table of curves and a summary")
    sw.add_argument("config", help="a YAML config file or a shipped config's name")
    sw.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default 3)")
    sw.add_argument("--strategies", default="em,single,per_task,random_fixed",
                    help="comma-separated strategies (default em,single,per_task,random_fixed)")
    add_set(sw)
    sw.add_argument("--vary", action="append", metavar="KEY=V1,V2,...",
                    help="run every strategy and seed once per value of this config key (repeatable: every "
                         "combination), e.g. --vary em.n_policies=1,2,3,4,5,6")
    sw.add_argument("--out", help="directory of the runs and curves.parquet (default runs/sweep-<name>-<timestamp>)")
    sw.add_argument("--parallel", type=int, help="runs at a time (default: one per CPU of the cluster)")
    sw.add_argument("--run-timeout", type=float, metavar="SECONDS",
                    help="end a run still going this long after it started (its last checkpoint kept; run the "
                         "sweep again to continue it) and report it failed (default: no bound)")
    sw.add_argument("--address", help="join this Ray cluster instead of starting a local instance")
    sw.add_argument("--records", metavar="DIR",
                    help="keep each finished run's record (config, summary, metrics) in DIR as it finishes, and "
                         "first restore the records kept there whose run directories are missing from --out, so "
                         "those runs are not run again (make results-* keep theirs in docs/records)")
    sw.set_defaults(func=cmd_sweep)

    so = sub.add_parser("soak", help="the chaos soak: a run disturbed by kills, hangs and a SIGTERM against the "
                                     "same run undisturbed; exit 0 when they end identical")
    so.add_argument("config", nargs="?", default="chaos_soak",
                    help="the run (default chaos_soak: replay on disk, collectors in fixed order)")
    add_set(so)
    so.add_argument("--seed", type=int, default=0, help="draws when each fault comes and whom it hits (default 0)")
    so.add_argument("--kills", type=int, default=13, help="kills, spread over the four actor kinds (default 13)")
    so.add_argument("--out", help="directory of both runs, their logs and report.json (default runs/soak-<timestamp>)")
    so.set_defaults(func=cmd_soak)

    pl = sub.add_parser("plot", help="learning curves with 95%% CIs and assignment pictures (PNG) of runs")
    pl.add_argument("run_dirs", nargs="+", help="run directories, or sweep directories holding them")
    pl.add_argument("--out", help="where the PNGs go (default: DIR/plots for one directory, else ./plots)")
    pl.add_argument("--assignments", default="all", metavar="WHICH",
                    help="whose assignment pictures: all (default), none, or run directory names, comma-separated")
    pl.set_defaults(func=cmd_plot)

    ts = sub.add_parser("tasks", help="list the task sets and their tasks")
    ts.add_argument("config", nargs="?", help="show the task set of this config instead")
    add_set(ts)
    ts.set_defaults(func=cmd_tasks)

    e = sub.add_parser("eval", help="per-task greedy returns of a run's latest checkpoint")
    e.add_argument("run_dir")
    e.add_argument("--episodes", type=int, help="episodes per pair (default: the run's em.eval_episodes)")
    e.set_defaults(func=cmd_eval)

    b = sub.add_parser("bench", help="benchmarks that print measured figures")
    b.add_argument("what", choices=["estep", "seeds", "learner", "atari", "envs", "plan", "minatar", "walker",
                                          "colocation", "persist", "random"],
                   help="estep: E-step wall time with 1 and 2 evaluators; seeds: whole runs over several seeds; "
                        "learner: TD3 learner actor vs a bare loop vs Stable-Baselines3; atari: evaluator "
                        "frames/s against raw ALE, and IQN updates/s; envs: custom BipedalWalker tasks' steps/s "
                        "against stock BipedalWalker-v3; plan: the cost model's loop time from bench atari's "
                        "--rates (docs/scaling.md); minatar: random play's scores and env steps/s per game, IQN "
                        "updates/s at N = 8..64 and acting's cost; walker: this system's TD3 against Stable-Baselines3's on "
                        "stock BipedalWalker-v3, started together, both curves on one picture; colocation: seconds per "
                        "replay batch a learner fetches from its replay on its own node against another node "
                        "(a two-node local cluster); persist: what the exact-resume defaults (the replay on disk, "
                        "collectors in fixed order) cost in env steps/s, waits and disk bytes per step; random: random play's "
                        "score per task, its standard error, episode length and env steps/s")
    b.add_argument("config", nargs="?", help="config (default: corner_grid; learner: pendulum; atari: atari12; "
                                            "envs: both bipedal configs; plan: atari12; minatar: minatar; walker: walker_stock; "
                                            "colocation: atari_smoke; persist: walker_stock; random: atari_one)")
    add_set(b)
    b.add_argument("--repeats", type=int, help="estep: timed E-steps per setting; learner and the others: "
                                               "repeats (default 5; atari 1)")
    b.add_argument("--steps", type=int, help="learner, atari, envs, persist: timed env steps per measurement "
                                             "(default 3000; atari 250 per game)")
    b.add_argument("--seeds", type=int, default=10, help="seeds: number of seeds (0..N-1)")
    b.add_argument("--strategies", help="seeds: comma-separated strategies to compare (default: the config's)")
    b.add_argument("--out", help="seeds, walker: directory for the runs (default runs/bench-<what>-<timestamp>)")
    b.add_argument("--side", choices=["both", "emcluster", "sb3"], default="both",
                   help="walker: which side to run now (default both, started together); the comparison is "
                        "printed once both are finished")
    b.add_argument("--records", help="walker: keep each finished side's record here, and restore from here first")
    b.add_argument("--paired-starts", type=int, default=50,
                   help="walker: fixed start states both sides are scored on at a third, two thirds and all of "
                        "--steps (default 50)")
    b.add_argument("--rates", help="atari: write the measured rates (JSON) here; plan: read them")
    b.add_argument("--cpus", type=float, help="plan: the cluster's CPUs (default runtime.num_cpus)")
    b.add_argument("--episode-steps", type=int, help="plan: the episode length assumed (default: the task set's cap)")
    b.add_argument("--cluster", metavar="MANIFEST",
                   help="plan: where the config's policy groups land on the nodes a RayCluster manifest starts "
                        "(deploy/kubernetes/raycluster.yaml), and what to change where they do not fit")
    b.add_argument("--nodes", type=int, default=1, help="plan: nodes the policy groups spread over, for the memory "
                                                        "per node (default 1)")
    b.add_argument("--updates-per-s", type=float, help="plan: each learner's IQN updates/s (default: the rates' "
                                                        "CPU figure, or CUDA's with runtime.learner_gpus)")
    b.set_defaults(func=cmd_bench)

    a = sub.add_parser("analyse", help="docs/results.md's figures from finished runs")
    a.add_argument("what", choices=["racing", "grid-ties", "scores", "seeds", "curves", "walker"],
                   help="racing: every policy re-scored from the runs' checkpoints on the full E-step, and the "
                        "racing rules (with and without the Bonferroni split and the margin) raced on those "
                        "tables: races decided as the full E-step, episodes played; grid-ties (corner grid): "
                        "tasks below 95%% of optimal at the E-steps after the checkpoints, and how many of their "
                        "greedy paths bump a wall and miss the goal; scores: per task, finished runs' held-out "
                        "and selection returns and their normalised scores (Atari, MinAtar); seeds: bench seeds' "
                        "table (clusters found, tasks at 95%% of optimal) from finished runs; curves: the mean return "
                        "over seeds at each E-step, with its 95%% interval (learning_curves.png's numbers); walker: "
                        "`bench walker` seeds joined (each RUN_DIR a --records directory): the paired scores over "
                        "seeds and both curves with 95%% bands (--out DIR/walker.png)")
    a.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run directories (racing, grid-ties: their checkpoints "
                                                             "are re-scored; scores, seeds: finished runs' summaries; "
                                                             "curves: runs' metrics)")
    a.add_argument("--episodes", type=int, default=20, help="racing: episodes per pair of the re-scored E-steps "
                                                             "(default 20)")
    a.add_argument("--every", type=int, default=1, help="every K-th checkpoint, counted back from the newest; "
                                                            "curves: every K-th E-step, and the last")
    a.add_argument("--last", type=int, help="only the N newest checkpoints of each run; seeds: the share of each "
                                             "run's last N E-steps with every task at 95%% of optimal")
    a.add_argument("--by-task", action="store_true", help="curves: a row per task (each task's assigned policy's "
                                                           "return, and with one seed which policy) instead of "
                                                           "the mean over tasks")
    a.add_argument("--target", type=float, default=0.6, help="scores: count the tasks whose normalised "
                                                                "score is at least this (default 0.6)")
    a.add_argument("--out", help="walker: directory for the picture (default .)")
    a.set_defaults(func=cmd_analyse)

    r = sub.add_parser("records", help="keep finished runs' records (config, summary, metrics) in a directory of "
                                       "the repository, and restore them into a runs directory")
    r.add_argument("what", choices=["save", "restore"],
                   help="save: copy each finished run's record under SOURCE (a runs directory) into DEST, new or "
                        "changed ones only; restore: copy each record under SOURCE into DEST (a runs directory) "
                        "where its run directory is missing, so that a sweep skips the finished run")
    r.add_argument("source")
    r.add_argument("dest")
    r.set_defaults(func=cmd_records)
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    stopping.install()
    try:
        return args.func(args)
    except (ConfigError, UsageError) as e:
        return fail(str(e))
    except RunError as e:  # the runtime's and observer's own errors: one line, no traceback
        return fail(str(e), e.exit_code)
    except KeyboardInterrupt as e:
        return fail(f"{stopping.what(e)}; what was written is kept (a run continues from its last checkpoint "
                    "with --resume, a sweep when run again)", stopping.exit_code(e))
    except BrokenPipeError:                 # output piped into `head` and the like: stop quietly
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
